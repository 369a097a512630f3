#!/usr/bin/env python3
"""Record reference trajectories of Gymnasium's Pendulum-v1 and MountainCarContinuous-v0.

The output feeds the parity tests of our Rust ports (trainer/tests/fixtures/):

    trainer/tests/fixtures/pendulum_v1.json
    trainer/tests/fixtures/mountain_car_continuous_v0.json

How to run (a throwaway venv outside the repo; the recorder needs nothing else):

    python3 -m venv /work/venv-gym
    /work/venv-gym/bin/pip install gymnasium==1.4.0 numpy==2.4.6
    /work/venv-gym/bin/python scripts/record_gym_fixtures.py            # writes both files
    /work/venv-gym/bin/python scripts/record_gym_fixtures.py --out-dir /tmp/fx   # elsewhere

Pinned versions (the fixtures were recorded with these; the script refuses another
gymnasium and warns on another numpy): gymnasium 1.4.0, numpy 2.4.6, CPython 3.11,
x86_64 Linux, glibc libm (the rewards go through libm's pow/powf, see below).

File format:

    {"gymnasium": "1.4.0", "numpy": "2.4.6", "notes": [...], "case_names": [...],
     "cases": [{"env": id, "state": [...], "actions": [[a], ...],
                "steps": [{"obs": [...], "reward": r, "terminated": b, "truncated": b}, ...]}],
     "resets": [{"seed": s, "obs": [...], "state": [...], "unit_draws": [...]}]}

A case is exactly the `replay` I/O: input {"env", "state", "actions"}, output {"steps"}.
`case_names[i]` describes `cases[i]` (kept out of the case objects on purpose).

How a case is recorded:
  * env = gym.make(id)  (TimeLimit<OrderEnforcing<PassiveEnvChecker<Env>>>, no action clipping
    wrapper); env.reset(seed=0); then env.unwrapped.state = np.array(state, dtype=np.float64).
    float64 is the dtype both envs' reset() stores, so the first step runs exactly like the
    first step after a real reset. Setting the unwrapped state leaves TimeLimit's step counter
    at 0, so step number k of the case (1-based) is TimeLimit's k.
  * each action is passed as np.array([a], dtype=np.float32) (the action space's dtype);
    every action value in the file is exactly representable as float32.
  * we keep stepping through *all* actions, also after the first terminated/truncated step:
    Gymnasium allows it through gym.make (OrderEnforcing only demands one reset; TimeLimit
    keeps returning truncated=True for every step >= max_episode_steps; MountainCar recomputes
    `terminated` from the state each step and keeps moving). len(steps) == len(actions) always.
    A test that models "episode ends at the first done" compares the prefix up to and including
    the first step with terminated or truncated; the few steps after it are extra.
  * floats are written as repr(float(x)) of the float32/float64 value: shortest round-trip
    text, exact. (Parse with serde_json's `float_roundtrip` feature to get exact f64s; obs are
    float32 values widened to f64, so `as f32` on them is exact.)

Resets: for seeds 0, 1, 2, 42, env.reset(seed=s) -> obs and env.unwrapped.state (float64), and
`unit_draws`: the first draws of np.random.Generator(np.random.PCG64(np.random.SeedSequence(s)))
.random(), i.e. the U[0,1) doubles that reset turns into low + (high - low) * u.

Self-check: before writing, every case is replayed by an explicit re-implementation written
the way a Rust port would compute (f64 arithmetic with explicit f32 roundings, glibc pow/powf
via ctypes) and must match Gymnasium bit for bit; the script aborts otherwise. That
re-implementation (pendulum_step_explicit / mountain_car_step_explicit) is the arithmetic
specification for the port.
"""

from __future__ import annotations

import argparse
import ctypes
import ctypes.util
import json
import math
import os
import sys
import warnings

import numpy as np

import gymnasium as gym

GYM_VERSION = "1.4.0"
NUMPY_VERSION = "2.4.6"

PENDULUM = "Pendulum-v1"
MOUNTAIN_CAR = "MountainCarContinuous-v0"
RESET_SEEDS = [0, 1, 2, 42]


