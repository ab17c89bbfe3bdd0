"""The client: one object for a lab server, its endpoints grouped by resource."""

from __future__ import annotations

import os
from typing import Any, Optional, Sequence

from ._http import DEFAULT_TIMEOUT_S, Transport
from .comparison import Comparison
from .groups.configs import Configs
from .groups.diagnoses import Diagnoses
from .groups.jobs import Jobs
from .groups.models import Models
from .groups.recordings import Recordings
from .groups.runs import Runs
from .groups.shares import Shares
from .groups.stages import Stages
from .types import ServerStatus, from_json

#: The server a client reaches when neither an address nor ``PIEZOLAB_URL`` is given.
DEFAULT_URL = "http://127.0.0.1:8080"


class Client:
    """A piezolab server's REST API.

    ``base_url`` defaults to ``$PIEZOLAB_URL``, else ``http://127.0.0.1:8080``; the
    token (``piezolab token create``) to ``$PIEZOLAB_TOKEN``. A server on loopback
    needs none; on any other address every call but the status, the API document
    and share views needs one.

    >>> lab = Client("http://127.0.0.1:8080")
    >>> run = lab.runs.wait(lab.runs.start(1, 1, 1, "sine:amp_um=2,freq_hz=5", 1.0).id)
    >>> df = lab.runs.recording(run.id).to_dataframe()
    """

    def __init__(self, base_url: Optional[str] = None, token: Optional[str] = None,
                 timeout_s: float = DEFAULT_TIMEOUT_S) -> None:
        base_url = base_url or os.environ.get("PIEZOLAB_URL") or DEFAULT_URL
        token = token if token is not None else os.environ.get("PIEZOLAB_TOKEN") or None
        self.http = Transport(base_url, token, timeout_s)
        self.stages = Stages(self.http)
        self.models = Models(self.http)
        self.configs = Configs(self.http)
        self.runs = Runs(self.http)
        self.recordings = Recordings(self.http)
        self.jobs = Jobs(self.http)
        self.diagnoses = Diagnoses(self.http)
        self.shares = Shares(self.http)

    @property
    def base_url(self) -> str:
        """The server's address."""
        return self.http.base_url

    def __repr__(self) -> str:
        return f"Client({self.base_url!r}, token={'set' if self.http.token else 'none'})"

    def status(self) -> ServerStatus:
        """The server's version, whether it needs tokens, and the runs going on."""
        return from_json(ServerStatus, self.http.get("/api/status"))

    def openapi(self) -> dict[str, Any]:
        """The OpenAPI 3 document of the server's API."""
        doc: dict[str, Any] = self.http.get("/api/openapi.json")
        return doc

    def comparison(self, run_ids: Sequence[int]) -> Comparison:
        """The papers' Table 2/3 of ended runs (``.to_dataframe()`` for pandas)."""
        return Comparison.from_json(self.http.get("/api/comparison", runs=_ids(run_ids)))

    def comparison_text(self, run_ids: Sequence[int], format: str = "md") -> str:
        """The same table as Markdown (``md``) or CSV (``csv``) text."""
        return self.http.request("GET", "/api/comparison",
                                 params={"runs": _ids(run_ids), "format": format}).text


def _ids(run_ids: Sequence[int]) -> str:
    return ",".join(str(int(i)) for i in run_ids)
