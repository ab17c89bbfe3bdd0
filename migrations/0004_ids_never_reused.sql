-- Ids that are never reused. SQLite hands the next insert max(id) + 1, so deleting
-- the newest run, model, recording or diagnosis would give its id to the next one,
-- and a link or a script that kept the old id would see another item. A deleted id
-- is remembered here (the largest per table), and the server's inserts take the next
-- id above both the table's and this one (`db::fresh_id`).
--
-- (Rebuilding the tables as AUTOINCREMENT would need foreign keys switched off, which
-- SQLite allows only outside a transaction, and sqlx runs every SQLite migration in
-- one; with them on, dropping the old `runs` would cascade to every recording.)
CREATE TABLE retired_ids (
    tbl TEXT PRIMARY KEY CHECK (tbl IN ('runs', 'models', 'recordings', 'diagnoses')),
    max_id INTEGER NOT NULL
);

CREATE TRIGGER runs_retire_id AFTER DELETE ON runs
BEGIN
    INSERT INTO retired_ids (tbl, max_id) VALUES ('runs', OLD.id)
        ON CONFLICT (tbl) DO UPDATE SET max_id = MAX(max_id, excluded.max_id);
END;
CREATE TRIGGER models_retire_id AFTER DELETE ON models
BEGIN
    INSERT INTO retired_ids (tbl, max_id) VALUES ('models', OLD.id)
        ON CONFLICT (tbl) DO UPDATE SET max_id = MAX(max_id, excluded.max_id);
END;
CREATE TRIGGER recordings_retire_id AFTER DELETE ON recordings
BEGIN
    INSERT INTO retired_ids (tbl, max_id) VALUES ('recordings', OLD.id)
        ON CONFLICT (tbl) DO UPDATE SET max_id = MAX(max_id, excluded.max_id);
END;
CREATE TRIGGER diagnoses_retire_id AFTER DELETE ON diagnoses
BEGIN
    INSERT INTO retired_ids (tbl, max_id) VALUES ('diagnoses', OLD.id)
        ON CONFLICT (tbl) DO UPDATE SET max_id = MAX(max_id, excluded.max_id);
END;

-- A deleted run's share links, of the run or of a comparison that holds it, are
-- revoked in the same statement that deletes it.
CREATE TRIGGER runs_delete_revokes_shares AFTER DELETE ON runs
BEGIN
    UPDATE share_tokens SET revoked_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now')
    WHERE revoked_at IS NULL
      AND EXISTS (SELECT 1 FROM json_each(share_tokens.target_json) WHERE value = OLD.id);
END;