def f32(x: float) -> float:
    """Round a Python float to the nearest float32 and widen it back (exact)."""
    return float(np.float32(x))


# ---------------------------------------------------------------------------------------------
# Explicit re-implementations (the port's arithmetic), used only for the self-check.
# ---------------------------------------------------------------------------------------------

_libm = ctypes.CDLL(ctypes.util.find_library("m") or "libm.so.6")
_libm.pow.restype = ctypes.c_double
_libm.pow.argtypes = [ctypes.c_double, ctypes.c_double]
_libm.powf.restype = ctypes.c_float
_libm.powf.argtypes = [ctypes.c_float, ctypes.c_float]


def _np_remainder(a: float, b: float) -> float:
    """numpy's float64 `%`: fmod, then shifted into the divisor's sign (b > 0 here)."""
    m = math.fmod(a, b)
    if m != 0.0:
        if (b < 0) != (m < 0):
            m += b
    else:
        m = math.copysign(0.0, b)
    return m


def pendulum_step_explicit(state, a):
    """One Pendulum-v1 step. state: (th, thdot) float64; a: float32 value of the action."""
    th, thdot = state
    u = min(max(a, -2.0), 2.0)  # np.clip(float32 array, -2.0, 2.0) -> float32, exact
    an = _np_remainder(th + math.pi, 2 * math.pi) - math.pi
    u2 = float(_libm.powf(u, 2.0))  # float32 u**2 is libm powf, NOT always round(u*u)
    costs = (_libm.pow(an, 2.0) + 0.1 * _libm.pow(thdot, 2.0)) + f32(f32(0.001) * u2)
    newthdot = thdot + (15.0 * math.sin(th) + f32(3.0 * u)) * 0.05
    newthdot = min(max(newthdot, -8.0), 8.0)
    newth = th + newthdot * 0.05
    obs = [f32(math.cos(newth)), f32(math.sin(newth)), f32(newthdot)]
    return (newth, newthdot), obs, -costs, False


def mountain_car_step_explicit(state, a, state_is_f64):
    """One MountainCarContinuous-v0 step.

    state: (position, velocity); state_is_f64: True for the state reset() (or our setter)
    stores, a float64 array; False after any step (the env stores float32 then).
    a: float32 value of the action. Returns (new_state (float32 values), obs, reward, terminated).
    """
    p, v = state
    # force = min(max(action[0], -1.0), 1.0): the float32 scalar unless it was clipped, then
    # the Python float -1.0 / 1.0 (and the arithmetic below changes type with it).
    clipped = a < -1.0 or a > 1.0
    force = -1.0 if a < -1.0 else (1.0 if a > 1.0 else a)
    three_p = 3.0 * p if state_is_f64 else f32(3.0 * p)
    c = 0.0025 * math.cos(three_p)  # Python float (f64)
    if clipped:
        term = force * 0.0015 - c  # all f64
    else:
        term = f32(f32(force * f32(0.0015)) - f32(c))  # float32 ops
    v_f32 = not state_is_f64  # dtype of `velocity` / `position` as numpy sees it
    p_f32 = not state_is_f64
    v = v + term if state_is_f64 else f32(v + f32(term))
    ms = 0.07 if not v_f32 else f32(0.07)
    if v > ms:
        v, v_f32 = 0.07, False
    if v < -ms:
        v, v_f32 = -0.07, False
    # position += velocity: float32 if position is float32 (a Python float operand is weak)
    p = f32(p + f32(v)) if p_f32 else p + v
    maxp = f32(0.6) if p_f32 else 0.6
    minp = f32(-1.2) if p_f32 else -1.2
    if p > maxp:
        p, p_f32 = 0.6, False
    if p < minp:
        p, p_f32 = -1.2, False
    minp = f32(-1.2) if p_f32 else -1.2
    if p == minp and v < 0:
        v = 0.0
    goal = f32(0.45) if p_f32 else 0.45  # comparison in float32 when position is float32
    terminated = bool(p >= goal and v >= 0)
    reward = 100.0 if terminated else 0.0
    reward = reward - _libm.pow(a, 2.0) * 0.1  # unclipped action; a*a is exact in f64
    new = (f32(p), f32(v))
    return new, [new[0], new[1]], reward, terminated


