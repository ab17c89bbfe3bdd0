"""A run's live stream: the WebSocket ``GET /api/runs/{id}/live`` as an iterator of
decoded frames (:mod:`piezolab.live`), ending with the run's ``END`` frame."""

from __future__ import annotations

import json
from typing import Any, Iterator, Optional

import websocket

from ._http import Transport
from .errors import ApiError, UnknownKind
from .live import EndFrame, Frame, decode, dropped_between


class LiveStream:
    """The frames of one run as they come; use it as a context manager or iterate it.

    ``dropped`` counts the frames the server skipped because this client fell behind
    (gaps in ``seq``), ``unknown`` the frames of kinds this client does not know
    (skipped, as docs/live-frames.md asks), and ``end`` is the ``END`` frame once seen.
    """

    def __init__(self, transport: Transport, run_id: int, timeout_s: float = 30.0) -> None:
        self.run_id = run_id
        self.dropped = 0
        self.unknown = 0
        self.end: Optional[EndFrame] = None
        self._last_seq: Optional[int] = None
        self._ws = _connect(transport, f"/api/runs/{run_id}/live", timeout_s)

    def __enter__(self) -> "LiveStream":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Closes the WebSocket (the run goes on)."""
        self._ws.close()

    def __iter__(self) -> Iterator[Frame]:
        try:
            while self.end is None:
                msg = self._receive()
                if msg is None:
                    return
                frame = self._decode(msg)
                if frame is not None:
                    yield frame
        finally:
            self.close()

    def _receive(self) -> Optional[bytes]:
        """The next binary message; None once the server has closed the stream."""
        while True:
            try:
                opcode, data = self._ws.recv_data()
            except websocket.WebSocketConnectionClosedException:
                return None
            if opcode == websocket.ABNF.OPCODE_CLOSE:
                return None
            if opcode == websocket.ABNF.OPCODE_BINARY:
                return bytes(data)

    def _decode(self, msg: bytes) -> Optional[Frame]:
        try:
            frame = decode(msg)
            seq = frame.seq
        except UnknownKind as e:
            self.unknown += 1
            frame, seq = None, e.seq
        if self._last_seq is not None:
            self.dropped += dropped_between(self._last_seq, seq)
        self._last_seq = seq
        if isinstance(frame, EndFrame):
            self.end = frame
        return frame


def _connect(transport: Transport, path: str, timeout_s: float) -> websocket.WebSocket:
    """The open WebSocket, or the server's refusal (404, 409, 503...) as :class:`ApiError`."""
    try:
        return websocket.create_connection(
            transport.ws_url(path), header=transport.ws_headers(), timeout=timeout_s,
            suppress_origin=True)
    except websocket.WebSocketBadStatusException as e:
        raise ApiError(e.status_code, "GET", path, _body(e.resp_body)) from None


def _body(raw: Optional[bytes]) -> dict[str, Any]:
    try:
        body = json.loads(raw or b"")
        if isinstance(body, dict):
            return body
    except ValueError:
        pass
    return {"error": (raw or b"").decode("utf-8", "replace")[:500]}
