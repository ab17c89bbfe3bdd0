#!/usr/bin/env python3
"""A script client of the piezolab REST API.

Creates a stage, stores 000's stage model and two controller configurations (MPC
and FF+MPC+I), runs each on the built-in simulator, waits for them, downloads the
comparison table (Markdown and CSV) and a recording, makes a share link, and runs
the mismatch finder on the last run's recording against the model (a job; a
recording under 2 s is refused by the finder, which the job reports).
Exits non-zero, saying which step failed, if any step fails.

    python3 examples/client.py http://127.0.0.1:8080 [--token TOKEN]

Only the standard library and `requests`.
"""

import argparse
import json
import pathlib
import sys
import time

import requests

EXAMPLES = pathlib.Path(__file__).resolve().parent
REFERENCE = "sine:amp_um=2.5,offset_um=2.5,freq_hz=5,phase_rad=-1.5707963267948966"


class StepFailed(Exception):
    """A step of the script did not do what it should."""


class Client:
    """The API under BASE_URL, with an optional bearer token."""

    def __init__(self, base, token=None):
        self.base = base.rstrip("/")
        self.session = requests.Session()
        if token:
            self.session.headers["Authorization"] = f"Bearer {token}"

    def call(self, method, path, expect, **kwargs):
        r = self.session.request(method, self.base + path, timeout=60, **kwargs)
        if r.status_code != expect:
            raise StepFailed(f"{method} {path}: HTTP {r.status_code} (expected {expect}): {r.text[:500]}")
        return r

    def json(self, method, path, expect=200, **kwargs):
        return self.call(method, path, expect, **kwargs).json()


def example(name):
    return json.loads((EXAMPLES / f"{name}.json").read_text())


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("base_url")
    p.add_argument("--token", help="API token (servers on a non-loopback address)")
    p.add_argument("--duration-s", type=float, default=1.0)
    a = p.parse_args()
    api = Client(a.base_url, a.token)

    status = api.json("GET", "/api/status")
    print(f"server {status['version']}, token required: {status['token_required']}")
    name = f"client.py stage {time.time():.0f}"
    stage = api.json("POST", "/api/stages", 201, json={"name": name, "description": "simulated 000 stage"})
    model = api.json("POST", "/api/models", 201,
                     json={"name": "000 stage", "stage_id": stage["id"], "model": example("ming2018-stage"),
                           "provenance": {"source": "examples/ming2018-stage.json"}})
    # A refused gain set: the server names the field and stores nothing.
    bad = example("mpc")
    bad["controller"]["r0"] = -1.0
    refused = api.json("POST", "/api/configs", 422, json={"name": "bad", "config": bad})
    print(f"refused as expected: {refused['field']}: {refused['error']}")

    runs = []
    for label, config_name in [("MPC", "mpc"), ("FF+MPC+I", "ff-mpc-i")]:
        config = api.json("POST", "/api/configs", 201, json={"name": label, "config": example(config_name)})
        run = api.json("POST", "/api/runs", 201,
                       json={"stage_id": stage["id"], "model_id": model["id"], "config_id": config["id"],
                             "reference": REFERENCE, "duration_s": a.duration_s, "label": label})
        print(f"run {run['id']} ({label}) started")
        deadline = time.time() + 60 + a.duration_s
        while run["status"] == "running":
            if time.time() > deadline:
                raise StepFailed(f"run {run['id']} did not end in time")
            time.sleep(0.2)
            run = api.json("GET", f"/api/runs/{run['id']}")
        if run["status"] != "completed":
            raise StepFailed(f"run {run['id']} ended {run['status']}: {run['end_reason']}")
        m = run["metrics"]
        print(f"run {run['id']} ({label}): RMSE {m['rmse_um']:.5f}, MAXE {m['maxe_um']:.5f} "
              f"({m['rmse_pct']:.3f} % / {m['maxe_pct']:.3f} % of the range)")
        runs.append(run)

    ids = ",".join(str(r["id"]) for r in runs)
    table = api.call("GET", f"/api/comparison?runs={ids}&format=md", 200).text
    if "RMSE" not in table:
        raise StepFailed(f"the comparison table has no RMSE row:\n{table}")
    print(table)
    csv = api.call("GET", f"/api/comparison?runs={ids}&format=csv", 200).text
    if not csv.startswith("metric,"):
        raise StepFailed("the comparison CSV has no header")
    rec = api.call("GET", f"/api/runs/{runs[-1]['id']}/recording?format=csv", 200).text
    rows = len(rec.splitlines()) - 1
    if rows != runs[-1]["samples"]:
        raise StepFailed(f"the recording has {rows} rows, the run {runs[-1]['samples']} samples")
    share = api.json("POST", "/api/shares", 201, json={"kind": "comparison", "run_ids": [r["id"] for r in runs]})
    page = requests.get(a.base_url.rstrip("/") + share["url"], timeout=30)
    if page.status_code != 200:
        raise StepFailed(f"the share page answered {page.status_code}")
    print(f"share link: {a.base_url.rstrip('/')}{share['url']}")

    job = api.json("POST", "/api/jobs", 202,
                   json={"kind": "diagnose", "model_id": model["id"], "run_id": runs[-1]["id"]})
    deadline = time.time() + 120
    while job["status"] not in ("done", "failed"):
        if time.time() > deadline:
            raise StepFailed(f"diagnosis job {job['id']} did not end in time")
        time.sleep(0.2)
        job = api.json("GET", f"/api/jobs/{job['id']}")
    if job["status"] == "failed":
        if a.duration_s >= 2.0 or "at least 2 blocks" not in job["error"]:
            raise StepFailed(f"diagnosis job {job['id']} failed: {job['error']}")
        print(f"diagnosis refused as expected for a {a.duration_s} s run: {job['error']}")
    else:
        d = api.json("GET", f"/api/diagnoses/{job['result']['diagnosis_id']}")
        effects = [f["effect"] for f in d["report"]["findings"]] or ["no mismatch"]
        print(f"diagnosis {d['id']} of run {runs[-1]['id']}: {', '.join(effects)}")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except StepFailed as e:
        print(f"client.py: FAILED: {e}", file=sys.stderr)
        sys.exit(1)
    except requests.RequestException as e:
        print(f"client.py: FAILED: cannot reach the server: {e}", file=sys.stderr)
        sys.exit(2)
