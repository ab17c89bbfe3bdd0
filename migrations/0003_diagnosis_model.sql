-- What a diagnosis needs besides its report, so that its plots and its accepted
-- model do not depend on the base model staying unchanged: the model as given and
-- the augmented model (`piezolab.model/1` text), and the recording's columns used.
ALTER TABLE diagnoses ADD COLUMN model_json TEXT;
ALTER TABLE diagnoses ADD COLUMN augmented_model_json TEXT;
ALTER TABLE diagnoses ADD COLUMN input_column TEXT NOT NULL DEFAULT 'u';
ALTER TABLE diagnoses ADD COLUMN output_column TEXT NOT NULL DEFAULT 'y';
