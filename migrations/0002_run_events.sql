-- What happened during a run besides its samples: gain changes (with the new
-- configuration), stop and e-stop requests, with the wall-clock time they were made.
CREATE TABLE run_events (
    id INTEGER PRIMARY KEY,
    run_id INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    at TEXT NOT NULL,
    kind TEXT NOT NULL CHECK (kind IN ('swap', 'stop', 'estop')),
    detail_json TEXT NOT NULL DEFAULT '{}'
);
CREATE INDEX run_events_by_run ON run_events(run_id, id);
