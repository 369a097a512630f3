-- Onboarding (issue 17, item 5): the labelling page shows a new labeller the task's
-- instructions and two worked example pairs before its first pair, once. `onboarded_at`:
-- when the labeller started labelling from them or skipped them (POST /api/v1/onboarding);
-- NULL: not yet, and the page shows them (with `--onboarding`, the default).
ALTER TABLE labellers ADD COLUMN onboarded_at INTEGER;
