"""Comparison tables of runs in the papers' Table 2/3 form (``GET /api/comparison``)
and their pandas form: a row per metric, a column per run."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional

import pandas as pd


@dataclass
class ComparisonColumn:
    """A run of the table: its id, label (the controller) and reference."""

    run_id: int
    label: str
    reference: str


@dataclass
class ComparisonRow:
    """A metric: its key (e.g. ``rmse_um``), its label, one value per run, the index
    of the best run and which way is better (``lower``, ``higher``, ...)."""

    key: str
    label: str
    values: list[Optional[float]]
    best: Optional[int]
    better: str


@dataclass
class Comparison:
    """The table as the server computes it."""

    title: str
    unit: str
    columns: list[ComparisonColumn]
    rows: list[ComparisonRow]

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "Comparison":
        """The table of ``GET /api/comparison?format=json``."""
        columns = [ComparisonColumn(c["run_id"], c["label"], c["reference"]) for c in d["columns"]]
        rows = [ComparisonRow(r["key"], r["label"], r["values"], r.get("best"), str(r["better"]))
                for r in d["rows"]]
        return cls(d["title"], d["unit"], columns, rows)

    def to_dataframe(self) -> pd.DataFrame:
        """A row per metric (indexed by its key), a column per run (named by its id);
        missing values are NaN. ``df.attrs`` holds the labels, references and the best
        run of each metric."""
        data = {c.run_id: [r.values[i] for r in self.rows] for i, c in enumerate(self.columns)}
        df = pd.DataFrame(data, index=[r.key for r in self.rows], dtype="float64")
        df.index.name = "metric"
        df.columns.name = "run_id"
        df.attrs["labels"] = {c.run_id: c.label for c in self.columns}
        df.attrs["references"] = {c.run_id: c.reference for c in self.columns}
        df.attrs["best"] = {r.key: (self.columns[r.best].run_id if r.best is not None else None)
                            for r in self.rows}
        df.attrs["unit"] = self.unit
        return df

    def best_run(self, key: str) -> Optional[int]:
        """The id of the run best in metric ``key`` (None when no run has a value)."""
        row = next(r for r in self.rows if r.key == key)
        return None if row.best is None else self.columns[row.best].run_id
