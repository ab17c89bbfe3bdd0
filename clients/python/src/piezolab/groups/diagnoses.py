"""Diagnoses: ``/api/diagnoses`` — the stored reports of the mismatch finder, their
plots, and accepting an augmented model as a new model."""

from __future__ import annotations

from typing import Iterator, Optional

from .._http import Transport
from ..types import Diagnosis, DiagnosisSummary, Model, Page, from_json


class Diagnoses:
    """Read, plot, accept and delete stored diagnoses (they are made by ``jobs.diagnose``)."""

    def __init__(self, http: Transport) -> None:
        self._http = http

    def list(self, limit: int = 50, offset: int = 0) -> Page:
        """One page of diagnoses with their verdicts."""
        p = self._http.get("/api/diagnoses", limit=limit, offset=offset)
        items = [from_json(DiagnosisSummary, d) for d in p["items"]]
        return Page(items, p["total"], p["limit"], p["offset"])

    def all(self) -> Iterator[DiagnosisSummary]:
        """Every diagnosis, summarised."""
        return self._http.walk("/api/diagnoses", lambda d: from_json(DiagnosisSummary, d))

    def get(self, diagnosis_id: int) -> Diagnosis:
        """A diagnosis with its report and augmented model."""
        return from_json(Diagnosis, self._http.get(f"/api/diagnoses/{diagnosis_id}"))

    def accept(self, diagnosis_id: int, name: str, stage_id: Optional[int] = None) -> Model:
        """Stores the augmented model as a new model."""
        body = {"name": name, "stage_id": stage_id}
        return from_json(Model, self._http.post(f"/api/diagnoses/{diagnosis_id}/accept", body))

    def plot(self, diagnosis_id: int, file: str = "residual.svg") -> bytes:
        """``residual``, ``overlay`` or ``bode``, as ``.svg`` or ``.png``."""
        return self._http.bytes(f"/api/diagnoses/{diagnosis_id}/plot/{file}")

    def delete(self, diagnosis_id: int) -> None:
        """Deletes a diagnosis."""
        self._http.delete(f"/api/diagnoses/{diagnosis_id}")
