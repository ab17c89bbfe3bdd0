"""The live-frame decoder against the worked examples of docs/live-frames.md (the
same hex blocks the Rust codec's tests read) and against the refusals it lists."""

from __future__ import annotations

import re
import struct
from pathlib import Path

import pytest

from piezolab import BucketsFrame, EndFrame, LiveDecodeError, StatusFrame, UnknownKind, decode
from piezolab.live import CLAMPED, buckets_table, dropped_between

DOC = Path(__file__).resolve().parents[3] / "docs" / "live-frames.md"


def example(name: str) -> bytes:
    """The bytes of the doc's hex block marked ``<!-- live-example: name -->``."""
    text = DOC.read_text()
    m = re.search(rf"<!-- live-example: {name} -->\s*```text\n(.*?)```", text, re.S)
    assert m, f"no example {name} in {DOC}"
    return bytes.fromhex(m.group(1))


def test_end_example_decodes_to_the_documented_frame() -> None:
    assert decode(example("end")) == EndFrame(seq=7, run_id=42, status="completed")


def test_status_example_decodes_to_the_documented_frame() -> None:
    f = decode(example("status"))
    assert isinstance(f, StatusFrame)
    assert (f.seq, f.run_id, f.ticks) == (3, 42, 20000)
    assert (f.lateness_p99_us, f.lateness_p999_us, f.lateness_max_us) == (12.5, 31.25, 80.0)
    assert (f.clamped, f.slew_limited, f.missed_deadlines, f.samples_dropped) == (2, 1, 0, 0)


def test_buckets_example_decodes_to_the_documented_frame() -> None:
    f = decode(example("buckets"))
    assert isinstance(f, BucketsFrame)
    assert (f.seq, f.run_id, f.sample_rate_hz, len(f.buckets)) == (0, 42, 20000.0, 1)
    b = f.buckets[0]
    assert (b.k0, b.n, b.flags) == (100, 20, CLAMPED)
    assert tuple(b.r) == (0.5, 1.5, 1.0) and tuple(b.y) == (0.25, 1.25, 0.75)
    assert tuple(b.u_v) == (1.0, 3.0, 2.0) and tuple(b.e) == (0.125, 0.375, 0.25)
    table = buckets_table([f])
    assert table.loc[0, "t_s"] == 100 / 20000 and table.loc[0, "u_v_max"] == 3.0


def with_header(msg: bytes, **fields: int) -> bytes:
    """``msg`` with header fields replaced."""
    magic, version, kind, res, seq, body_len, run_id = struct.unpack_from("<4sBBHIIq", msg)
    values = dict(version=version, kind=kind, seq=seq, body_len=body_len, run_id=run_id) | fields
    head = struct.pack("<4sBBHIIq", magic, values["version"], values["kind"], res,
                       values["seq"], values["body_len"], values["run_id"])
    return head + msg[24:]


@pytest.mark.parametrize("msg, field", [
    (example("end")[:20], "header"),
    (b"XXXX" + example("end")[4:], "magic"),
    (with_header(example("end"), version=2), "version"),
    (example("end")[:-1], "body_len"),
    (example("end") + b"\0", "body_len"),
    (with_header(example("status")[:-8], body_len=72), "body_len"),
    (with_header(example("buckets") + bytes(112), body_len=240), "bucket_count"),
    (example("end")[:28] + b"\xff" * 9, "status"),
])
def test_refused_frames_name_the_field(msg: bytes, field: str) -> None:
    with pytest.raises(LiveDecodeError) as e:
        decode(msg)
    assert e.value.field == field
    assert not isinstance(e.value, UnknownKind)


def test_an_unknown_kind_is_skippable_and_keeps_its_seq() -> None:
    with pytest.raises(UnknownKind) as e:
        decode(with_header(example("end"), kind=9, seq=11))
    assert (e.value.kind, e.value.seq, e.value.run_id) == (9, 11, 42)


def test_dropped_frames_count_across_the_wrap() -> None:
    assert dropped_between(4, 5) == 0
    assert dropped_between(4, 8) == 3
    assert dropped_between(2**32 - 1, 1) == 1
