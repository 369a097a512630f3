-- An admin can disable a labeller (`PATCH /api/v1/labellers/{id}`): from `disabled_at` on its
-- token no longer signs in or authenticates; its answers stay. NULL: enabled.
ALTER TABLE labellers ADD COLUMN disabled_at INTEGER;
