"""`RestGatherer`: imitation's `PreferenceGatherer` that asks people through this server.

imitation's `PreferenceComparisons.train()` (1.0.x) does, each iteration:

    preferences = self.preference_gatherer(queries)   # queries: a list of fragment pairs
    self.dataset.push(queries, preferences)           # needs len(preferences) == len(queries)

`RestGatherer.__call__` posts each pair as a query of the run (its `client_id` is the
gatherer's prefix and a counter, so a retried post stores nothing twice), waits for the
answers by polling the run's preferences with the cursor (a progress bar, a timeout), and
returns μ_left of each pair, the probability that fragment 1 is preferred, as float32: 1, 0,
0.5 for "equal", or the mean over k labels (`labels_required`).

Pairs without a preference need care, since `train()` pushes all the fragments it passed:
a pair whose labels were all "incomparable" (μ is null: the seed discards it) and, after the
timeout, a pair not answered yet. With `drop=True` (the default) they are removed from the
list it was given, in place, and the returned array is as long as what is left: `train()`
pushes that same list object, so the dataset gets only pairs with a preference. This relies
on `train()` passing the list it pushes (true of imitation 1.0.x; a tuple cannot shrink, and
then such pairs get 0.5 with a warning). `drop=False` gives them 0.5 ("counts half to each").

`wait=False` is the asynchronous variant, for a loop that should not block on people: the
call posts the new pairs and returns at once with the pairs answered so far — of this call
and earlier ones — putting those pairs in the list in place of the ones it was given. The
dataset then grows by what people managed, not by `total_comparisons`' schedule, and pairs
still open when training ends are never used. imitation's API has no other way to return
late answers without patching it (its PR #716, unmerged, adds query()/gather() for this).
"""

from __future__ import annotations

import sys
import time
import uuid
import warnings
from typing import Any, Optional, Sequence

import numpy as np

from .client import Client, Query
from .clips import Clip

try:
    from imitation.algorithms.preference_comparisons import PreferenceGatherer as _Base
except ImportError:  # the client works without imitation installed
    _Base = object  # type: ignore[assignment,misc]


class RestGatherer(_Base):  # type: ignore[misc,valid-type]
    """Asks the server's labellers about imitation's fragment pairs.

    client: a `Client` with the admin token; run_id: the run whose queries these are (its env
    is `env`); fps: the rate clips are played at (the env's `metadata["render_fps"]`, slowed
    for people as the trainer's `--clip-seconds` does if you like); timeout: seconds to wait
    for the answers (None: until all are in); progress: a tqdm bar on stderr if tqdm is there.
    """

    def __init__(
        self,
        client: Client,
        run_id: int,
        env: str,
        *,
        fps: float = 30.0,
        labels_required: int = 1,
        priority: float = 0.0,
        timeout: Optional[float] = None,
        poll_seconds: float = 1.0,
        drop: bool = True,
        wait: bool = True,
        progress: bool = True,
        client_id_prefix: Optional[str] = None,
        custom_logger: Any = None,
    ):
        if _Base is not object:
            super().__init__(custom_logger=custom_logger)
        self.client = client
        self.run_id = run_id
        self.env = env
        self.fps = fps
        self.labels_required = labels_required
        self.priority = priority
        self.timeout = timeout
        self.poll_seconds = poll_seconds
        self.drop = drop
        self.wait = wait
        self.progress = progress
        self.prefix = client_id_prefix or f"imitation-{uuid.uuid4().hex[:8]}/"
        self._posted = 0
        #: Preferences read so far, by client_id (μ_left or None), and the cursor after them.
        self._answers: dict[str, Optional[float]] = {}
        self._cursor = 0
        #: wait=False: pairs posted and not yet returned, by client_id.
        self._open: dict[str, Any] = {}

    def _post(self, fragment_pairs: Sequence[Any]) -> list[str]:
        ids = [f"{self.prefix}{self._posted + i}" for i in range(len(fragment_pairs))]
        self._posted += len(fragment_pairs)
        queries = [
            Query(cid, Clip.from_fragment(self.env, f1, fps=self.fps),
                  Clip.from_fragment(self.env, f2, fps=self.fps),
                  labels_required=self.labels_required, priority=self.priority)
            for cid, (f1, f2) in zip(ids, fragment_pairs)
        ]
        self.client.post_queries(self.run_id, queries)
        return ids

    def _read(self) -> None:
        for pref, cursor in self.client.iter_preferences(self.run_id, after=self._cursor):
            self._answers[pref.client_id] = None if pref.mu is None else pref.mu[0]
            self._cursor = cursor

    def __call__(self, fragment_pairs: Sequence[Any]) -> np.ndarray:
        ids = self._post(fragment_pairs)
        if not self.wait:
            return self._answered_so_far(fragment_pairs, ids)
        deadline = None if self.timeout is None else time.monotonic() + self.timeout
        bar = _bar(len(ids), self.progress)
        try:
            while True:
                self._read()
                done = sum(cid in self._answers for cid in ids)
                if bar is not None:
                    bar.update(done - bar.n)
                if done == len(ids) or (deadline is not None and time.monotonic() >= deadline):
                    break
                time.sleep(self.poll_seconds)
        finally:
            if bar is not None:
                bar.close()
        mus = [self._answers.get(cid) for cid in ids]
        return self._keep(fragment_pairs, mus)

    def _keep(self, fragment_pairs: Sequence[Any], mus: list[Optional[float]]) -> np.ndarray:
        """μ of the pairs with one; the others dropped from the list in place (or 0.5)."""
        if all(mu is not None for mu in mus):
            return np.asarray(mus, dtype=np.float32)
        if self.drop and isinstance(fragment_pairs, list):
            kept = [(pair, mu) for pair, mu in zip(fragment_pairs, mus) if mu is not None]
            fragment_pairs[:] = [pair for pair, _ in kept]
            return np.asarray([mu for _, mu in kept], dtype=np.float32)
        if self.drop:
            warnings.warn("RestGatherer: the pairs are not in a list, so pairs without a "
                          "preference cannot be dropped; they get 0.5", stacklevel=2)
        return np.asarray([0.5 if mu is None else mu for mu in mus], dtype=np.float32)

    def _answered_so_far(self, fragment_pairs: Sequence[Any], ids: list[str]) -> np.ndarray:
        if not isinstance(fragment_pairs, list):
            raise TypeError("RestGatherer(wait=False) needs the pairs as a list, to put the "
                            "answered pairs in it")
        self._open.update(zip(ids, fragment_pairs))
        self._read()
        done = [cid for cid in self._open if cid in self._answers]
        pairs = [self._open.pop(cid) for cid in done]
        mus = [self._answers[cid] for cid in done]
        fragment_pairs[:] = pairs
        return self._keep(fragment_pairs, mus)

    @property
    def waiting(self) -> int:
        """Pairs posted with wait=False and not answered yet."""
        return len(self._open)


def _bar(total: int, enabled: bool) -> Any:
    if not enabled:
        return None
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return None
    return tqdm(total=total, desc="labels", unit="pair", file=sys.stderr)
