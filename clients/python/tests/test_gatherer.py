"""RestGatherer against the real server: μ of each pair from a label-bot, pairs without a
preference dropped from imitation's list in place, and the asynchronous variant."""

import numpy as np

from helpers import Fragment, pendulum
from rlhf_client import RestGatherer


def _pairs(n):
    # upright first on even pairs, hanging first on odd ones: μ_left 1, 0, 1, …
    return [(Fragment(pendulum(0.0)), Fragment(pendulum(3.0))) if i % 2 == 0
            else (Fragment(pendulum(3.0)), Fragment(pendulum(0.0))) for i in range(n)]


def test_the_gatherer_returns_mu_of_every_pair(server, bot):
    with server.admin() as admin:
        run = admin.create_run("py gatherer", "Pendulum-v1")
        gatherer = RestGatherer(admin, run.id, "Pendulum-v1", poll_seconds=0.1, timeout=60, progress=False)
        pairs = _pairs(4)
        mu = gatherer(pairs)
        assert mu.dtype == np.float32 and mu.tolist() == [1.0, 0.0, 1.0, 0.0] and len(pairs) == 4
        admin.set_run_status(run.id, "finished")


def test_unanswered_pairs_are_dropped_in_place_or_count_half(server):
    with server.admin() as admin:
        run = admin.create_run("py timeout", "Pendulum-v1")
        pairs = _pairs(3)
        gatherer = RestGatherer(admin, run.id, "Pendulum-v1", timeout=0.0, progress=False)
        mu = gatherer(pairs)
        assert mu.shape == (0,) and pairs == []  # nobody answered: imitation pushes nothing
        halves = RestGatherer(admin, run.id, "Pendulum-v1", timeout=0.0, drop=False, progress=False)
        assert halves(_pairs(2)).tolist() == [0.5, 0.5]
        admin.set_run_status(run.id, "finished")


def test_the_asynchronous_variant_returns_what_is_answered_so_far(server, bot):
    import time

    with server.admin() as admin:
        run = admin.create_run("py async", "Pendulum-v1")
        gatherer = RestGatherer(admin, run.id, "Pendulum-v1", wait=False, progress=False)
        first = _pairs(2)
        got = gatherer(first).tolist()  # at once: the pairs answered by now (likely none)
        assert len(first) == len(got)  # the list holds the pairs the array is about
        deadline = time.monotonic() + 30
        while gatherer.waiting and time.monotonic() < deadline:
            time.sleep(0.2)
            got += gatherer([]).tolist()  # a call with no new pairs collects late answers
        assert sorted(got) == [0.0, 1.0]
        assert gatherer.waiting == 0
        admin.set_run_status(run.id, "finished")
