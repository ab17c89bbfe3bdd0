-- The lab database: stages, their models and controller configurations, runs with
-- their recordings and metrics, uploaded recordings, jobs, diagnoses and tokens.
-- Times are RFC 3339 UTC text; JSON documents are stored as text, exactly as
-- validated by the server.

-- A physical setup (a stage with its amplifier and sensor) or a simulated one.
CREATE TABLE stages (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL UNIQUE,
    description TEXT NOT NULL DEFAULT '',
    created_at TEXT NOT NULL
);

-- A `piezolab.model/1` document, with where it came from.
CREATE TABLE models (
    id INTEGER PRIMARY KEY,
    stage_id INTEGER REFERENCES stages(id) ON DELETE SET NULL,
    name TEXT NOT NULL,
    model_json TEXT NOT NULL,
    sample_rate_hz REAL NOT NULL,
    -- Which recording and which procedure produced the model, e.g.
    -- {"procedure": "identify hysteresis", "recording_id": 3} or {"source": "upload"}.
    provenance_json TEXT NOT NULL DEFAULT '{}',
    created_at TEXT NOT NULL
);

-- A validated `piezolab.controller/1` document (a gain set).
CREATE TABLE configs (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL,
    kind TEXT NOT NULL,
    config_json TEXT NOT NULL,
    created_at TEXT NOT NULL
);

-- One closed-loop experiment. Everything it ran with is snapshotted, so that later
-- edits to the model or configuration do not change what the run was.
CREATE TABLE runs (
    id INTEGER PRIMARY KEY,
    stage_id INTEGER NOT NULL REFERENCES stages(id),
    model_id INTEGER REFERENCES models(id) ON DELETE SET NULL,
    config_id INTEGER REFERENCES configs(id) ON DELETE SET NULL,
    label TEXT NOT NULL,
    model_json TEXT NOT NULL,
    config_json TEXT NOT NULL,
    reference TEXT NOT NULL,
    duration_s REAL NOT NULL,
    backend TEXT NOT NULL,
    extra_physics TEXT,
    software_version TEXT NOT NULL,
    sample_rate_hz REAL NOT NULL,
    output_unit TEXT NOT NULL,
    created_at TEXT NOT NULL,
    started_at TEXT,
    ended_at TEXT,
    status TEXT NOT NULL CHECK (status IN
        ('running', 'completed', 'stopped', 'aborted', 'failed', 'interrupted')),
    end_reason TEXT,
    samples INTEGER NOT NULL DEFAULT 0,
    report_json TEXT
);
CREATE INDEX runs_by_stage ON runs(stage_id, id);
-- At most one running run per stage; a second start gets 409.
CREATE UNIQUE INDEX one_running_run_per_stage ON runs(stage_id) WHERE status = 'running';

-- A run's full-rate samples, in chunks written as they arrive (about four a second).
-- `data` holds `n` records of k (u64), r, u_v, y (f64) and flags (u8), little-endian,
-- 33 bytes each; chunk `seq` starts at sample `k0`.
CREATE TABLE run_chunks (
    run_id INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    seq INTEGER NOT NULL,
    k0 INTEGER NOT NULL,
    n INTEGER NOT NULL,
    data BLOB NOT NULL,
    PRIMARY KEY (run_id, seq)
);

-- The papers' metrics of a finished run (000 Table 2, 001 Tables 2-3).
CREATE TABLE run_metrics (
    run_id INTEGER PRIMARY KEY REFERENCES runs(id) ON DELETE CASCADE,
    rmse_um REAL,
    maxe_um REAL,
    rmse_pct REAL,
    maxe_pct REAL,
    j_m_um REAL,
    j_e_um REAL,
    rise_time_s REAL,
    settling_time_s REAL,
    overshoot_pct REAL,
    n_v REAL,
    bandwidth_hz REAL,
    lateness_p999_us REAL,
    missed_deadlines INTEGER
);

-- An uploaded recording (CSV or .mat), stored column-major as little-endian f64.
CREATE TABLE recordings (
    id INTEGER PRIMARY KEY,
    stage_id INTEGER REFERENCES stages(id) ON DELETE SET NULL,
    name TEXT NOT NULL,
    source_format TEXT NOT NULL,
    sample_rate_hz REAL NOT NULL,
    t0_s REAL NOT NULL,
    n_samples INTEGER NOT NULL,
    -- [{"name": "u", "unit": "V"}, ...], in the order of `data`.
    columns_json TEXT NOT NULL,
    data BLOB NOT NULL,
    created_at TEXT NOT NULL
);

-- Identification and diagnosis work that runs in the background.
CREATE TABLE jobs (
    id INTEGER PRIMARY KEY,
    kind TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('queued', 'running', 'done', 'failed')),
    progress REAL NOT NULL DEFAULT 0,
    request_json TEXT NOT NULL,
    result_json TEXT,
    error TEXT,
    created_at TEXT NOT NULL,
    finished_at TEXT
);

-- A `piezolab.diagnosis/1` report of a model against a recording.
CREATE TABLE diagnoses (
    id INTEGER PRIMARY KEY,
    model_id INTEGER REFERENCES models(id) ON DELETE SET NULL,
    recording_id INTEGER REFERENCES recordings(id) ON DELETE SET NULL,
    run_id INTEGER REFERENCES runs(id) ON DELETE SET NULL,
    report_json TEXT NOT NULL,
    created_at TEXT NOT NULL
);

-- Read-only links to a run or a comparison. Only the SHA-256 of the token is kept.
CREATE TABLE share_tokens (
    id INTEGER PRIMARY KEY,
    token_sha256 TEXT NOT NULL UNIQUE,
    kind TEXT NOT NULL CHECK (kind IN ('run', 'comparison')),
    -- The run id, or the comparison's run ids as a JSON array.
    target_json TEXT NOT NULL,
    created_at TEXT NOT NULL,
    revoked_at TEXT
);

-- Bearer tokens for scripts and browsers on a non-loopback address (hashed).
CREATE TABLE api_tokens (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL,
    token_sha256 TEXT NOT NULL UNIQUE,
    created_at TEXT NOT NULL,
    revoked_at TEXT
);
