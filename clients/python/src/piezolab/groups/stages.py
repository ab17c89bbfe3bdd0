"""Stages: ``/api/stages`` (their hard limits are read-only here)."""

from __future__ import annotations

from typing import Iterator

from .._http import Transport
from ..types import Page, Stage


class Stages:
    """Create, read, rename and delete stages."""

    def __init__(self, http: Transport) -> None:
        self._http = http

    def list(self, limit: int = 50, offset: int = 0) -> Page:
        """One page of stages, oldest first."""
        p = self._http.get("/api/stages", limit=limit, offset=offset)
        return Page([Stage.from_json(s) for s in p["items"]], p["total"], p["limit"], p["offset"])

    def all(self) -> Iterator[Stage]:
        """Every stage."""
        return self._http.walk("/api/stages", Stage.from_json)

    def get(self, stage_id: int) -> Stage:
        """One stage, with its hard limits when it has any."""
        return Stage.from_json(self._http.get(f"/api/stages/{stage_id}"))

    def create(self, name: str, description: str = "") -> Stage:
        """A new stage (409 when the name is taken)."""
        body = {"name": name, "description": description}
        return Stage.from_json(self._http.post("/api/stages", body))

    def update(self, stage_id: int, name: str, description: str = "") -> Stage:
        """Renames or re-describes a stage."""
        body = {"name": name, "description": description}
        return Stage.from_json(self._http.put(f"/api/stages/{stage_id}", body))

    def delete(self, stage_id: int) -> None:
        """Deletes a stage without runs or hard limits."""
        self._http.delete(f"/api/stages/{stage_id}")
