"""Background jobs: ``/api/jobs`` — identification of a model from a recording, the
mismatch finder, gain tuning and the machine check, and following their progress
(an iterator of snapshots, or a callback)."""

from __future__ import annotations

import time
from typing import Any, Callable, Iterator, Optional, Sequence

from .._http import Transport
from ..errors import JobFailed, WaitTimeout
from ..types import Job, Page, from_json

#: Called with each new snapshot of a job while it is followed.
ProgressCallback = Callable[[Job], None]


def _body(kind: str, **fields: Any) -> dict[str, Any]:
    """A job request: ``kind`` and the fields given (None means the server's default)."""
    return {"kind": kind, **{k: v for k, v in fields.items() if v is not None}}


class Jobs:
    """Start jobs and follow them to their end."""

    def __init__(self, http: Transport) -> None:
        self._http = http

    def _start(self, body: dict[str, Any]) -> Job:
        return from_json(Job, self._http.post("/api/jobs", body))

    def identify_hysteresis(self, recording_id: int, name: str, *, input: Optional[str] = None,
                            output: Optional[str] = None, operators: Optional[int] = None,
                            output_offset: Optional[str] = None, weights: Optional[str] = None,
                            fit_from_s: Optional[float] = None, fit_to_s: Optional[float] = None,
                            base_model_id: Optional[int] = None,
                            stage_id: Optional[int] = None) -> Job:
        """Fits P-I hysteresis weights to a stored recording; the result names the model."""
        return self._start(_body(
            "identify_hysteresis", recording_id=recording_id, name=name, input=input,
            output=output, operators=operators, output_offset=output_offset, weights=weights,
            fit_from_s=fit_from_s, fit_to_s=fit_to_s, base_model_id=base_model_id,
            stage_id=stage_id))

    def identify_dynamics(self, recording_id: int, name: str, *, input: Optional[str] = None,
                          output: Optional[str] = None, order: Optional[int] = None,
                          relative_degree: Optional[int] = None, method: Optional[str] = None,
                          delay_samples: Optional[int] = None,
                          min_coherence: Optional[float] = None,
                          other_inputs: Optional[Sequence[str]] = None,
                          fit_from_s: Optional[float] = None, fit_to_s: Optional[float] = None,
                          base_model_id: Optional[int] = None,
                          stage_id: Optional[int] = None) -> Job:
        """Fits linear dynamics to a stored sweep or noise recording; the result names the model."""
        return self._start(_body(
            "identify_dynamics", recording_id=recording_id, name=name, input=input,
            output=output, order=order, relative_degree=relative_degree, method=method,
            delay_samples=delay_samples, min_coherence=min_coherence,
            other_inputs=list(other_inputs) if other_inputs else None, fit_from_s=fit_from_s,
            fit_to_s=fit_to_s, base_model_id=base_model_id, stage_id=stage_id))

    def diagnose(self, model_id: int, *, run_id: Optional[int] = None,
                 recording_id: Optional[int] = None, input: Optional[str] = None,
                 output: Optional[str] = None,
                 other_inputs: Optional[Sequence[str]] = None) -> Job:
        """Runs the mismatch finder on a model against a run's or a stored recording
        (give one); the result names the stored diagnosis (``diagnosis_id``)."""
        return self._start(_body(
            "diagnose", model_id=model_id, run_id=run_id, recording_id=recording_id,
            input=input, output=output, other_inputs=list(other_inputs) if other_inputs else None))

    def tune(self, model_id: int, config_id: int, *, references: Optional[Sequence[str]] = None,
             duration_s: Optional[float] = None, settle_s: Optional[float] = None,
             min_gm_db: Optional[float] = None, min_pm_deg: Optional[float] = None,
             sensor_noise_rms: Optional[float] = None,
             keep_own: Optional[bool] = None, metric: Optional[str] = None,
             name: Optional[str] = None) -> Job:
        """Searches a stored controller's gains on a stored model within the margins;
        the result holds the stored configuration's ``config_id`` and the report."""
        return self._start(_body(
            "tune", model_id=model_id, config_id=config_id,
            references=list(references) if references else None, duration_s=duration_s,
            settle_s=settle_s, min_gm_db=min_gm_db, min_pm_deg=min_pm_deg,
            sensor_noise_rms=sensor_noise_rms, keep_own=keep_own, metric=metric, name=name))

    def check_machine(self, rate_hz: Optional[float] = None,
                      seconds: Optional[float] = None) -> Job:
        """Probes whether this machine can hold a loop rate (no run may go on meanwhile)."""
        return self._start(_body("check_machine", rate_hz=rate_hz, seconds=seconds))

    def get(self, job_id: int) -> Job:
        """A job as it is now."""
        return from_json(Job, self._http.get(f"/api/jobs/{job_id}"))

    def list(self, limit: int = 50, offset: int = 0) -> Page:
        """One page of jobs, oldest first."""
        p = self._http.get("/api/jobs", limit=limit, offset=offset)
        return Page([from_json(Job, j) for j in p["items"]], p["total"], p["limit"], p["offset"])

    def follow(self, job_id: int, poll_s: float = 0.2,
               timeout_s: float = 600.0) -> Iterator[Job]:
        """Snapshots of the job each time its status or progress changes, the last one
        finished (``done`` or ``failed``)."""
        deadline = time.monotonic() + timeout_s
        seen: Optional[tuple[str, float]] = None
        while True:
            job = self.get(job_id)
            if (job.status, job.progress) != seen:
                seen = (job.status, job.progress)
                yield job
            if job.finished:
                return
            if time.monotonic() > deadline:
                raise WaitTimeout(f"job {job_id} has not ended within {timeout_s} s")
            time.sleep(poll_s)

    def wait(self, job_id: int, on_progress: Optional[ProgressCallback] = None,
             poll_s: float = 0.2, timeout_s: float = 600.0) -> Job:
        """The job once done (each new snapshot goes to ``on_progress``); a failed job
        raises :class:`~piezolab.JobFailed`."""
        job: Optional[Job] = None
        for job in self.follow(job_id, poll_s, timeout_s):
            if on_progress is not None:
                on_progress(job)
        assert job is not None
        if job.status == "failed":
            raise JobFailed(job)
        return job
