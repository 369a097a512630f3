"""rlhf_client: Python client of the RLHF labelling server (API v1), for Stable-Baselines3 and
imitation users who want people to label their fragment pairs through this server.

- `client`: `Client`, the typed API (runs, queries with `client_id` idempotency, preferences
  by cursor, stats, metrics, labellers), retries with backoff while the server is unavailable,
  `ApiError` carrying the server's JSON error;
- `clips`: `Clip` from numpy arrays or imitation fragments, the MuJoCo tasks' render rows;
- `gatherer`: `RestGatherer`, imitation's `PreferenceGatherer` over the server.
"""

from .client import (
    AnswerReceipt,
    ApiError,
    Backoff,
    Client,
    CreatedLabeller,
    NextQuery,
    Preference,
    PreferencesPage,
    Query,
    Run,
    RunStats,
    Unavailable,
)
from .clips import CLASSIC_ENVS, MUJOCO_ENVS, Clip, mujoco_render_row, render_row_of, segments
from .gatherer import RestGatherer

__all__ = [
    "AnswerReceipt", "ApiError", "Backoff", "Client", "CreatedLabeller", "NextQuery",
    "Preference", "PreferencesPage", "Query", "Run", "RunStats", "Unavailable",
    "CLASSIC_ENVS", "MUJOCO_ENVS", "Clip", "mujoco_render_row", "render_row_of", "segments",
    "RestGatherer",
]
