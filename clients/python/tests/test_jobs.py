"""Jobs through the client: an uploaded recording identified into a stored model,
the mismatch finder on a run, gain tuning, each followed to its end with progress."""

from __future__ import annotations

import numpy as np
import pytest

import piezolab
from conftest import SINE, Bench


@pytest.fixture(scope="module")
def measured(lab: piezolab.Client) -> tuple[Bench, piezolab.Run]:
    from conftest import new_bench
    b = new_bench(lab)
    run = lab.runs.start(b.stage.id, b.model.id, b.ff_mpc_i.id, SINE, 2.5, label="for jobs")
    return b, lab.runs.wait(run.id)


def test_an_uploaded_dataframe_reads_back_sample_for_sample(lab: piezolab.Client,
                                                             measured: tuple) -> None:
    b, run = measured
    df = lab.runs.recording(run.id).to_dataframe()[["t", "u", "y"]]
    info = lab.recordings.upload_dataframe(df, "uploaded run", stage_id=b.stage.id,
                                           output_unit=run.output_unit)
    assert info.n_samples == len(df) and info.sample_rate_hz == pytest.approx(5000.0)
    assert [(c.name, c.unit) for c in info.columns] == [("u", "V"), ("y", run.output_unit)]
    back = lab.recordings.data(info.id)
    assert np.array_equal(back["u"], df["u"].to_numpy())
    assert np.array_equal(back["y"], df["y"].to_numpy())
    assert lab.recordings.get(info.id).name == "uploaded run"


def test_identification_stores_a_model_and_reports_progress(lab: piezolab.Client,
                                                            measured: tuple) -> None:
    b, run = measured
    df = lab.runs.recording(run.id).to_dataframe()
    rec = lab.recordings.upload_dataframe(df[["t", "u", "y"]], "for identification",
                                          output_unit=run.output_unit)
    seen: list[piezolab.Job] = []
    job = lab.jobs.identify_hysteresis(rec.id, "identified P-I", operators=8, fit_to_s=1.5)
    assert job.status == "queued" and job.kind == "identify_hysteresis"
    done = lab.jobs.wait(job.id, on_progress=seen.append)
    assert done.status == "done" and done.progress == 1.0
    progress = [j.progress for j in seen]
    assert progress == sorted(progress) and seen[-1].finished
    model = lab.models.get(done.result["model_id"])
    assert model.name == "identified P-I" and model.sample_rate_hz == pytest.approx(5000.0)
    figures = done.result["figures"] if "figures" in done.result else done.result
    assert 0 <= figures["validation_rmse_pct"] < 50


def test_a_job_that_cannot_start_is_refused_at_once(lab: piezolab.Client) -> None:
    with pytest.raises(piezolab.ApiError) as e:
        lab.jobs.diagnose(10**9, run_id=1)
    assert (e.value.status, e.value.field) == (422, "model_id")
    with pytest.raises(piezolab.ApiError) as e:
        lab.jobs.identify_hysteresis(10**9, "nothing")
    assert (e.value.status, e.value.field) == (422, "recording_id")


def test_a_diagnosis_of_a_run_is_stored_and_listed(lab: piezolab.Client, measured: tuple) -> None:
    b, run = measured
    job = lab.jobs.diagnose(b.model.id, run_id=run.id)
    snapshots = list(lab.jobs.follow(job.id))
    assert snapshots[-1].status == "done", snapshots[-1].error
    d = lab.diagnoses.get(snapshots[-1].result["diagnosis_id"])
    assert (d.model_id, d.run_id, d.input, d.output) == (b.model.id, run.id, "u", "y")
    assert d.effects == snapshots[-1].result["effects"]
    summary = next(s for s in lab.diagnoses.all() if s.id == d.id)
    assert summary.mismatch == d.report["mismatch"]
    assert b"<svg" in lab.diagnoses.plot(d.id, "residual.svg")[:300]
    # The simulator runs the model itself: nothing is missing, nothing to accept.
    assert d.report["mismatch"] is False and d.effects == []
    with pytest.raises(piezolab.ApiError) as e:
        lab.diagnoses.accept(d.id, "000 stage, diagnosed", stage_id=b.stage.id)
    assert e.value.status == 409 and "no mismatch" in e.value.error


def test_a_diagnosis_of_a_too_short_run_fails_saying_why(lab: piezolab.Client, bench: Bench) -> None:
    run = lab.runs.wait(lab.runs.start(bench.stage.id, bench.model.id, bench.mpc.id, SINE, 0.5).id)
    with pytest.raises(piezolab.JobFailed) as e:
        lab.jobs.wait(lab.jobs.diagnose(bench.model.id, run_id=run.id).id)
    assert e.value.job.status == "failed" and "at least 2 blocks" in e.value.job.error


def test_a_tune_job_stores_gains_within_the_margins(lab: piezolab.Client, bench: Bench) -> None:
    seen: list[float] = []
    job = lab.jobs.tune(bench.model.id, bench.mpc.id, duration_s=0.2,
                        references=["sine:amp_um=2,offset_um=2.5,freq_hz=10"])
    done = lab.jobs.wait(job.id, on_progress=lambda j: seen.append(j.progress))
    assert seen == sorted(seen) and seen[-1] == 1.0 and len(seen) >= 3
    report = done.result["report"]
    best = report["best"]
    assert best["eligible"] and best["gm_db"] >= 6.0 and best["pm_deg"] >= 45.0
    assert best["cost"] <= report["base"]["cost"]
    tuned = lab.configs.get(done.result["config_id"])
    assert tuned.name == f"{bench.mpc.name} (tuned)"
    gains = {k: v for k, v in best["gains"].items() if v is not None}
    assert {k: tuned.config["controller"][k] for k in gains} == gains


def test_tune_margins_outside_0_to_90_are_refused(lab: piezolab.Client, bench: Bench) -> None:
    with pytest.raises(piezolab.ApiError) as e:
        lab.jobs.tune(bench.model.id, bench.mpc.id, min_gm_db=120)
    assert (e.value.status, e.value.field, e.value.allowed) == (422, "min_gm_db", "0 to 90")
