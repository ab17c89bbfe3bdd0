"""Runs on the simulator through the client: a run's recording has the samples its
duration and rate give, its metrics follow from those samples, and stop, e-stop,
gain swaps and refusals do what the API says."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

import piezolab
from conftest import SINE, Bench
from server import Server, piezolab as cli


def start(lab: piezolab.Client, b: Bench, duration_s: float, config: piezolab.Config) -> piezolab.Run:
    return lab.runs.start(b.stage.id, b.model.id, config.id, SINE, duration_s, label=config.name)


def test_a_completed_run_records_duration_times_rate_samples(lab: piezolab.Client, bench: Bench) -> None:
    run = lab.runs.wait(start(lab, bench, 0.4, bench.ff_mpc_i).id)
    assert run.status == "completed" and run.sample_rate_hz == 5000.0
    report = lab.runs.report(run.id)
    assert report["tracked_samples"] == round(0.4 * 5000)
    rec = lab.runs.recording(run.id)
    assert len(rec) == run.samples == report["samples"]
    # After the tracked samples, the recording holds the ramp to the safe output (0 V).
    ramp = rec["u"][report["tracked_samples"]:]
    assert 1 <= len(ramp) <= 50 and ramp[-1] == 0.0
    assert rec.units == {"r": run.output_unit, "u": "V", "y": run.output_unit}
    df = rec.to_dataframe()
    assert list(df.columns) == ["t", "r", "u", "y"]
    assert np.allclose(np.diff(df["t"]), 1 / 5000)
    csv = lab.runs.recording_file(run.id, "csv").decode()
    assert csv.startswith("t,r,u,y\n") and len(csv.splitlines()) == len(rec) + 1
    as_json = piezolab.Recording.from_json(json.loads(lab.runs.recording_file(run.id, "json")))
    assert as_json.units == rec.units and as_json.t0_s == rec.t0_s == 0.0
    assert all(np.array_equal(as_json[c], rec[c]) for c in "ruy")


def test_the_metrics_are_those_of_the_recorded_samples(lab: piezolab.Client, bench: Bench) -> None:
    run = lab.runs.wait(start(lab, bench, 0.4, bench.mpc).id)
    rec = lab.runs.recording(run.id)
    n = lab.runs.report(run.id)["tracked_samples"]
    e = rec["r"][:n] - rec["y"][:n]
    assert run.metrics is not None
    assert run.metrics.rmse_um == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-9)
    assert run.metrics.maxe_um == pytest.approx(np.max(np.abs(e)), rel=1e-9)
    r = rec["r"][:n]
    span = r.max() - r.min()
    assert run.metrics.rmse_pct == pytest.approx(100 * run.metrics.rmse_um / span, rel=1e-9)
    # 000's reference: 2.5 (1 - cos 2πft) V, sampled from t = 0.
    t = np.arange(n) / 5000
    assert np.allclose(r, 2.5 * (1 - np.cos(2 * np.pi * 5 * t)), atol=1e-9)


def test_a_stopped_run_keeps_what_it_recorded(lab: piezolab.Client, bench: Bench) -> None:
    run = start(lab, bench, 30.0, bench.mpc)
    assert run.running and run.id in lab.status().running
    time.sleep(0.5)
    stopped = lab.runs.stop(run.id)
    assert stopped.status == "stopped"
    assert 0 < stopped.samples < 30 * 5000
    assert len(lab.runs.recording(run.id)) == stopped.samples
    assert [e.kind for e in lab.runs.events(run.id)] == ["stop"]
    assert lab.runs.wait(run.id).status == "stopped"


def test_a_stop_ramps_to_the_safe_output_at_the_stages_slew_limit(
        lab: piezolab.Client, server: Server, bench: Bench) -> None:
    slew_v_per_s = 100.0
    cli("stage", "limits", "--data", str(server.data), "--stage", str(bench.stage.id),
        "--u-min", "0", "--u-max", "10", "--slew-v-per-s", str(slew_v_per_s))
    run = start(lab, bench, 30.0, bench.mpc)
    time.sleep(0.4)
    lab.runs.stop(run.id)
    rec = lab.runs.recording(run.id)
    tracked = lab.runs.report(run.id)["tracked_samples"]
    step_v = slew_v_per_s / rec.sample_rate_hz
    assert np.abs(np.diff(rec["u"])).max() <= step_v * (1 + 1e-9)
    ramp = rec["u"][tracked:]
    assert ramp[-1] == 0.0 and np.all(np.diff(ramp) < 0)
    assert len(ramp) == pytest.approx(rec["u"][tracked - 1] / step_v, abs=2)


def test_an_estop_ends_the_run_and_logs_its_latency(lab: piezolab.Client, bench: Bench) -> None:
    run = start(lab, bench, 30.0, bench.mpc)
    time.sleep(0.3)
    ended = lab.runs.estop(run.id)
    assert ended.status not in ("running", "completed")
    estop = [e for e in lab.runs.events(run.id) if e.kind == "estop"]
    assert len(estop) == 1 and 0 < estop[0].detail["latency_us"] < 2e6
    with pytest.raises(piezolab.RunFailed) as e:
        lab.runs.wait(run.id)
    assert e.value.run.id == run.id
    with pytest.raises(piezolab.ApiError) as again:
        lab.runs.estop(run.id)
    assert again.value.status == 409


def test_a_busy_stage_refuses_a_second_run_naming_stage_id(lab: piezolab.Client, bench: Bench) -> None:
    run = start(lab, bench, 30.0, bench.mpc)
    try:
        with pytest.raises(piezolab.ApiError) as e:
            start(lab, bench, 1.0, bench.mpc)
        assert (e.value.status, e.value.field) == (409, "stage_id")
        assert str(run.id) in e.value.error
    finally:
        lab.runs.stop(run.id)


@pytest.mark.parametrize("field, change, allowed", [
    ("duration_s", {"duration_s": 0}, "0 < duration_s <= 3600"),
    ("duration_s", {"duration_s": 3601}, "0 < duration_s <= 3600"),
    ("reference", {"reference": "sine:amp_um=oops"}, None),
    ("config_id", {"config_id": 10**9}, "the id of an existing config"),
])
def test_a_refused_start_names_the_field(lab: piezolab.Client, bench: Bench, field: str,
                                         change: dict, allowed: str) -> None:
    args = dict(stage_id=bench.stage.id, model_id=bench.model.id, config_id=bench.mpc.id,
                reference=SINE, duration_s=1.0) | change
    with pytest.raises(piezolab.ApiError) as e:
        lab.runs.start(**args)
    assert e.value.status == 422 and e.value.field == field
    if allowed is not None:
        assert e.value.allowed == allowed
    assert lab.runs.list(stage_id=bench.stage.id).total == 0


def test_gains_swapped_during_a_run_are_logged(lab: piezolab.Client, bench: Bench) -> None:
    run = start(lab, bench, 30.0, bench.mpc)
    try:
        time.sleep(0.2)
        assert lab.runs.swap_config(run.id, config_id=bench.ff_mpc_i.id).running
    finally:
        lab.runs.stop(run.id)
    kinds = [e.kind for e in lab.runs.events(run.id)]
    assert kinds == ["swap", "stop"]


def test_runs_list_by_stage_and_delete(lab: piezolab.Client, bench: Bench) -> None:
    run = lab.runs.wait(start(lab, bench, 0.1, bench.mpc).id)
    assert [r.id for r in lab.runs.all(stage_id=bench.stage.id)] == [run.id]
    assert lab.runs.plot(run.id, "trace.svg")[:300].find(b"<svg") >= 0
    lab.runs.delete(run.id)
    with pytest.raises(piezolab.ApiError) as e:
        lab.runs.get(run.id)
    assert e.value.status == 404
