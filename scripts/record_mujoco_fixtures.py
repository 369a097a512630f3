#!/usr/bin/env python3
"""Record reference trajectories of Gymnasium's MuJoCo v5 tasks for our Rust ports.

Writes trainer/tests/fixtures/mujoco_<task>.json for InvertedPendulum-v5,
InvertedDoublePendulum-v5, Reacher-v5, Swimmer-v5, HalfCheetah-v5, Hopper-v5, Walker2d-v5 and
Ant-v5; trainer/tests/mujoco_parity.rs replays them (cargo test -p trainer --features mujoco).

How to run (a throwaway venv outside the repo):

    python3 -m venv /work/venv-gym
    /work/venv-gym/bin/pip install gymnasium==1.4.0 numpy==2.4.6 mujoco==3.17.0 imageio packaging
    /work/venv-gym/bin/python scripts/record_mujoco_fixtures.py            # all tasks
    /work/venv-gym/bin/python scripts/record_mujoco_fixtures.py --only Hopper-v5 --out-dir /tmp/fx

Pinned: gymnasium 1.4.0, mujoco 3.17.0 (the library mujoco-rs =7.0.0+mj-3.17.0 binds; the
Rust side loads the very libmujoco.so.3.17.0 of this wheel), numpy 2.4.6, x86_64 Linux.

File format (a case is exactly `replay`'s I/O plus the float64 observations):

    {"gymnasium": "1.4.0", "mujoco": "3.17.0", "numpy": ..., "env": id,
     "max_episode_steps": n, "notes": [...], "case_names": [...],
     "cases": [{"env": id, "state": qpos ++ qvel, "actions": [[...], ...],
                "steps": [{"obs": [...], "reward": r, "terminated": b, "truncated": b}, ...]}]}

How a case is recorded:
  * env = gym.make(id) (TimeLimit<OrderEnforcing<PassiveEnvChecker<env>>>, default kwargs,
    no action clipping wrapper); env.reset(seed=0); then env.unwrapped.set_state(qpos, qvel)
    (qpos/qvel from `state`), which runs mj_forward. After reset, MuJoCo's warm start is zero,
    so this is the state a reset would leave had its noise drawn `state`; the Rust side's
    set_state does mj_resetData + the same. TimeLimit's counter is 0 after the reset.
  * start states: env.reset(seed=s) for a few seeds (qpos ++ qvel read back), and such a
    reset state perturbed by N(0, 0.05²) on every coordinate (Ant: its free-joint quaternion
    left as reset drew it, so it stays a unit quaternion).
  * actions are float32 arrays (the action space's dtype): uniform within the bounds,
    uniform in 2x the bounds (MuJoCo clamps ctrl to ctrlrange inside the engine; Gymnasium
    does not clip), zeros, a smooth sinusoid, and for InvertedPendulum a balancing PD
    controller so the episode reaches the 1000-step time limit (the case runs 1010 steps).
  * every action is stepped, also after the first terminated/truncated step (Gymnasium
    allows it through gym.make): len(steps) == len(actions).
  * observations are float64 (Gymnasium's), written as repr(float(x)): exact round trip.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

import numpy as np

import gymnasium as gym
import mujoco

GYM_VERSION = "1.4.0"
MUJOCO_VERSION = "3.17.0"

TASKS = {
    # id: (file stem, steps per case, reset seeds)
    "InvertedPendulum-v5": ("inverted_pendulum_v5", 250, [0, 1, 2]),
    "InvertedDoublePendulum-v5": ("inverted_double_pendulum_v5", 200, [0, 1, 2]),
    "Reacher-v5": ("reacher_v5", 200, [0, 1, 2]),
    "Swimmer-v5": ("swimmer_v5", 200, [0, 1]),
    "HalfCheetah-v5": ("half_cheetah_v5", 200, [0, 1]),
    "Hopper-v5": ("hopper_v5", 200, [0, 1, 2]),
    "Walker2d-v5": ("walker2d_v5", 200, [0, 1]),
    "Ant-v5": ("ant_v5", 200, [0, 1]),
}


def fl(x) -> float:
    return float(x)


def reset_state(env, seed: int) -> np.ndarray:
    env.reset(seed=seed)
    u = env.unwrapped
    return np.concatenate([u.data.qpos, u.data.qvel]).astype(np.float64)


def run_case(env_id: str, state: np.ndarray, actions: list[np.ndarray]) -> dict:
    env = gym.make(env_id)
    env.reset(seed=0)
    u = env.unwrapped
    nq = u.model.nq
    u.set_state(state[:nq].copy(), state[nq:].copy())
    steps = []
    for a in actions:
        obs, r, term, trunc, _ = env.step(a)
        assert obs.dtype == np.float64
        steps.append(
            {
                "obs": [fl(x) for x in obs],
                "reward": fl(r),
                "terminated": bool(term),
                "truncated": bool(trunc),
            }
        )
    env.close()
    return {
        "env": env_id,
        "state": [fl(x) for x in state],
        "actions": [[fl(x) for x in a] for a in actions],
        "steps": steps,
    }


def pd_pendulum(env_id: str, state: np.ndarray, n: int) -> list[np.ndarray]:
    """Actions of a PD controller that balances InvertedPendulum (computed in Gymnasium)."""
    env = gym.make(env_id)
    env.reset(seed=0)
    u = env.unwrapped
    u.set_state(state[:2].copy(), state[2:].copy())
    obs = np.concatenate([u.data.qpos, u.data.qvel])
    actions = []
    for _ in range(n):
        x, th, xd, thd = obs
        a = np.array([np.clip(1.0 * x + 10.0 * th + 0.5 * xd + 1.5 * thd, -3, 3)], dtype=np.float32)
        actions.append(a)
        obs, *_ = env.step(a)
    env.close()
    return actions


def record(env_id: str) -> dict:
    stem, n, seeds = TASKS[env_id]
    env = gym.make(env_id)
    space = env.action_space
    lo, hi = space.low.astype(np.float64), space.high.astype(np.float64)
    dim = space.shape[0]
    rng = np.random.default_rng(12345)
    starts = []
    for s in seeds:
        starts.append((f"reset(seed={s})", reset_state(env, s)))
    base = starts[0][1].copy()
    pert = base + rng.normal(0.0, 0.05, size=base.shape)
    if env_id == "Ant-v5":
        pert[3:7] = base[3:7]
    starts.append(("reset(seed=0) perturbed by N(0, 0.05^2)", pert))
    env.close()

    def uniform(scale: float, k: int) -> list[np.ndarray]:
        mid, half = (lo + hi) / 2, (hi - lo) / 2 * scale
        return [rng.uniform(mid - half, mid + half).astype(np.float32) for _ in range(k)]

    def sinus(k: int) -> list[np.ndarray]:
        t = np.arange(k)[:, None]
        ph = np.arange(dim)[None, :]
        return list((0.8 * hi * np.sin(0.15 * t + ph)).astype(np.float32))

    cases, names = [], []
    for i, (label, st) in enumerate(starts):
        kinds = [("uniform within bounds", uniform(1.0, n))]
        if i == 0:
            kinds.append(("uniform in 2x bounds (MuJoCo clamps ctrl)", uniform(2.0, n)))
            kinds.append(("zeros", [np.zeros(dim, np.float32) for _ in range(n)]))
        if i == 1:
            kinds.append(("sinusoid", sinus(n)))
        for kname, acts in kinds:
            names.append(f"{label}, {kname}, {len(acts)} steps")
            cases.append(run_case(env_id, st, acts))
    if env_id == "InvertedPendulum-v5":
        acts = pd_pendulum(env_id, starts[0][1], 1010)
        names.append(f"{starts[0][0]}, PD controller, 1010 steps (past the time limit)")
        cases.append(run_case(env_id, starts[0][1], acts))
    if env_id == "HalfCheetah-v5":
        acts = uniform(1.0, 1005)
        names.append(f"{starts[1][0]}, uniform within bounds, 1005 steps (past the time limit)")
        cases.append(run_case(env_id, starts[1][1], acts))

    # Determinism self-check: the first case again gives the same floats.
    again = run_case(env_id, np.array(cases[0]["state"]), [np.array(a, np.float32) for a in cases[0]["actions"]])
    assert again["steps"] == cases[0]["steps"], "Gymnasium is not deterministic here?"

    spec = gym.spec(env_id)
    return {
        "gymnasium": gym.__version__,
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "env": env_id,
        "max_episode_steps": spec.max_episode_steps,
        "notes": [
            "Recorded by scripts/record_mujoco_fixtures.py; see its docstring for the procedure.",
            "Each case: gym.make(env), reset(seed=0), env.unwrapped.set_state(qpos, qvel) from "
            "`state` = qpos ++ qvel, then every action stepped (also after termination).",
            "Actions are float32 values; observations float64 (Gymnasium's dtype).",
        ],
        "case_names": names,
        "cases": cases,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    here = os.path.dirname(os.path.abspath(__file__))
    ap.add_argument("--out-dir", default=os.path.join(here, "..", "trainer", "tests", "fixtures"))
    ap.add_argument("--only", action="append", help="task id (repeatable); default all")
    args = ap.parse_args()
    if gym.__version__ != GYM_VERSION or mujoco.__version__ != MUJOCO_VERSION:
        sys.exit(f"need gymnasium {GYM_VERSION} and mujoco {MUJOCO_VERSION}, "
                 f"have {gym.__version__} and {mujoco.__version__}")
    for env_id in args.only or list(TASKS):
        fx = record(env_id)
        path = os.path.join(args.out_dir, f"mujoco_{TASKS[env_id][0]}.json")
        with open(path, "w") as f:
            json.dump(fx, f, separators=(",", ":"))
            f.write("\n")
        n_steps = sum(len(c["steps"]) for c in fx["cases"])
        n_term = sum(any(s["terminated"] for s in c["steps"]) for c in fx["cases"])
        n_trunc = sum(any(s["truncated"] for s in c["steps"]) for c in fx["cases"])
        print(f"{env_id}: {len(fx['cases'])} cases, {n_steps} steps, {n_term} terminate, "
              f"{n_trunc} truncate -> {path} ({os.path.getsize(path) // 1024} KiB)")


if __name__ == "__main__":
    main()
