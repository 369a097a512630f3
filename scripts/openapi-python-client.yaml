# openapi-python-client's settings for scripts/check_openapi.sh.
# The export is JSON Lines, which the generator has no model for: its client returns the bytes.
content_type_overrides:
  application/x-ndjson: application/octet-stream
# No formatter in the check's virtualenv: the generated code is only imported.
post_hooks: []
