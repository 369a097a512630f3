"""The typed client of the labelling server's API v1 (docs/SERVER.md, "The API in short").

`Client` wraps one `httpx.Client`: the admin's calls (runs, posting queries, polling
preferences with the cursor, stats, metrics, labellers) and the labeller's two (`next_query`,
`answer`). Bodies are the dataclasses below, the same fields as the `wire` crate's types.

Retries follow the Rust trainer's policy (trainer/src/labels/retry.rs): while the server is
unavailable (not reached, timed out, a 5xx) wait 0.1 s, then twice as long each time up to
5 s, and start again from 0.1 s after a call that got through. A 429 waits what its
`Retry-After` says. Every other error status raises `ApiError` at once, carrying the server's
JSON error (`code`, `message`, and the `field` a 422 names). Posting queries is idempotent by
`client_id` and metrics by (step, name), so their retries store nothing twice.

Why httpx: one well-kept library with a typed API, a timeout on every request by default
(requests has none), connection pooling, and the same interface for `httpx.AsyncClient`
should an asynchronous caller want one; the standard library's urllib has no pooling and
makes every call a dozen lines.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Iterator, Literal, Mapping, Optional, Sequence

import httpx

from .clips import Clip

Choice = Literal["left", "right", "equal", "incomparable"]
RunStatus = Literal["active", "paused", "finished"]

#: The first wait after a failed call, and the longest (trainer/src/labels/retry.rs).
FIRST_BACKOFF = 0.1
MAX_BACKOFF = 5.0


class ApiError(Exception):
    """The server refused a call: its status and JSON error (`{"error": {"code", "message"}}`).

    `field` is the field a 422 names (`queries[0].left.observations[3][1]`), else None.
    """

    def __init__(self, status: int, code: str, message: str, method: str, path: str):
        self.status = status
        self.code = code
        self.message = message
        self.method = method
        self.path = path
        head, sep, _ = message.partition(": ")
        self.field: Optional[str] = head if status == 422 and sep and " " not in head else None
        super().__init__(f"{method} {path}: {status} {code}: {message}")


class Unavailable(Exception):
    """The server could not be reached (or answered 5xx) for longer than `max_wait` seconds."""


class Backoff:
    """Exponential backoff: 0.1 s, 0.2 s, 0.4 s, … capped at 5 s; `reset` after a success."""

    def __init__(self) -> None:
        self._next = FIRST_BACKOFF

    def wait(self) -> float:
        wait = self._next
        self._next = min(wait * 2, MAX_BACKOFF)
        return wait

    def reset(self) -> None:
        self._next = FIRST_BACKOFF


@dataclass(frozen=True)
class QueryCounts:
    pending: int
    leased: int
    complete: int
    discarded: int


@dataclass(frozen=True)
class Run:
    id: int
    name: str
    env: str
    status: RunStatus
    created_at: str
    counts: QueryCounts
    config: Any = None
    quota: Optional[int] = None
    completion_code: Optional[str] = None
    budget: Optional[int] = None

    @staticmethod
    def from_json(j: Mapping[str, Any]) -> "Run":
        return Run(
            id=j["id"],
            name=j["name"],
            env=j["env"],
            status=j.get("status", "active"),
            created_at=j["created_at"],
            counts=QueryCounts(**j["counts"]),
            config=j.get("config"),
            quota=j.get("quota"),
            completion_code=j.get("completion_code"),
            budget=j.get("budget"),
        )


@dataclass(frozen=True)
class Query:
    """One pair to post: `client_id` is the idempotency key (unique within the run)."""

    client_id: str
    left: Clip
    right: Clip
    labels_required: int = 1
    priority: float = 0.0

    def to_json(self) -> dict:
        return {
            "client_id": self.client_id,
            "left": self.left.to_json(),
            "right": self.right.to_json(),
            "labels_required": self.labels_required,
            "priority": self.priority,
        }


@dataclass(frozen=True)
class Counts:
    left: int
    right: int
    equal: int
    incomparable: int


@dataclass(frozen=True)
class Preference:
    """A complete query: μ = [μ_left, μ_right], or None when every label was incomparable."""

    query_id: int
    client_id: str
    mu: Optional[tuple[float, float]]
    counts: Counts

    @staticmethod
    def from_json(j: Mapping[str, Any]) -> "Preference":
        mu = j.get("mu")
        return Preference(
            query_id=j["query_id"],
            client_id=j["client_id"],
            mu=None if mu is None else (float(mu[0]), float(mu[1])),
            counts=Counts(**j["counts"]),
        )


@dataclass(frozen=True)
class PreferencesPage:
    preferences: list[Preference]
    #: Pass back as `after` to get only what completed since (equals `after` if nothing did).
    next_cursor: int


@dataclass(frozen=True)
class LabellerStats:
    labeller_id: int
    name: str
    answers: int
    median_answer_seconds: Optional[float]
    agreement: Optional[float]
    agreement_queries: int


@dataclass(frozen=True)
class RunStats:
    run_id: int
    counts: QueryCounts
    labellers: list[LabellerStats]
    #: Krippendorff's α between labellers (None with too few labels).
    alpha: Optional[float]
    labels_over_time: list[tuple[float, float]] = field(default_factory=list)


@dataclass(frozen=True)
class CreatedLabeller:
    id: int
    name: str
    token: str


@dataclass(frozen=True)
class NextQuery:
    query_id: int
    run_id: int
    left: Clip
    right: Clip
    lease_expires_at: str


@dataclass(frozen=True)
class AnswerReceipt:
    query_id: int
    choice: Choice
    complete: bool


class Client:
    """A client of one server with one token (the admin's or a labeller's).

    `max_wait`: seconds to keep retrying an unavailable server before raising `Unavailable`
    (None: retry for ever, as the trainer does). `transport` is passed to httpx (tests).
    """

    def __init__(
        self,
        url: str,
        token: str,
        *,
        timeout: float = 20.0,
        max_wait: Optional[float] = None,
        transport: Optional[httpx.BaseTransport] = None,
    ):
        self.url = url.rstrip("/")
        self.max_wait = max_wait
        self._http = httpx.Client(
            base_url=self.url,
            headers={"Authorization": f"Bearer {token}"},
            timeout=httpx.Timeout(timeout, connect=2.0),
            transport=transport,
        )

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # The one place requests are sent.
    def _call(self, method: str, path: str, *, json: Any = None, params: Any = None) -> httpx.Response:
        backoff = Backoff()
        started = time.monotonic()
        while True:
            try:
                response = self._http.request(method, path, json=json, params=params)
            except httpx.TransportError as err:
                why = f"{type(err).__name__}: {err}"
                wait = backoff.wait()
            else:
                if response.status_code < 400:
                    return response
                if response.status_code >= 500:
                    why, wait = f"{response.status_code}", backoff.wait()
                elif response.status_code == 429:
                    why = "429"
                    wait = float(response.headers.get("retry-after", "1"))
                else:
                    raise _error(method, path, response)
            if self.max_wait is not None and time.monotonic() - started + wait > self.max_wait:
                raise Unavailable(f"{method} {path}: the server is unavailable ({why})")
            time.sleep(wait)

    # --- admin: labellers
    def create_labeller(self, name: str) -> CreatedLabeller:
        j = self._call("POST", "/api/v1/labellers", json={"name": name}).json()
        return CreatedLabeller(id=j["id"], name=j["name"], token=j["token"])

    # --- admin: runs
    def create_run(
        self,
        name: str,
        env: str,
        *,
        config: Any = None,
        quota: Optional[int] = None,
        completion_code: Optional[str] = None,
        budget: Optional[int] = None,
    ) -> Run:
        body = {"name": name, "env": env, "config": config, "quota": quota,
                "completion_code": completion_code, "budget": budget}
        body = {k: v for k, v in body.items() if v is not None}
        return Run.from_json(self._call("POST", "/api/v1/runs", json=body).json())

    def runs(self) -> list[Run]:
        return [Run.from_json(r) for r in self._call("GET", "/api/v1/runs").json()["runs"]]

    def set_run_status(self, run_id: int, status: RunStatus) -> Run:
        j = self._call("PATCH", f"/api/v1/runs/{run_id}", json={"status": status}).json()
        return Run.from_json(j)

    # --- admin: queries and preferences
    def post_queries(self, run_id: int, queries: Sequence[Query], *, batch: int = 100) -> list[int]:
        """Posts the pairs (in batches of `batch`, each stored all or nothing) and returns their
        query ids in order. A `client_id` the run already has creates nothing: its stored id."""
        ids: list[int] = []
        for i in range(0, len(queries), batch):
            body = {"queries": [q.to_json() for q in queries[i : i + batch]]}
            ids.extend(self._call("POST", f"/api/v1/runs/{run_id}/queries", json=body).json()["ids"])
        return ids

    def preferences(self, run_id: int, after: int = 0, limit: int = 100) -> PreferencesPage:
        j = self._call("GET", f"/api/v1/runs/{run_id}/preferences",
                       params={"after": after, "limit": limit}).json()
        return PreferencesPage([Preference.from_json(p) for p in j["preferences"]], j["next_cursor"])

    def iter_preferences(self, run_id: int, after: int = 0) -> Iterator[tuple[Preference, int]]:
        """Every preference completed after the cursor `after`, each with the cursor after its
        page (pass it back as `after` once the page is consumed)."""
        while True:
            page = self.preferences(run_id, after=after, limit=1000)
            for pref in page.preferences:
                yield pref, page.next_cursor
            if not page.preferences:
                return
            after = page.next_cursor

    def stats(self, run_id: int) -> RunStats:
        j = self._call("GET", f"/api/v1/runs/{run_id}/stats").json()
        return RunStats(
            run_id=j["run_id"],
            counts=QueryCounts(**j["counts"]),
            labellers=[LabellerStats(**l) for l in j["labellers"]],
            alpha=(j.get("agreement") or {}).get("alpha"),
            labels_over_time=[(t, n) for t, n in j.get("labels_over_time", [])],
        )

    # --- metrics
    def post_metrics(self, run_id: int, step: int, values: Mapping[str, float]) -> int:
        """Stores one step's metrics (`charts/episodic_return`: -812.5, …); returns how many."""
        body = {"points": [{"step": int(step), "values": {k: float(v) for k, v in values.items()}}]}
        return self._call("POST", f"/api/v1/runs/{run_id}/metrics", json=body).json()["stored"]

    def metrics(self, run_id: int, names: Optional[Sequence[str]] = None,
                after: Optional[int] = None) -> dict[str, list[tuple[float, float]]]:
        params: dict[str, Any] = {}
        if names:
            params["names"] = ",".join(names)
        if after is not None:
            params["after"] = after
        j = self._call("GET", f"/api/v1/runs/{run_id}/metrics", params=params).json()
        return {k: [(s, v) for s, v in pts] for k, pts in j["series"].items()}

    # --- labeller
    def next_query(self) -> Optional[NextQuery]:
        """The next pair leased to this labeller, or None when nothing is waiting."""
        response = self._call("GET", "/api/v1/queries/next")
        if response.status_code == 204:
            return None
        j = response.json()
        return NextQuery(j["query_id"], j["run_id"], Clip.from_json(j["left"]),
                         Clip.from_json(j["right"]), j["lease_expires_at"])

    def answer(self, query_id: int, choice: Choice) -> AnswerReceipt:
        j = self._call("POST", f"/api/v1/queries/{query_id}/answer", json={"choice": choice}).json()
        return AnswerReceipt(j["query_id"], j["choice"], j["complete"])


def _error(method: str, path: str, response: httpx.Response) -> ApiError:
    try:
        detail = response.json()["error"]
        code, message = str(detail["code"]), str(detail["message"])
    except (ValueError, KeyError, TypeError):
        code, message = "http_error", response.text[:200]
    return ApiError(response.status_code, code, message, method, path)
