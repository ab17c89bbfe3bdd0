"""The server's resources as dataclasses: what the REST API answers (the body types
of ``api::lab`` in the Rust workspace). Fields the server adds later are kept in
``extra`` rather than refused."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Optional, TypeVar

T = TypeVar("T")


def from_json(cls: type[T], data: dict[str, Any], **nested: Any) -> T:
    """``cls`` built from the fields of ``data`` it declares (``nested`` replaces some);
    the fields it does not declare go to ``extra``."""
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    kwargs = {k: v for k, v in data.items() if k in names and k != "extra"}
    kwargs.update(nested)
    kwargs["extra"] = {k: v for k, v in data.items() if k not in names}
    return cls(**kwargs)


@dataclass
class ServerStatus:
    """``GET /api/status``: the version, whether tokens are needed, the runs going on."""

    version: str
    token_required: bool
    running: list[int]
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class Page:
    """One page of a list: ``items`` of ``total``, from ``offset``."""

    items: list[Any]
    total: int
    limit: int
    offset: int


@dataclass
class HardLimits:
    """A stage's hard limits, set on the lab machine (``piezolab stage limits``)."""

    u_min_v: float
    u_max_v: float
    slew_v_per_s: float
    safe_output_v: Optional[float] = None
    y_min: Optional[float] = None
    y_max: Optional[float] = None
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class Stage:
    """A stage, with its hard limits when it has any."""

    id: int
    name: str
    description: str
    created_at: str
    limits: Optional[HardLimits] = None
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "Stage":
        limits = d.get("limits")
        return from_json(cls, d, limits=from_json(HardLimits, limits) if limits else None)


@dataclass
class Model:
    """A stored ``piezolab.model/1`` document."""

    id: int
    name: str
    stage_id: Optional[int]
    sample_rate_hz: float
    model: dict[str, Any]
    provenance: Any
    created_at: str
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class Config:
    """A stored ``piezolab.controller/1`` document; ``kind`` is its controller's kind."""

    id: int
    name: str
    kind: str
    config: dict[str, Any]
    created_at: str
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class RunMetrics:
    """A finished run's metrics: the papers' (RMSE, MAXE, ...) and the loop's timing."""

    rmse_um: Optional[float] = None
    maxe_um: Optional[float] = None
    rmse_pct: Optional[float] = None
    maxe_pct: Optional[float] = None
    j_m_um: Optional[float] = None
    j_e_um: Optional[float] = None
    rise_time_s: Optional[float] = None
    settling_time_s: Optional[float] = None
    overshoot_pct: Optional[float] = None
    n_v: Optional[float] = None
    bandwidth_hz: Optional[float] = None
    lateness_p999_us: Optional[float] = None
    missed_deadlines: Optional[int] = None
    extra: dict[str, Any] = field(default_factory=dict)


#: The statuses of a run that has ended normally or was stopped by request.
ENDED_OK = ("completed", "stopped")


@dataclass
class Run:
    """A run: its set-up, its status, and its metrics once it has ended."""

    id: int
    stage_id: int
    model_id: Optional[int]
    config_id: Optional[int]
    label: str
    reference: str
    duration_s: float
    backend: str
    extra_physics: Optional[str]
    software_version: str
    sample_rate_hz: float
    output_unit: str
    status: str
    end_reason: Optional[str]
    samples: int
    created_at: str
    started_at: Optional[str] = None
    ended_at: Optional[str] = None
    metrics: Optional[RunMetrics] = None
    warnings: list[str] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "Run":
        m = d.get("metrics")
        return from_json(cls, d, metrics=from_json(RunMetrics, m) if m else None)

    @property
    def running(self) -> bool:
        """Whether the loop is still going."""
        return self.status == "running"


@dataclass
class RunEvent:
    """Something that happened during a run: a gain change, a stop, an e-stop."""

    at: str
    kind: str
    detail: Any
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class Column:
    """A column of a stored recording: its name and unit."""

    name: str
    unit: str
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class RecordingInfo:
    """An uploaded recording's description (its samples: ``recordings.data``)."""

    id: int
    stage_id: Optional[int]
    name: str
    source_format: str
    sample_rate_hz: float
    t0_s: float
    n_samples: int
    columns: list[Column]
    created_at: str
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "RecordingInfo":
        return from_json(cls, d, columns=[from_json(Column, c) for c in d["columns"]])


@dataclass
class Job:
    """A background job: identification, diagnosis, tuning or a machine check.

    ``status`` goes ``queued`` → ``running`` → ``done`` or ``failed``; ``progress``
    from 0 to 1; ``result`` once done (e.g. ``model_id``, ``diagnosis_id``,
    ``config_id``), ``error`` once failed.
    """

    id: int
    kind: str
    status: str
    progress: float
    request: Any
    created_at: str
    result: Optional[dict[str, Any]] = None
    error: Optional[str] = None
    finished_at: Optional[str] = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def finished(self) -> bool:
        """Whether the job has ended, done or failed."""
        return self.status in ("done", "failed")


@dataclass
class DiagnosisSummary:
    """A stored diagnosis as listed: what it compared and its verdict."""

    id: int
    model_id: Optional[int]
    recording_id: Optional[int]
    run_id: Optional[int]
    mismatch: bool
    effects: list[str]
    rmse_before_um: float
    rmse_after_um: float
    unit: str
    created_at: str
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class Diagnosis:
    """A stored diagnosis: the report (docs/diagnosis-format.md) and the augmented model."""

    id: int
    model_id: Optional[int]
    recording_id: Optional[int]
    run_id: Optional[int]
    input: str
    output: str
    report: dict[str, Any]
    augmented_model: dict[str, Any]
    created_at: str
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def effects(self) -> list[str]:
        """The effects the finder named (empty when the model matches)."""
        return [f["effect"] for f in self.report.get("findings", [])]


@dataclass
class Share:
    """A read-only share link; ``token`` and ``url`` only in the answer to its creation."""

    id: int
    kind: str
    run_ids: list[int]
    created_at: str
    revoked_at: Optional[str] = None
    token: Optional[str] = None
    url: Optional[str] = None
    extra: dict[str, Any] = field(default_factory=dict)
