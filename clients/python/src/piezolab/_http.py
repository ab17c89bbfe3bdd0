"""The HTTP transport: one `requests` session against the server's base URL, the
bearer token, and the conversion of error answers into :class:`ApiError`."""

from __future__ import annotations

from typing import Any, Callable, Iterator, Optional, TypeVar
from urllib.parse import urlsplit

import requests

from .errors import ApiError

T = TypeVar("T")

#: Seconds a request may take (the server's own limit is 60 s).
DEFAULT_TIMEOUT_S = 65.0
#: Items asked for per page when a whole list is walked (the server allows 1-500).
PAGE_SIZE = 500


class Transport:
    """Requests to ``base_url`` with ``Authorization: Bearer <token>`` when a token is given."""

    def __init__(self, base_url: str, token: Optional[str] = None,
                 timeout_s: float = DEFAULT_TIMEOUT_S) -> None:
        parts = urlsplit(base_url)
        if parts.scheme not in ("http", "https") or not parts.netloc:
            raise ValueError(f"not an http(s) URL: {base_url!r}")
        self.base_url = base_url.rstrip("/")
        self.token = token
        self.timeout_s = timeout_s
        self.session = requests.Session()
        if token:
            self.session.headers["Authorization"] = f"Bearer {token}"

    def request(self, method: str, path: str, **kwargs: Any) -> requests.Response:
        """The answer to ``method path``; any status >= 400 raises :class:`ApiError`."""
        kwargs.setdefault("timeout", self.timeout_s)
        r = self.session.request(method, self.base_url + path, **kwargs)
        if r.status_code >= 400:
            raise ApiError(r.status_code, method, path, _error_body(r))
        return r

    def json(self, method: str, path: str, **kwargs: Any) -> Any:
        """The decoded JSON answer to ``method path``."""
        return self.request(method, path, **kwargs).json()

    def get(self, path: str, **params: Any) -> Any:
        """``GET path?params`` as JSON (parameters that are None are left out)."""
        return self.json("GET", path, params=_present(params))

    def post(self, path: str, body: Optional[Any] = None) -> Any:
        """``POST path`` with a JSON body, the answer as JSON."""
        return self.json("POST", path, json=body)

    def put(self, path: str, body: Any) -> Any:
        """``PUT path`` with a JSON body, the answer as JSON."""
        return self.json("PUT", path, json=body)

    def delete(self, path: str) -> None:
        """``DELETE path`` (the server answers 204)."""
        self.request("DELETE", path)

    def bytes(self, path: str, **params: Any) -> bytes:
        """``GET path?params`` as raw bytes (files, images)."""
        return self.request("GET", path, params=_present(params)).content

    def walk(self, path: str, convert: Callable[[dict[str, Any]], T],
             **params: Any) -> Iterator[T]:
        """Every item of a paged list, page after page."""
        offset = 0
        while True:
            page = self.get(path, limit=PAGE_SIZE, offset=offset, **params)
            for item in page["items"]:
                yield convert(item)
            offset += len(page["items"])
            if not page["items"] or offset >= page["total"]:
                return

    def ws_url(self, path: str) -> str:
        """The ``ws://`` (or ``wss://``) URL of ``path``."""
        scheme = "wss" if self.base_url.startswith("https:") else "ws"
        return scheme + self.base_url[self.base_url.index(":"):] + path

    def ws_headers(self) -> list[str]:
        """The headers a WebSocket handshake carries (the token, if any)."""
        return [f"Authorization: Bearer {self.token}"] if self.token else []


def _present(params: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in params.items() if v is not None}


def _error_body(r: requests.Response) -> dict[str, Any]:
    """The server's error JSON, or a body of the same shape around a non-JSON answer."""
    try:
        body = r.json()
    except ValueError:
        return {"error": r.text[:500] or r.reason, "field": None, "allowed": None}
    if isinstance(body, dict) and "error" in body:
        return body
    return {"error": str(body)[:500], "field": None, "allowed": None}
