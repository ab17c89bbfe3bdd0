"""The live frames of ``GET /api/runs/{id}/live``, format version 1
(docs/live-frames.md): decoding one binary WebSocket message into a frame, and the
buckets of many frames as a table.

Every frame starts with a 24-byte little-endian header (magic ``PZLV``, version,
kind, seq, body length, run id). ``BUCKETS`` frames carry min/max/mean of r, y, u
and e over consecutive buckets of samples, ``STATUS`` frames the loop's telemetry,
and the last frame, ``END``, how the run ended.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any, Iterable, NamedTuple, Union

import pandas as pd

from .errors import LiveDecodeError, UnknownKind

VERSION = 1
MAGIC = b"PZLV"
HEADER = struct.Struct("<4sBBHIIq")
BUCKETS_HEAD = struct.Struct("<dI4x")
BUCKET = struct.Struct("<QIB3x12d")
STATUS = struct.Struct("<Q3d6Q")
END_HEAD = struct.Struct("<I")

KIND_BUCKETS, KIND_STATUS, KIND_END = 1, 2, 3

#: Bucket flag bits: at least one sample of the bucket had the event.
CLAMPED, SLEW_LIMITED, MISSING_READING, QP_FALLBACK, MISSED_DEADLINE = 1, 2, 4, 8, 16


class MinMaxMean(NamedTuple):
    """A signal over one bucket."""

    min: float
    max: float
    mean: float


@dataclass(frozen=True)
class Bucket:
    """Samples ``k0 .. k0 + n`` of the run reduced to min, max and mean of each signal
    (r, y, e in the model's output unit, u in volts)."""

    k0: int
    n: int
    flags: int
    r: MinMaxMean
    y: MinMaxMean
    u_v: MinMaxMean
    e: MinMaxMean


@dataclass(frozen=True)
class BucketsFrame:
    """Kind 1: consecutive buckets of the signals, oldest first."""

    seq: int
    run_id: int
    sample_rate_hz: float
    buckets: list[Bucket]


@dataclass(frozen=True)
class StatusFrame:
    """Kind 2: the loop's telemetry since the start of the run."""

    seq: int
    run_id: int
    ticks: int
    lateness_p99_us: float
    lateness_p999_us: float
    lateness_max_us: float
    missed_deadlines: int
    clamped: int
    slew_limited: int
    missing_readings: int
    qp_fallbacks: int
    samples_dropped: int


@dataclass(frozen=True)
class EndFrame:
    """Kind 3: the run is over; ``status`` is ``completed``, ``stopped`` or ``aborted: ...``."""

    seq: int
    run_id: int
    status: str


Frame = Union[BucketsFrame, StatusFrame, EndFrame]


def decode(msg: bytes) -> Frame:
    """The frame of one binary message; :class:`LiveDecodeError` names what is wrong
    (and :class:`UnknownKind`, a subclass, a kind to skip)."""
    if len(msg) < HEADER.size:
        raise LiveDecodeError("header", len(msg), f"the frame ends after {len(msg)} bytes")
    magic, version, kind, _, seq, body_len, run_id = HEADER.unpack_from(msg, 0)
    if magic != MAGIC:
        raise LiveDecodeError("magic", 0, f"{magic!r} is not {MAGIC!r}")
    if version != VERSION:
        raise LiveDecodeError("version", 4, f"version {version}; this client reads {VERSION}"
                              " (the server speaks a newer format)")
    end = HEADER.size + body_len
    if len(msg) < end:
        raise LiveDecodeError("body_len", 12, f"{body_len} bytes announced, {len(msg) - 24} sent")
    if len(msg) > end:
        raise LiveDecodeError("body_len", end, f"{len(msg) - end} bytes beyond body_len")
    if kind == KIND_BUCKETS:
        return _buckets(msg, seq, run_id, body_len)
    if kind == KIND_STATUS:
        return _status(msg, seq, run_id, body_len)
    if kind == KIND_END:
        return _end(msg, seq, run_id, body_len)
    raise UnknownKind(kind, seq, run_id)


def _buckets(msg: bytes, seq: int, run_id: int, body_len: int) -> BucketsFrame:
    if body_len < BUCKETS_HEAD.size:
        raise LiveDecodeError("bucket_count", 32, "the frame ends inside the BUCKETS head")
    rate_hz, count = BUCKETS_HEAD.unpack_from(msg, 24)
    if body_len != BUCKETS_HEAD.size + BUCKET.size * count:
        raise LiveDecodeError("bucket_count", 32, f"{count} buckets do not fill {body_len} bytes")
    buckets = [_bucket(BUCKET.unpack_from(msg, 40 + BUCKET.size * i)) for i in range(count)]
    return BucketsFrame(seq, run_id, rate_hz, buckets)


def _bucket(v: tuple[Any, ...]) -> Bucket:
    k0, n, flags, *x = v
    return Bucket(k0, n, flags, MinMaxMean(*x[0:3]), MinMaxMean(*x[3:6]),
                  MinMaxMean(*x[6:9]), MinMaxMean(*x[9:12]))


def _status(msg: bytes, seq: int, run_id: int, body_len: int) -> StatusFrame:
    if body_len != STATUS.size:
        raise LiveDecodeError("body_len", 12, f"a STATUS body of {body_len} bytes, not 80")
    return StatusFrame(seq, run_id, *STATUS.unpack_from(msg, 24))


def _end(msg: bytes, seq: int, run_id: int, body_len: int) -> EndFrame:
    if body_len < END_HEAD.size:
        raise LiveDecodeError("status_len", 24, "the frame ends inside status_len")
    (n,) = END_HEAD.unpack_from(msg, 24)
    if body_len != END_HEAD.size + n:
        raise LiveDecodeError("status_len", 24, f"{n} bytes of text do not fill {body_len}")
    try:
        return EndFrame(seq, run_id, msg[28:28 + n].decode("utf-8"))
    except UnicodeDecodeError as e:
        raise LiveDecodeError("status", 28 + e.start, "not UTF-8") from None


def dropped_between(prev: int, seq: int) -> int:
    """Frames missed between frame ``prev`` and frame ``seq`` (``seq`` wraps at 2³²)."""
    return (seq - prev - 1) % (1 << 32)


#: The columns of :func:`buckets_table`.
TABLE_COLUMNS = ["t_s", "k0", "n", "flags"] + [
    f"{name}_{stat}" for name in ("r", "y", "u_v", "e") for stat in ("min", "max", "mean")]


def buckets_table(frames: Iterable[Frame]) -> pd.DataFrame:
    """The buckets of ``frames`` as one table, a row per bucket: ``t_s`` (time of its
    first sample), ``k0``, ``n``, ``flags`` and ``{r,y,u_v,e}_{min,max,mean}``."""
    rows = []
    for f in frames:
        if not isinstance(f, BucketsFrame):
            continue
        for b in f.buckets:
            row: dict[str, float] = {"t_s": b.k0 / f.sample_rate_hz, "k0": b.k0,
                                     "n": b.n, "flags": b.flags}
            for name in ("r", "y", "u_v", "e"):
                for stat, value in getattr(b, name)._asdict().items():
                    row[f"{name}_{stat}"] = value
            rows.append(row)
    return pd.DataFrame(rows, columns=TABLE_COLUMNS)
