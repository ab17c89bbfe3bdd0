"""Runs: ``/api/runs`` — start one on a stage, stop or e-stop it, wait for its end,
change its gains, and read its events, report, recording and live stream."""

from __future__ import annotations

import builtins
import time
from typing import Any, Iterator, Optional

from .._http import Transport
from ..errors import RunFailed, WaitTimeout
from ..recording import Recording
from ..stream import LiveStream
from ..types import ENDED_OK, Page, Run, RunEvent, from_json
from .models import Document, load_document


class Runs:
    """The runs of the lab: closed loops on a stage, simulated or on a device."""

    def __init__(self, http: Transport) -> None:
        self._http = http

    def start(self, stage_id: int, model_id: int, config_id: int, reference: str,
              duration_s: float, backend: str = "sim", extra_physics: Optional[str] = None,
              label: Optional[str] = None) -> Run:
        """Starts a run (``reference`` in its text form, e.g. ``sine:amp_um=2.5,freq_hz=5``,
        or ``recording:ID[:COLUMN]``); 409 while another run goes on on the stage."""
        body: dict[str, Any] = {"stage_id": stage_id, "model_id": model_id, "config_id": config_id,
                                "reference": reference, "duration_s": duration_s, "backend": backend}
        if extra_physics is not None:
            body["extra_physics"] = extra_physics
        if label is not None:
            body["label"] = label
        return Run.from_json(self._http.post("/api/runs", body))

    def get(self, run_id: int) -> Run:
        """One run, with its metrics once it has ended."""
        return Run.from_json(self._http.get(f"/api/runs/{run_id}"))

    def list(self, limit: int = 50, offset: int = 0, stage_id: Optional[int] = None,
             status: Optional[str] = None) -> Page:
        """One page of runs, oldest first, optionally of one stage or status."""
        p = self._http.get("/api/runs", limit=limit, offset=offset, stage_id=stage_id, status=status)
        return Page([Run.from_json(r) for r in p["items"]], p["total"], p["limit"], p["offset"])

    def all(self, stage_id: Optional[int] = None, status: Optional[str] = None) -> Iterator[Run]:
        """Every run (of one stage or status)."""
        return self._http.walk("/api/runs", Run.from_json, stage_id=stage_id, status=status)

    def stop(self, run_id: int) -> Run:
        """Stops a run: the output ramps to the safe value; answers once it is stored."""
        return Run.from_json(self._http.post(f"/api/runs/{run_id}/stop"))

    def estop(self, run_id: int) -> Run:
        """E-stops a run: the next tick ramps to the safe output; 503 when the loop has
        not confirmed within 2 s."""
        return Run.from_json(self._http.post(f"/api/runs/{run_id}/estop"))

    def swap_config(self, run_id: int, config_id: Optional[int] = None,
                    config: Optional[Document] = None) -> Run:
        """Changes a running run's controller at the next sample, bumplessly: a stored
        configuration or a document, one of them."""
        body: dict[str, Any] = {}
        if config_id is not None:
            body["config_id"] = config_id
        if config is not None:
            body["config"] = load_document(config)
        return Run.from_json(self._http.post(f"/api/runs/{run_id}/config", body))

    def events(self, run_id: int) -> builtins.list[RunEvent]:
        """The run's gain changes, stops and e-stops (with the e-stop's latency)."""
        return [from_json(RunEvent, e) for e in self._http.get(f"/api/runs/{run_id}/events")]

    def report(self, run_id: int) -> dict[str, Any]:
        """The run report (``piezolab.run-report/1``) of a run that ended normally."""
        report: dict[str, Any] = self._http.get(f"/api/runs/{run_id}/report")
        return report

    def delete(self, run_id: int) -> None:
        """Deletes an ended run with its recording (its share links stop working)."""
        self._http.delete(f"/api/runs/{run_id}")

    def wait(self, run_id: int, timeout_s: Optional[float] = None, poll_s: float = 0.2,
             check: bool = True) -> Run:
        """The run once it has ended. ``timeout_s`` defaults to the run's duration plus
        60 s; with ``check``, an end other than ``completed`` or ``stopped`` raises
        :class:`~piezolab.RunFailed`."""
        run = self.get(run_id)
        deadline = time.monotonic() + (timeout_s if timeout_s is not None else run.duration_s + 60)
        while run.running:
            if time.monotonic() > deadline:
                raise WaitTimeout(f"run {run_id} is still running")
            time.sleep(poll_s)
            run = self.get(run_id)
        if check and run.status not in ENDED_OK:
            raise RunFailed(run)
        return run

    def recording(self, run_id: int) -> Recording:
        """The run's samples ``r``, ``u`` (V), ``y`` (what is stored so far, while it runs)."""
        run = self.get(run_id)
        units = {"r": run.output_unit, "u": "V", "y": run.output_unit}
        return Recording.from_csv(self.recording_file(run_id, "csv"), run.sample_rate_hz, units)

    def recording_file(self, run_id: int, format: str = "csv") -> bytes:
        """The recording as a file: ``csv`` (``t,r,u,y``), ``json`` or ``mat``."""
        return self._http.bytes(f"/api/runs/{run_id}/recording", format=format)

    def plot(self, run_id: int, file: str = "trace.svg", width: Optional[int] = None,
             height: Optional[int] = None) -> bytes:
        """A plot of the run: ``trace``, ``error`` or ``hysteresis``, ``.svg`` or ``.png``."""
        return self._http.bytes(f"/api/runs/{run_id}/plot/{file}", width=width, height=height)

    def live(self, run_id: int, timeout_s: float = 30.0) -> LiveStream:
        """The run's live frames as they come (409 once it has ended)."""
        return LiveStream(self._http, run_id, timeout_s)
