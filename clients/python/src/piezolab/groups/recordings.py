"""Uploaded recordings: ``/api/recordings`` — upload a CSV or MAT file (or a pandas
DataFrame), read a recording's samples back as numpy arrays, delete it."""

from __future__ import annotations

from pathlib import Path
from typing import Iterator, Optional, Union

import pandas as pd

from .._http import Transport
from ..recording import Recording
from ..types import Page, RecordingInfo

#: A file to upload: its bytes, or its path.
Upload = Union[bytes, str, Path]


class Recordings:
    """Recordings of a stage (sweeps, noise, loops) for identification and diagnosis."""

    def __init__(self, http: Transport) -> None:
        self._http = http

    def upload(self, data: Upload, name: str, *, input: str = "u", output: str = "y",
               time: Optional[str] = "t", sample_rate_hz: Optional[float] = None,
               format: Optional[str] = None, input_unit: Optional[str] = None,
               output_unit: Optional[str] = None, stage_id: Optional[int] = None) -> RecordingInfo:
        """Stores a CSV or MAT v5 file. The time column is ``time`` unless
        ``sample_rate_hz`` is given; ``format`` defaults to the file's extension, else csv."""
        if isinstance(data, (str, Path)):
            format = format or Path(data).suffix.lstrip(".").lower() or "csv"
            data = Path(data).read_bytes()
        if sample_rate_hz is not None:
            time = None
        params = {"name": name, "format": format or "csv", "input": input, "output": output,
                  "time": time, "sample_rate_hz": sample_rate_hz, "input_unit": input_unit,
                  "output_unit": output_unit, "stage_id": stage_id}
        r = self._http.request("POST", "/api/recordings", data=data,
                               params={k: v for k, v in params.items() if v is not None},
                               headers={"Content-Type": "application/octet-stream"})
        return RecordingInfo.from_json(r.json())

    def upload_dataframe(self, df: pd.DataFrame, name: str, *, input: str = "u",
                         output: str = "y", time: str = "t", **options: Optional[str]) -> RecordingInfo:
        """Stores the columns of a DataFrame (sent as CSV); ``time`` names its time column."""
        text = df.to_csv(index=False, float_format="%.17g").encode()
        return self.upload(text, name, input=input, output=output, time=time, format="csv",
                           **options)  # type: ignore[arg-type]

    def list(self, limit: int = 50, offset: int = 0) -> Page:
        """One page of recordings (descriptions, without samples)."""
        p = self._http.get("/api/recordings", limit=limit, offset=offset)
        items = [RecordingInfo.from_json(r) for r in p["items"]]
        return Page(items, p["total"], p["limit"], p["offset"])

    def all(self) -> Iterator[RecordingInfo]:
        """Every recording's description."""
        return self._http.walk("/api/recordings", RecordingInfo.from_json)

    def get(self, recording_id: int) -> RecordingInfo:
        """A recording's description: rate, length, columns and units."""
        return RecordingInfo.from_json(self._http.get(f"/api/recordings/{recording_id}"))

    def data(self, recording_id: int) -> Recording:
        """A recording's samples."""
        info = self.get(recording_id)
        units = {c.name: c.unit for c in info.columns}
        return Recording.from_csv(self.file(recording_id, "csv"), info.sample_rate_hz, units)

    def file(self, recording_id: int, format: str = "csv") -> bytes:
        """A recording as a file: ``csv``, ``json`` or ``mat``."""
        return self._http.bytes(f"/api/recordings/{recording_id}/data", format=format)

    def delete(self, recording_id: int) -> None:
        """Deletes a recording."""
        self._http.delete(f"/api/recordings/{recording_id}")
