"""Controller configurations: ``/api/configs`` (``piezolab.controller/1`` documents;
the server checks every gain before storing)."""

from __future__ import annotations

from typing import Any, Iterator

from .._http import Transport
from ..types import Config, Page, from_json
from .models import Document, load_document


class Configs:
    """Store, check, read, replace and delete controller configurations."""

    def __init__(self, http: Transport) -> None:
        self._http = http

    def list(self, limit: int = 50, offset: int = 0) -> Page:
        """One page of configurations, oldest first."""
        p = self._http.get("/api/configs", limit=limit, offset=offset)
        return Page([from_json(Config, c) for c in p["items"]], p["total"], p["limit"], p["offset"])

    def all(self) -> Iterator[Config]:
        """Every configuration."""
        return self._http.walk("/api/configs", lambda c: from_json(Config, c))

    def get(self, config_id: int) -> Config:
        """One configuration."""
        return from_json(Config, self._http.get(f"/api/configs/{config_id}"))

    def create(self, name: str, config: Document) -> Config:
        """Stores a controller document (a dict or a file's path); a refused gain raises
        :class:`~piezolab.ApiError` naming the field (e.g. ``config.controller.r0``)."""
        body = {"name": name, "config": load_document(config)}
        return from_json(Config, self._http.post("/api/configs", body))

    def validate(self, config: Document, name: str = "check") -> dict[str, Any]:
        """Checks a document without storing it: ``{"kind", "config"}`` (canonical)."""
        body = {"name": name, "config": load_document(config)}
        checked: dict[str, Any] = self._http.post("/api/configs/validate", body)
        return checked

    def update(self, config_id: int, name: str, config: Document) -> Config:
        """Replaces a stored configuration."""
        body = {"name": name, "config": load_document(config)}
        return from_json(Config, self._http.put(f"/api/configs/{config_id}", body))

    def delete(self, config_id: int) -> None:
        """Deletes a configuration."""
        self._http.delete(f"/api/configs/{config_id}")
