#!/usr/bin/env python3
"""A script client of the piezolab REST API, through the `piezolab` Python package.

Creates a stage, stores 000's stage model and two controller configurations (MPC
and FF+MPC+I), runs each on the built-in simulator, waits for them, downloads the
comparison table (Markdown, CSV and a pandas DataFrame) and a recording (as numpy
arrays), makes a share link, and runs the mismatch finder on the last run's
recording against the model (a job; a recording under 2 s is refused by the finder,
which the job reports). Exits non-zero, saying which step failed, if any step fails.

    pip install ./clients/python
    python3 examples/client.py http://127.0.0.1:8080 [--token TOKEN]
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import requests

import piezolab

EXAMPLES = pathlib.Path(__file__).resolve().parent
REFERENCE = "sine:amp_um=2.5,offset_um=2.5,freq_hz=5,phase_rad=-1.5707963267948966"


class StepFailed(Exception):
    """A step of the script did not do what it should."""


def refused_gain(lab: piezolab.Client) -> None:
    """A refused gain set: the server names the field and stores nothing."""
    bad = example("mpc")
    bad["controller"]["r0"] = -1.0
    try:
        lab.configs.create("bad", bad)
    except piezolab.ApiError as e:
        if e.status != 422 or not e.field:
            raise StepFailed(f"the bad gain was refused with {e.status}, field {e.field}") from e
        print(f"refused as expected: {e.field}: {e.error}")
        return
    raise StepFailed("a negative r0 was stored")


def example(name: str) -> dict:
    """An example document of examples/."""
    return json.loads((EXAMPLES / f"{name}.json").read_text())


def run_both(lab: piezolab.Client, stage: piezolab.Stage, model: piezolab.Model,
             duration_s: float) -> list[piezolab.Run]:
    """MPC and FF+MPC+I on the stage, one after the other, each waited for."""
    runs = []
    for label, name in [("MPC", "mpc"), ("FF+MPC+I", "ff-mpc-i")]:
        config = lab.configs.create(label, EXAMPLES / f"{name}.json")
        run = lab.runs.start(stage.id, model.id, config.id, REFERENCE, duration_s, label=label)
        print(f"run {run.id} ({label}) started")
        try:
            run = lab.runs.wait(run.id)
        except piezolab.RunFailed as e:
            raise StepFailed(str(e)) from e
        m = run.metrics
        if m is None or run.status != "completed":
            raise StepFailed(f"run {run.id} ended {run.status} without metrics")
        print(f"run {run.id} ({label}): RMSE {m.rmse_um:.5f}, MAXE {m.maxe_um:.5f} "
              f"({m.rmse_pct:.3f} % / {m.maxe_pct:.3f} % of the range)")
        runs.append(run)
    return runs


def tables(lab: piezolab.Client, runs: list[piezolab.Run]) -> None:
    """The comparison as Markdown, CSV and a DataFrame, and a recording's length."""
    ids = [r.id for r in runs]
    md = lab.comparison_text(ids, "md")
    if "RMSE" not in md:
        raise StepFailed(f"the comparison table has no RMSE row:\n{md}")
    print(md)
    if not lab.comparison_text(ids, "csv").startswith("metric,"):
        raise StepFailed("the comparison CSV has no header")
    df = lab.comparison(ids).to_dataframe()
    print(f"best RMSE: run {df.loc['rmse_um'].idxmin()} ({df.loc['rmse_um'].min():.5f})")
    rec = lab.runs.recording(runs[-1].id)
    if len(rec) != runs[-1].samples:
        raise StepFailed(f"the recording has {len(rec)} samples, the run {runs[-1].samples}")
    print(f"recording of run {runs[-1].id}: {len(rec)} samples at {rec.sample_rate_hz:g} Hz, "
          f"y from {rec['y'].min():.4f} to {rec['y'].max():.4f} {rec.units['y']}")


def share(lab: piezolab.Client, runs: list[piezolab.Run]) -> None:
    """A share link of the comparison, and its page fetched without credentials."""
    link = lab.shares.share_comparison([r.id for r in runs])
    url = lab.shares.url(link)
    page = requests.get(url, timeout=30)
    if page.status_code != 200:
        raise StepFailed(f"the share page answered {page.status_code}")
    print(f"share link: {url}")


def diagnose(lab: piezolab.Client, model: piezolab.Model, run: piezolab.Run,
             duration_s: float) -> None:
    """The mismatch finder on the run's recording, with its progress."""
    job = lab.jobs.diagnose(model.id, run_id=run.id)
    try:
        job = lab.jobs.wait(job.id, timeout_s=120)
    except piezolab.JobFailed as e:
        error = e.job.error or ""
        if duration_s >= 2.0 or "at least 2 blocks" not in error:
            raise StepFailed(str(e)) from e
        print(f"diagnosis refused as expected for a {duration_s} s run: {error}")
        return
    d = lab.diagnoses.get(job.result["diagnosis_id"])
    print(f"diagnosis {d.id} of run {run.id}: {', '.join(d.effects) or 'no mismatch'}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("base_url")
    p.add_argument("--token", help="API token (servers on a non-loopback address)")
    p.add_argument("--duration-s", type=float, default=1.0)
    a = p.parse_args()
    lab = piezolab.Client(a.base_url, a.token)

    status = lab.status()
    print(f"server {status.version}, token required: {status.token_required}")
    stage = lab.stages.create(f"client.py stage {time.time():.0f}", "simulated 000 stage")
    model = lab.models.create("000 stage", EXAMPLES / "ming2018-stage.json", stage.id,
                              provenance={"source": "examples/ming2018-stage.json"})
    refused_gain(lab)
    runs = run_both(lab, stage, model, a.duration_s)
    tables(lab, runs)
    share(lab, runs)
    diagnose(lab, model, runs[-1], a.duration_s)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except (StepFailed, piezolab.PiezolabError) as e:
        print(f"client.py: FAILED: {e}", file=sys.stderr)
        sys.exit(1)
    except requests.RequestException as e:
        print(f"client.py: FAILED: cannot reach the server: {e}", file=sys.stderr)
        sys.exit(2)