def replay_explicit(env_id, start, actions, max_steps):
    out = []
    if env_id == PENDULUM:
        s = tuple(start)
        for k, (a,) in enumerate(actions, start=1):
            s, obs, r, term = pendulum_step_explicit(s, a)
            out.append(dict(obs=obs, reward=r, terminated=term, truncated=k >= max_steps))
    else:
        s, is64 = tuple(start), True
        for k, (a,) in enumerate(actions, start=1):
            s, obs, r, term = mountain_car_step_explicit(s, a, is64)
            is64 = False
            out.append(dict(obs=obs, reward=r, terminated=term, truncated=k >= max_steps))
    return out


def same_bits(x: float, y: float) -> bool:
    return np.float64(x).tobytes() == np.float64(y).tobytes() or (x == 0.0 and y == 0.0)


# ---------------------------------------------------------------------------------------------
# Recording with the real Gymnasium
# ---------------------------------------------------------------------------------------------


def make(env_id):
    env = gym.make(env_id)
    wrappers = str(env)
    assert "ClipAction" not in wrappers and "RescaleAction" not in wrappers, wrappers
    return env


def record_case(env_id, state, actions):
    env = make(env_id)
    env.reset(seed=0)
    env.unwrapped.state = np.array(state, dtype=np.float64)
    assert env.get_wrapper_attr("_elapsed_steps") == 0
    steps = []
    for (a,) in actions:
        obs, r, term, trunc, _ = env.step(np.array([a], dtype=np.float32))
        assert obs.dtype == np.float32, obs.dtype
        steps.append(
            dict(obs=[float(x) for x in obs], reward=float(r), terminated=bool(term),
                 truncated=bool(trunc))
        )
    env.close()
    return dict(env=env_id, state=[float(x) for x in state], actions=[[a] for (a,) in actions],
                steps=steps)


def record_policy_case(env_id, state, policy, n_after_done, limit):
    """Actions chosen online by `policy(obs, t)`; stop `n_after_done` steps after the first done."""
    env = make(env_id)
    env.reset(seed=0)
    env.unwrapped.state = np.array(state, dtype=np.float64)
    obs = np.array(env.unwrapped.state, dtype=np.float32)
    actions, done_at = [], None
    for t in range(limit):
        a = f32(policy(obs, t))
        actions.append((a,))
        obs, _, term, trunc, _ = env.step(np.array([a], dtype=np.float32))
        if done_at is None and (term or trunc):
            done_at = t
        if done_at is not None and t >= done_at + n_after_done:
            break
    env.close()
    assert done_at is not None, f"{env_id} {state}: policy never finished the episode"
    return record_case(env_id, state, actions)


def record_resets(env_id):
    out = []
    for s in RESET_SEEDS:
        env = make(env_id)
        obs, _ = env.reset(seed=s)
        st = env.unwrapped.state
        assert st.dtype == np.float64 and obs.dtype == np.float32
        draws = np.random.Generator(np.random.PCG64(np.random.SeedSequence(s))).random(2)
        out.append(dict(seed=s, obs=[float(x) for x in obs], state=[float(x) for x in st],
                        unit_draws=[float(x) for x in draws]))
        env.close()
    return out


def acts(values):
    return [(f32(v),) for v in values]


