"""The client against the real server: runs, idempotent posts, the cursor, stats, metrics,
errors carrying the server's JSON error, and retries while the server is unavailable."""

import time

import httpx
import pytest

from helpers import pendulum
from rlhf_client import ApiError, Backoff, Client, Clip, Query, Unavailable


def test_runs_queries_and_idempotent_posts(server):
    with server.admin() as admin:
        run = admin.create_run("py client", "Pendulum-v1", config={"seed": 1}, budget=10)
        assert (run.env, run.status, run.config, run.budget) == ("Pendulum-v1", "active", {"seed": 1}, 10)
        qs = [Query(f"pair-{i}", pendulum(0.0), pendulum(3.0)) for i in range(3)]
        ids = admin.post_queries(run.id, qs, batch=2)
        assert len(set(ids)) == 3
        assert admin.post_queries(run.id, qs) == ids  # the same client_ids: nothing new
        assert admin.stats(run.id).counts.pending == 3
        assert run.id in [r.id for r in admin.runs()]
        assert admin.set_run_status(run.id, "finished").status == "finished"


def test_preferences_by_cursor_with_a_label_bot(server, bot):
    with server.admin() as admin:
        run = admin.create_run("py preferences", "Pendulum-v1")
        admin.post_queries(run.id, [Query("up-vs-down", pendulum(0.0), pendulum(3.0)),
                                    Query("down-vs-up", pendulum(2.5), pendulum(0.1))])
        deadline = time.monotonic() + 30
        got, cursor = {}, 0
        while len(got) < 2 and time.monotonic() < deadline:
            page = admin.preferences(run.id, after=cursor)
            got.update({p.client_id: p for p in page.preferences})
            assert page.next_cursor >= cursor
            cursor = page.next_cursor
            time.sleep(0.1)
        assert got["up-vs-down"].mu == (1.0, 0.0)
        assert got["down-vs-up"].mu == (0.0, 1.0)
        assert admin.preferences(run.id, after=cursor).preferences == []
        stats = admin.stats(run.id)
        assert stats.counts.complete == 2 and stats.labellers[0].answers == 2
        admin.set_run_status(run.id, "finished")


def test_metrics(server):
    with server.admin() as admin:
        run = admin.create_run("py metrics", "Pendulum-v1")
        assert admin.post_metrics(run.id, 4096, {"charts/episodic_return": -812.5, "reward/spearman": 0.4}) == 2
        admin.post_metrics(run.id, 8192, {"charts/episodic_return": -400.0})
        series = admin.metrics(run.id, names=["charts/episodic_return"])
        assert series == {"charts/episodic_return": [(4096, -812.5), (8192, -400.0)]}
        admin.set_run_status(run.id, "finished")


def test_errors_carry_the_servers_json_error_and_name_the_field(server):
    with server.admin() as admin:
        run = admin.create_run("py errors", "Pendulum-v1")
        bad = Clip("Pendulum-v1", 30.0, [[1.0, 0.0, 0.0]] * 3, [[0.0]])  # 3 observations, 1 action
        with pytest.raises(ApiError) as err:
            admin.post_queries(run.id, [Query("bad", bad, pendulum(0.0, steps=1))])
        assert (err.value.status, err.value.code) == (422, "invalid_clip")
        assert err.value.field == "queries[0].left.observations"
        with pytest.raises(ApiError) as err:
            hopper = Clip("Hopper-v5", 30.0, [[0.0]] * 2, [[0.0]], render=[[0.0]] * 2)
            admin.post_queries(run.id, [Query("hopper", hopper, pendulum(0.0, steps=1))])
        assert err.value.field == "queries[0].left.env"
        with pytest.raises(ApiError) as err:
            admin.stats(10**9)
        assert (err.value.status, err.value.code) == (404, "not_found")
        admin.set_run_status(run.id, "finished")
    with Client(server.url, "not-a-token") as stranger:
        with pytest.raises(ApiError) as err:
            stranger.runs()
        assert (err.value.status, err.value.code) == (401, "unauthorized")


def test_a_labeller_takes_and_answers_a_pair(server):
    with server.admin() as admin:
        run = admin.create_run("py labeller", "Pendulum-v1")
        admin.post_queries(run.id, [Query("one", pendulum(0.0), pendulum(3.0))])
        labeller = admin.create_labeller("py labeller")
        with Client(server.url, labeller.token) as me:
            query = me.next_query()
            while query is not None and query.run_id != run.id:  # earlier tests' leftovers
                me.answer(query.query_id, "equal")
                query = me.next_query()
            assert query is not None and query.left.env == "Pendulum-v1"
            receipt = me.answer(query.query_id, "left")
            assert receipt.complete and me.answer(query.query_id, "left").choice == "left"
            with pytest.raises(ApiError) as err:
                me.answer(query.query_id, "right")
            assert (err.value.status, err.value.code) == (409, "different_answer")
        admin.set_run_status(run.id, "finished")


def test_retries_with_backoff_while_the_server_is_unavailable():
    assert [Backoff().wait() for _ in range(1)] == [0.1]
    b = Backoff()
    assert [b.wait() for _ in range(8)] == [0.1, 0.2, 0.4, 0.8, 1.6, 3.2, 5.0, 5.0]
    calls = []

    def flaky(request: httpx.Request) -> httpx.Response:
        calls.append(request.url.path)
        if len(calls) <= 2:
            return httpx.Response(503, json={"error": {"code": "internal", "message": "x"}})
        return httpx.Response(200, json={"runs": []})

    with Client("http://test", "t", transport=httpx.MockTransport(flaky)) as c:
        assert c.runs() == [] and len(calls) == 3
    # Nothing listens on port 9 here: connection refused, retried, then given up.
    started = time.monotonic()
    with Client("http://127.0.0.1:9", "t", max_wait=0.5) as c:
        with pytest.raises(Unavailable):
            c.runs()
    assert 0.2 < time.monotonic() - started < 2.0
