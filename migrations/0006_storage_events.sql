-- A run ended because its samples could not be stored (a full disk, say) is logged
-- as a `storage` event, detail `{"error": "..."}`. SQLite cannot change a CHECK, so
-- run_events is rebuilt: a new table, the rows copied, the old table dropped, the new
-- one renamed, its index made again.
--
-- (sqlx runs every SQLite migration in a transaction, where `PRAGMA foreign_keys`
-- cannot be switched off. That is harmless here: no table refers to run_events, so
-- dropping it deletes no other row, and the rename has no reference to rewrite;
-- run_events' own reference to runs is kept as written below.)
CREATE TABLE run_events_new (
    id INTEGER PRIMARY KEY,
    run_id INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    at TEXT NOT NULL,
    kind TEXT NOT NULL CHECK (kind IN ('swap', 'stop', 'estop', 'storage')),
    detail_json TEXT NOT NULL DEFAULT '{}'
);
INSERT INTO run_events_new (id, run_id, at, kind, detail_json)
    SELECT id, run_id, at, kind, detail_json FROM run_events;
DROP TABLE run_events;
ALTER TABLE run_events_new RENAME TO run_events;
CREATE INDEX run_events_by_run ON run_events(run_id, id);
