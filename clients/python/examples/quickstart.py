"""The client in a few lines: a run, pairs of Pendulum-v1 clips posted (idempotent by
client_id), μ back through RestGatherer, the run's stats. Usage:

    RLHF_ADMIN_TOKEN=... python quickstart.py http://127.0.0.1:8080

with a labeller answering (a person at /label, or `label-bot`).
"""

import os
import sys
from types import SimpleNamespace

import numpy as np

from rlhf_client import Client, RestGatherer


def fragment(theta: float, steps: int = 25) -> SimpleNamespace:
    """What imitation's TrajectoryWithRew offers: T+1 observations, T actions."""
    obs = np.tile([np.cos(theta), np.sin(theta), 0.0], (steps + 1, 1))
    return SimpleNamespace(obs=obs, acts=np.zeros((steps, 1)), infos=None)


url = sys.argv[1] if len(sys.argv) > 1 else "http://127.0.0.1:8080"
with Client(url, os.environ["RLHF_ADMIN_TOKEN"], max_wait=60) as admin:
    run = admin.create_run("quickstart", "Pendulum-v1", config={"from": "python"})
    gatherer = RestGatherer(admin, run.id, "Pendulum-v1", fps=15, timeout=120, progress=False)
    # nearly upright against nearly hanging, in both orders (four different pairs)
    pairs = [(fragment(0.1 * i), fragment(np.pi - 0.1 * i)) if i % 2 == 0
             else (fragment(np.pi - 0.1 * i), fragment(0.1 * i)) for i in range(4)]
    mu = gatherer(pairs)  # P[fragment 1 preferred] per pair, float32
    print("mu:", mu.tolist())
    stats = admin.stats(run.id)
    print("complete:", stats.counts.complete, "answers:", [l.answers for l in stats.labellers])
    admin.set_run_status(run.id, "finished")
