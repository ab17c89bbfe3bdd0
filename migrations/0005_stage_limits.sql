-- A stage's hard limits: the output range and slew its amplifier and actuator may
-- be driven at, the output a run leaves it at, and optionally the sensor's range
-- (a reading outside it ends the run). They are written only on the lab machine
-- (`piezolab stage limits`); the REST API reads them and has no way to change them.
-- Every run on the stage clamps to the intersection of these and what the model and
-- the controller allow. A stage with hard limits cannot be deleted through the API.
CREATE TABLE stage_limits (
    stage_id INTEGER PRIMARY KEY REFERENCES stages(id),
    u_min_v REAL NOT NULL,
    u_max_v REAL NOT NULL,
    slew_v_per_s REAL NOT NULL CHECK (slew_v_per_s > 0),
    safe_output_v REAL,
    y_min REAL,
    y_max REAL,
    -- Who set them and where, e.g. "piezolab stage limits (pid 4242)".
    set_by TEXT NOT NULL,
    set_at TEXT NOT NULL,
    CHECK (u_min_v < u_max_v),
    CHECK (safe_output_v IS NULL OR (safe_output_v >= u_min_v AND safe_output_v <= u_max_v)),
    CHECK ((y_min IS NULL) = (y_max IS NULL) AND (y_min IS NULL OR y_min < y_max))
);
