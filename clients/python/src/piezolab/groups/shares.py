"""Share links: ``/api/shares`` — read-only views of a run or a comparison that need
only their token, and reading such a view (``/api/share/{token}``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

from .._http import Transport
from ..comparison import Comparison
from ..recording import Recording
from ..types import Run, Share, from_json


class Shares:
    """Make, list and revoke share links; read what a link shows."""

    def __init__(self, http: Transport) -> None:
        self._http = http

    def share_run(self, run_id: int) -> Share:
        """A link to one run; its ``token`` and ``url`` are shown only now."""
        return from_json(Share, self._http.post("/api/shares", {"kind": "run", "run_id": run_id}))

    def share_comparison(self, run_ids: Sequence[int]) -> Share:
        """A link to the comparison of 1 to 20 runs."""
        body = {"kind": "comparison", "run_ids": list(run_ids)}
        return from_json(Share, self._http.post("/api/shares", body))

    def list(self) -> list[Share]:
        """Every share link (without tokens), revoked ones included."""
        return [from_json(Share, s) for s in self._http.get("/api/shares")]

    def revoke(self, share_id: int) -> None:
        """Revokes a link: its token stops working at once."""
        self._http.delete(f"/api/shares/{share_id}")

    def url(self, share: Share) -> str:
        """The full address of a new link's page."""
        if share.url is None:
            raise ValueError(f"share {share.id}: the URL is only in the answer to its creation")
        return self._http.base_url + share.url

    def view(self, token: str) -> "SharedView":
        """What the link of ``token`` shows (the token is the only credential needed)."""
        d = self._http.get(f"/api/share/{token}")
        table = Comparison.from_json(d["table"]) if d.get("table") else None
        return SharedView(d["kind"], [Run.from_json(r) for r in d["runs"]], table)

    def recording(self, token: str, run_id: Optional[int] = None) -> Recording:
        """A shared run's samples (``run_id`` defaults to the link's first run)."""
        doc = self._http.get(f"/api/share/{token}/recording", run_id=run_id, format="json")
        return Recording.from_json(doc)


@dataclass
class SharedView:
    """A shared run or comparison: ``kind``, the runs, and their table when all have metrics."""

    kind: str
    runs: list[Run]
    table: Optional[Comparison]
