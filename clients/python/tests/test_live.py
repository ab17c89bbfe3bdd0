"""The live stream of a real run: every frame decodes, the buckets are the recorded
samples' min/max/mean, the command stays inside the stage's hard limits, and the
stream ends with the run's END frame."""

from __future__ import annotations

import numpy as np
import pytest

import piezolab
from conftest import SINE, Bench
from piezolab.live import CLAMPED
from server import Server, piezolab as cli

U_MAX_V = 4.0
Y_RANGE = (-1.0, 11.0)


@pytest.fixture
def limited(lab: piezolab.Client, server: Server, bench: Bench) -> Bench:
    """The bench's stage with hard limits 0-4 V (below what the sine needs) and a
    sensor range, set on the lab machine as an operator does."""
    cli("stage", "limits", "--data", str(server.data), "--stage", str(bench.stage.id),
        "--u-min", "0", "--u-max", str(U_MAX_V), "--slew-v-per-s", "20000",
        "--y-min", str(Y_RANGE[0]), "--y-max", str(Y_RANGE[1]))
    bench.stage = lab.stages.get(bench.stage.id)
    return bench


def collect(lab: piezolab.Client, b: Bench,
            duration_s: float) -> tuple[piezolab.Run, list, piezolab.LiveStream]:
    """A run of FF+MPC+I on the bench, its live frames as received, and the stream."""
    run = lab.runs.start(b.stage.id, b.model.id, b.ff_mpc_i.id, SINE, duration_s)
    with lab.runs.live(run.id) as stream:
        frames = list(stream)
    return lab.runs.wait(run.id, check=False), frames, stream


def test_the_stage_shows_the_limits_set_on_the_machine(limited: Bench) -> None:
    lim = limited.stage.limits
    assert lim is not None
    assert (lim.u_min_v, lim.u_max_v, lim.slew_v_per_s) == (0.0, U_MAX_V, 20000.0)
    assert (lim.y_min, lim.y_max) == Y_RANGE


def test_live_frames_stay_inside_the_stage_limits(lab: piezolab.Client, limited: Bench) -> None:
    run, frames, stream = collect(lab, limited, 1.0)
    buckets = [f for f in frames if isinstance(f, piezolab.BucketsFrame)]
    assert buckets and all(f.run_id == run.id and f.sample_rate_hz == 5000.0 for f in buckets)
    table = piezolab.buckets_table(frames)
    assert table["u_v_min"].min() >= 0.0 and table["u_v_max"].max() <= U_MAX_V
    assert table["u_v_max"].max() == pytest.approx(U_MAX_V)
    assert (table["flags"] & CLAMPED).any()
    assert table["y_min"].min() >= Y_RANGE[0] and table["y_max"].max() <= Y_RANGE[1]
    assert table["r_min"].min() >= -1e-9 and table["r_max"].max() <= 5.0 + 1e-9
    assert np.allclose(table["e_mean"], table["r_mean"] - table["y_mean"], atol=1e-9)
    assert any(isinstance(f, piezolab.StatusFrame) for f in frames)
    assert isinstance(frames[-1], piezolab.EndFrame) and stream.end is frames[-1]
    assert stream.end.status == run.status == "completed"


def test_live_buckets_are_the_recorded_samples(lab: piezolab.Client, bench: Bench) -> None:
    run, frames, stream = collect(lab, bench, 0.6)
    seqs = [f.seq for f in frames]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))) and stream.dropped == 0
    rec = lab.runs.recording(run.id)
    k_first = round(rec.t0_s * rec.sample_rate_hz)
    buckets = [b for f in frames if isinstance(f, piezolab.BucketsFrame) for b in f.buckets]
    assert all(b.k0 + b.n == c.k0 for b, c in zip(buckets, buckets[1:]))
    for b in buckets:
        i = b.k0 - k_first
        for name, col in (("r", "r"), ("y", "y"), ("u_v", "u")):
            seg = rec[col][i:i + b.n]
            got = getattr(b, name)
            assert (got.min, got.max) == (seg.min(), seg.max())
            assert got.mean == pytest.approx(seg.mean(), rel=1e-12, abs=1e-12)
    covered = sum(b.n for b in buckets)
    assert covered >= round(0.6 * 5000) * 0.9


def test_the_live_stream_of_an_ended_run_is_409(lab: piezolab.Client, bench: Bench) -> None:
    run = lab.runs.wait(lab.runs.start(bench.stage.id, bench.model.id, bench.mpc.id, SINE, 0.1).id)
    with pytest.raises(piezolab.ApiError) as e:
        lab.runs.live(run.id)
    assert e.value.status == 409 and "not running" in e.value.error


def test_the_live_stream_of_no_run_is_404(lab: piezolab.Client) -> None:
    with pytest.raises(piezolab.ApiError) as e:
        lab.runs.live(10**9)
    assert e.value.status == 404