def pendulum_cases(resets):
    rng = np.random.default_rng(20261213)
    uni = lambda n: rng.uniform(-3.0, 3.0, n)  # noqa: E731
    nxt = float(np.nextafter(np.float32(2.0), np.float32(3.0)))
    edge = [2.0, -2.0, nxt, -nxt, 1.9999999, -1.9999999, 3.0, -3.0, 0.0, -0.0, 1e-8, -1e-30,
            0.5, 5.0, -5.0, 100.0]
    cases = [
        ("hanging down [pi, 0], constant +5 (clipped to 2), 210 steps: truncated from step 200",
         [math.pi, 0.0], acts([5.0] * 210)),
        ("hanging down [pi, 0], uniform [-3, 3], 210 steps", [math.pi, 0.0], acts(uni(210))),
        ("hanging down [-pi, 0], constant -5, 120 steps", [-math.pi, 0.0], acts([-5.0] * 120)),
        ("near upright [0.05, 0], sinusoid 3 sin(0.1 t), 210 steps", [0.05, 0.0],
         acts([3.0 * math.sin(0.1 * t) for t in range(210)])),
        ("near upright [-0.02, 0.1], blocks of exactly +2 / -2, 100 steps", [-0.02, 0.1],
         acts([2.0 if (t // 10) % 2 == 0 else -2.0 for t in range(100)])),
        ("near upright [0.0, 0.0], zero torque, 60 steps", [0.0, 0.0], acts([0.0] * 60)),
        ("high velocity [1.0, 7.9], constant +5 (speed saturates at 8), 150 steps", [1.0, 7.9],
         acts([5.0] * 150)),
        ("max speed [-2.5, -8.0], constant -5 (theta winds far negative), 150 steps",
         [-2.5, -8.0], acts([-5.0] * 150)),
        ("theta beyond pi [10.0, 3.0], uniform [-3, 3], 100 steps", [10.0, 3.0], acts(uni(100))),
        ("[0.5, -0.5], cycling edge actions (+-2, next float32 past 2, +-3, +-0, tiny, 100), "
         "160 steps", [0.5, -0.5], acts([edge[t % len(edge)] for t in range(160)])),
    ]
    for r in resets:
        cases.append((f"state of reset(seed={r['seed']}), uniform [-3, 3], 205 steps",
                      r["state"], acts(uni(205))))
    return cases


def mountain_car_cases(resets):
    rng = np.random.default_rng(20261214)
    uni = lambda n, lo=-3.0, hi=3.0: rng.uniform(lo, hi, n)  # noqa: E731
    plain = [
        ("start [-0.5, 0], uniform [-3, 3], 300 steps", [-0.5, 0.0], acts(uni(300))),
        ("start [-0.52, 0], sinusoid 2 sin(0.05 t), 300 steps", [-0.52, 0.0],
         acts([2.0 * math.sin(0.05 * t) for t in range(300)])),
        ("near goal [0.44, 0.0], constant -5 (rolls back), 100 steps", [0.44, 0.0],
         acts([-5.0] * 100)),
        ("left wall [-1.2, -0.05], -5 x 40 then +1 x 60 (position clamps, velocity zeroed)",
         [-1.2, -0.05], acts([-5.0] * 40 + [1.0] * 60)),
        ("near wall [-1.15, -0.07], constant exactly -1.0, 120 steps", [-1.15, -0.07],
         acts([-1.0] * 120)),
        ("fast downhill [-0.9, 0.069], constant +5 (velocity clamps at 0.07), 60 steps", [-0.9, 0.069],
         acts([5.0] * 60)),
        ("[0.0, 0.0], cycling edge actions (+-1, next float32 past 1, +-3, +-0, tiny), 200 steps",
         [0.0, 0.0],
         acts([[1.0, -1.0, float(np.nextafter(np.float32(1.0), np.float32(2.0))),
                -float(np.nextafter(np.float32(1.0), np.float32(2.0))), 0.9999999, 3.0, -3.0,
                0.0, -0.0, 1e-8, 0.25, -0.75][t % 12] for t in range(200)])),
        ("start [-0.5, 0], small uniform [-0.3, 0.3], 1005 steps: truncated from step 999",
         [-0.5, 0.0], acts(uni(1005, -0.3, 0.3))),
        ("state of reset(seed=0), zero action, 1003 steps: truncated from step 999",
         resets[0]["state"], acts([0.0] * 1003)),
        # Start solved backwards (with mountain_car_step_explicit) so that step 2 lands exactly
        # on float32(0.45) = 0.44999998807907104 with v >= 0: Gymnasium says terminated because
        # `position >= self.goal_position` compares a float32 with a weak Python float, i.e. in
        # float32. A port comparing `p as f64 >= 0.45` says not terminated there.
        ("goal edge [0.4293795833394129, 0.011317685713077088], zero action: step 2 is exactly "
         "float32(0.45) -> terminated (float32 comparison), 6 steps",
         [0.4293795833394129, 0.011317685713077088], acts([0.0] * 6)),
    ]
    for r in resets[1:]:
        plain.append((f"state of reset(seed={r['seed']}), uniform [-3, 3], 300 steps",
                      r["state"], acts(uni(300))))

    def bang(mag):
        return lambda obs, t: mag if obs[1] >= 0 else -mag

    policy = [
        ("start [-0.5, 0], bang-bang exactly +-1.0 on sign(v) until the goal (terminated) +5",
         [-0.5, 0.0], bang(1.0), 5),
        ("start [-0.5, 0], bang-bang +-5 (clipped; reward uses 5) until the goal +5",
         [-0.5, 0.0], bang(5.0), 5),
        ("reset(seed=42) state, bang-bang +-1.5 until the goal +3", resets[3]["state"],
         bang(1.5), 3),
        ("near goal [0.43, 0.005], constant +5: terminates in a few steps, +8 after",
         [0.43, 0.005], lambda o, t: 5.0, 8),
        ("at the right end [0.55, 0.07], constant +1: position clamps at 0.6, terminated, +10",
         [0.55, 0.07], lambda o, t: 1.0, 10),
    ]
    return plain, policy


def check_case(case, name, max_steps):
    want = case["steps"]
    got = replay_explicit(case["env"], case["state"], case["actions"], max_steps)
    for k, (g, w) in enumerate(zip(got, want), start=1):
        ok = (all(same_bits(x, y) for x, y in zip(g["obs"], w["obs"]))
              and same_bits(g["reward"], w["reward"])
              and g["terminated"] == w["terminated"] and g["truncated"] == w["truncated"])
        if not ok:
            sys.exit(f"self-check failed: {case['env']} '{name}' step {k}:\n gym {w}\n explicit {g}")


def summary(cases, names):
    lines = []
    for c, n in zip(cases, names):
        first = next((k for k, s in enumerate(c["steps"], 1) if s["terminated"] or s["truncated"]),
                     None)
        kind = ""
        if first is not None:
            s = c["steps"][first - 1]
            kind = ("terminated" if s["terminated"] else "") + ("truncated" if s["truncated"] else "")
        lines.append(f"  {len(c['steps']):5d} steps, first done: {first} {kind}  | {n}")
    return "\n".join(lines)


def write(path, payload):
    # One step per line keeps the file diffable; everything else is plain json.
    with open(path, "w") as f:
        f.write("{\n")
        head = {k: v for k, v in payload.items() if k not in ("cases", "resets")}
        for k, v in head.items():
            f.write(f"  {json.dumps(k)}: {json.dumps(v)},\n")
        f.write('  "resets": [\n')
        f.write(",\n".join("    " + json.dumps(r) for r in payload["resets"]))
        f.write("\n  ],\n")
        f.write('  "cases": [\n')
        for i, c in enumerate(payload["cases"]):
            f.write("    {" + f'"env": {json.dumps(c["env"])}, "state": {json.dumps(c["state"])},\n')
            f.write(f'     "actions": {json.dumps(c["actions"])},\n')
            f.write('     "steps": [\n')
            f.write(",\n".join("      " + json.dumps(s) for s in c["steps"]))
            f.write("\n     ]}" + ("," if i + 1 < len(payload["cases"]) else "") + "\n")
        f.write("  ]\n}\n")
    with open(path) as f:  # round-trip sanity
        back = json.load(f)
    assert back["cases"] == payload["cases"] and back["resets"] == payload["resets"]


COMMON_NOTES = [
    "Recorded by scripts/record_gym_fixtures.py; see its docstring for the exact procedure.",
    "Each case: gym.make(env) (TimeLimit<OrderEnforcing<PassiveEnvChecker<env>>>, no ClipAction), "
    "reset(seed=0), then env.unwrapped.state = np.array(state, dtype=float64) (the dtype reset "
    "stores); TimeLimit's counter stays 0, so steps[k-1] is TimeLimit step k.",
    "Actions are passed as np.array([a], dtype=float32); every action value is exactly a float32.",
    "All actions are stepped, also after the first terminated/truncated step (Gymnasium allows "
    "it); len(steps) == len(actions). Compare the prefix up to the first done if your env stops.",
    "Floats are repr(float(x)) of the float32/float64 values (exact; parse with serde_json "
    "float_roundtrip). obs are float32 values.",
    "resets[i]: env.reset(seed) -> obs (float32), unwrapped.state (float64) and unit_draws, the "
    "first Generator(PCG64(SeedSequence(seed))).random() doubles.",
]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    here = os.path.dirname(os.path.abspath(__file__))
    ap.add_argument("--out-dir", default=os.path.join(here, "..", "trainer", "tests", "fixtures"))
    args = ap.parse_args()

    if gym.__version__ != GYM_VERSION:
        sys.exit(f"need gymnasium=={GYM_VERSION}, found {gym.__version__}")
    if np.__version__ != NUMPY_VERSION:
        print(f"warning: recorded with numpy {NUMPY_VERSION}, running {np.__version__}",
              file=sys.stderr)
    os.makedirs(args.out_dir, exist_ok=True)
    warnings.simplefilter("ignore")  # PassiveEnvChecker's notes about out-of-space actions

    # ---- Pendulum-v1 ----
    p_resets = record_resets(PENDULUM)
    for r in p_resets:
        lo, hi = np.array([-math.pi, -1.0]), np.array([math.pi, 1.0])
        assert r["state"] == [float(x) for x in lo + (hi - lo) * np.array(r["unit_draws"])]
    names, cases = [], []
    for name, state, actions in pendulum_cases(p_resets):
        names.append(name)
        cases.append(record_case(PENDULUM, state, actions))
    for c, n in zip(cases, names):
        check_case(c, n, 200)
    payload = dict(gymnasium=gym.__version__, numpy=np.__version__, env=PENDULUM,
                   max_episode_steps=200, notes=COMMON_NOTES, case_names=names, resets=p_resets,
                   cases=cases)
    path = os.path.join(args.out_dir, "pendulum_v1.json")
    write(path, payload)
    print(f"{path}: {len(cases)} cases, {sum(len(c['steps']) for c in cases)} steps, "
          f"{os.path.getsize(path)} bytes\n{summary(cases, names)}")

    # ---- MountainCarContinuous-v0 ----
    m_resets = record_resets(MOUNTAIN_CAR)
    for r in m_resets:
        assert r["state"] == [float(-0.6 + (-0.4 - -0.6) * r["unit_draws"][0]), 0.0]
    plain, policy = mountain_car_cases(m_resets)
    names, cases = [], []
    for name, state, actions in plain:
        names.append(name)
        cases.append(record_case(MOUNTAIN_CAR, state, actions))
    for name, state, pol, after in policy:
        names.append(name)
        cases.append(record_policy_case(MOUNTAIN_CAR, state, pol, after, 1100))
    for c, n in zip(cases, names):
        check_case(c, n, 999)
    payload = dict(gymnasium=gym.__version__, numpy=np.__version__, env=MOUNTAIN_CAR,
                   max_episode_steps=999, notes=COMMON_NOTES, case_names=names,
                   resets=m_resets, cases=cases)
    path = os.path.join(args.out_dir, "mountain_car_continuous_v0.json")
    write(path, payload)
    print(f"{path}: {len(cases)} cases, {sum(len(c['steps']) for c in cases)} steps, "
          f"{os.path.getsize(path)} bytes\n{summary(cases, names)}")
    print("self-check: every step matches the explicit re-implementation bit for bit")


if __name__ == "__main__":
    main()
