"""The exceptions of the client: the server's error answers, failed jobs and runs,
refused live frames and waits that ran out of time."""

from __future__ import annotations

from typing import Any, Optional


class PiezolabError(Exception):
    """Base class of every error this package raises."""


class ApiError(PiezolabError):
    """An error answer of the REST API.

    The server answers every refused request with the JSON body
    ``{"error", "field", "allowed"}`` (server/src/serve/error.rs): ``error`` says
    what is wrong, ``field`` names the request field, query parameter or header at
    fault (``controller.r0``, ``duration_s``, ``Authorization``...), ``allowed`` what
    the field accepts (a range such as ``0 < duration_s <= 3600``).
    """

    def __init__(self, status: int, method: str, path: str, body: dict[str, Any]) -> None:
        self.status = status
        self.method = method
        self.path = path
        self.body = body
        self.error: str = str(body.get("error", ""))
        self.field: Optional[str] = body.get("field")
        self.allowed: Optional[str] = body.get("allowed")
        super().__init__(self._text())

    def _text(self) -> str:
        text = f"{self.method} {self.path}: HTTP {self.status}: {self.error}"
        if self.field:
            text += f" [field {self.field}"
            text += f"; allowed: {self.allowed}]" if self.allowed else "]"
        return text


class JobFailed(PiezolabError):
    """A background job ended ``failed``; ``job.error`` says why."""

    def __init__(self, job: Any) -> None:
        self.job = job
        super().__init__(f"job {job.id} ({job.kind}) failed: {job.error}")


class RunFailed(PiezolabError):
    """A run did not end the way the caller asked for (e.g. not ``completed``)."""

    def __init__(self, run: Any) -> None:
        self.run = run
        super().__init__(f"run {run.id} ended {run.status}: {run.end_reason}")


class WaitTimeout(PiezolabError):
    """A run or a job did not end within the time given."""


class LiveDecodeError(PiezolabError):
    """A live frame that docs/live-frames.md refuses, naming the field and its offset."""

    def __init__(self, field: str, offset: int, message: str) -> None:
        self.field = field
        self.offset = offset
        super().__init__(f"live frame: `{field}` at byte {offset}: {message}")


class UnknownKind(LiveDecodeError):
    """A frame of a kind this client does not know: skip it, but count its ``seq``."""

    def __init__(self, kind: int, seq: int, run_id: int) -> None:
        self.kind = kind
        self.seq = seq
        self.run_id = run_id
        super().__init__("kind", 5, f"unknown kind {kind} (frame {seq} of run {run_id})")
