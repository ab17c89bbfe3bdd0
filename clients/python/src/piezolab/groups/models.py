"""Models: ``/api/models`` (``piezolab.model/1`` documents, validated by the server)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Iterator, Optional, Union

from .._http import Transport
from ..types import Model, Page, from_json

#: A model document: the parsed JSON, or the path of a model file.
Document = Union[dict[str, Any], str, Path]


def load_document(doc: Document) -> dict[str, Any]:
    """A document given as a dict, or read from the JSON file at a path."""
    if isinstance(doc, dict):
        return doc
    parsed: dict[str, Any] = json.loads(Path(doc).read_text())
    return parsed


class Models:
    """Store, read and delete stage models."""

    def __init__(self, http: Transport) -> None:
        self._http = http

    def list(self, limit: int = 50, offset: int = 0) -> Page:
        """One page of models, oldest first."""
        p = self._http.get("/api/models", limit=limit, offset=offset)
        return Page([from_json(Model, m) for m in p["items"]], p["total"], p["limit"], p["offset"])

    def all(self) -> Iterator[Model]:
        """Every model."""
        return self._http.walk("/api/models", lambda m: from_json(Model, m))

    def get(self, model_id: int) -> Model:
        """One model."""
        return from_json(Model, self._http.get(f"/api/models/{model_id}"))

    def create(self, name: str, model: Document, stage_id: Optional[int] = None,
               provenance: Optional[Any] = None) -> Model:
        """Stores a model document (a dict or a file's path) after the server has checked it."""
        body: dict[str, Any] = {"name": name, "model": load_document(model), "stage_id": stage_id}
        if provenance is not None:
            body["provenance"] = provenance
        return from_json(Model, self._http.post("/api/models", body))

    def delete(self, model_id: int) -> None:
        """Deletes a model (runs keep their copy)."""
        self._http.delete(f"/api/models/{model_id}")

    def bode(self, model_id: int, format: str = "svg", fmin_hz: Optional[float] = None,
             fmax_hz: Optional[float] = None) -> bytes:
        """The Bode diagram of the model's linear part, as SVG or PNG bytes."""
        return self._http.bytes(f"/api/models/{model_id}/bode", format=format,
                                fmin_hz=fmin_hz, fmax_hz=fmax_hz)
