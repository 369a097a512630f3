-- Crowd-platform conventions (issue 17, item 5): a run may ask each labeller for at most
-- `quota` answers; once a labeller has given them its queries are no longer leased to it,
-- and the labelling page shows `completion_code` (Prolific / MTurk style). NULL: no quota.
ALTER TABLE runs ADD COLUMN quota INTEGER CHECK (quota BETWEEN 1 AND 100000);
ALTER TABLE runs ADD COLUMN completion_code TEXT;
