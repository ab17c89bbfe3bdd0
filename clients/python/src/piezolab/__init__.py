"""piezolab: the Python client of the piezolab lab server.

>>> import piezolab
>>> lab = piezolab.Client()                     # $PIEZOLAB_URL or http://127.0.0.1:8080
>>> stage = lab.stages.list().items[0]
>>> run = lab.runs.start(stage.id, model_id, config_id, "sine:amp_um=2.5,freq_hz=5", 1.0)
>>> for frame in lab.runs.live(run.id): ...      # decoded live frames
>>> run = lab.runs.wait(run.id)
>>> df = lab.runs.recording(run.id).to_dataframe()   # t, r, u, y
"""

from .client import DEFAULT_URL, Client
from .comparison import Comparison
from .errors import (ApiError, JobFailed, LiveDecodeError, PiezolabError, RunFailed,
                     UnknownKind, WaitTimeout)
from .live import Bucket, BucketsFrame, EndFrame, Frame, StatusFrame, buckets_table, decode
from .recording import Recording
from .stream import LiveStream
from .types import (Config, Diagnosis, DiagnosisSummary, HardLimits, Job, Model, Page,
                    RecordingInfo, Run, RunEvent, RunMetrics, ServerStatus, Share, Stage)

__version__ = "0.1.0"

__all__ = [
    "ApiError", "Bucket", "BucketsFrame", "Client", "Comparison", "Config", "DEFAULT_URL",
    "Diagnosis", "DiagnosisSummary", "EndFrame", "Frame", "HardLimits", "Job", "JobFailed",
    "LiveDecodeError", "LiveStream", "Model", "Page", "PiezolabError", "Recording",
    "RecordingInfo", "Run", "RunEvent", "RunFailed", "RunMetrics", "ServerStatus", "Share",
    "Stage", "StatusFrame", "UnknownKind", "WaitTimeout", "buckets_table", "decode",
]
