"""A recording's samples as numpy arrays or a pandas DataFrame: the sample rate, the
time of the first sample, and named columns with their units. Read from the CSV the
server sends (``?format=csv``: a time column ``t``, then one column per signal; pandas'
C parser reads it fast, non-finite values included) or from its
``piezolab.recording/1`` JSON (``?format=json``), which carries the units itself."""

from __future__ import annotations

from dataclasses import dataclass
import io
from typing import Any, Iterator, Mapping

import numpy as np
import pandas as pd

#: The ``format`` field of the documents this module reads.
FORMAT = "piezolab.recording/1"


@dataclass
class Recording:
    """Uniformly sampled columns: sample ``i`` is at ``t0_s + i / sample_rate_hz`` s.

    A run's recording has the columns ``r`` (reference), ``u`` (command, V) and ``y``
    (position), r and y in the run's output unit.
    """

    sample_rate_hz: float
    t0_s: float
    columns: dict[str, np.ndarray]
    units: dict[str, str]

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> "Recording":
        """The recording of a ``piezolab.recording/1`` document."""
        if doc.get("format") != FORMAT:
            raise ValueError(f"not a {FORMAT} document: format {doc.get('format')!r}")
        columns = {c["name"]: np.asarray(c["values"], dtype=np.float64) for c in doc["columns"]}
        lengths = {len(v) for v in columns.values()}
        if len(lengths) > 1:
            raise ValueError(f"columns of different lengths: {sorted(lengths)}")
        units = {c["name"]: c["unit"] for c in doc["columns"]}
        return cls(float(doc["sample_rate_hz"]), float(doc["t0_s"]), columns, units)

    @classmethod
    def from_csv(cls, data: bytes, sample_rate_hz: float, units: Mapping[str, str]) -> "Recording":
        """The recording of a CSV download whose first column is the time ``t`` (s);
        the rate and the units come from the run's or the recording's description."""
        df = pd.read_csv(io.BytesIO(data), dtype="float64")
        if df.columns[0] != "t":
            raise ValueError(f"the first column is {df.columns[0]!r}, not the time t")
        t0_s = float(df["t"].iloc[0]) if len(df) else 0.0
        columns = {str(c): df[c].to_numpy() for c in df.columns[1:]}
        return cls(float(sample_rate_hz), t0_s, columns, {c: units.get(c, "") for c in columns})

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()), ()))

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self.columns)

    @property
    def t(self) -> np.ndarray:
        """The time of every sample, s."""
        return self.t0_s + np.arange(len(self), dtype=np.float64) / self.sample_rate_hz

    @property
    def duration_s(self) -> float:
        """Samples times the sample period, s."""
        return len(self) / self.sample_rate_hz

    def to_dataframe(self) -> pd.DataFrame:
        """The columns as a DataFrame with the time ``t`` (s) first; the units are in
        ``df.attrs["units"]`` and the rate in ``df.attrs["sample_rate_hz"]``."""
        df = pd.DataFrame({"t": self.t, **self.columns})
        df.attrs["units"] = {"t": "s", **self.units}
        df.attrs["sample_rate_hz"] = self.sample_rate_hz
        return df
