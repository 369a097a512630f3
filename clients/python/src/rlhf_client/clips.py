"""Clips from Gymnasium data: `Clip.from_arrays`, `Clip.from_fragment` (imitation's
`TrajectoryWithRew`), and the MuJoCo tasks' render rows (`mujoco_render_row`).

A clip is a segment of T actions and T+1 observations (the seed's σ plus the final
observation), played at `fps` (`wire::Clip`, wire/src/clip.rs). The labelling page draws
Pendulum-v1 and MountainCarContinuous-v0 from their observations; the MuJoCo v5 tasks from
their `render` rows, one per observation, which the server requires for them. The rows are
the ones the Rust trainer sends (`Env::render_state`, docs/MUJOCO.md "Render states"): a head
of the task's reward inputs, then one segment `[ax, ay, bx, by, r]` per geom in model order
(the floor plane skipped), projected on the task's plane. `mujoco_render_row(env)` computes
them from `env.unwrapped.model` and `.data` after `reset` and after each `step`;
`RenderRows`, a Gymnasium wrapper, puts them in each step's `info` so that imitation's
fragments carry them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Optional, Sequence

import numpy as np

#: The ids the server knows (wire::KNOWN_ENVS), and which need render rows.
CLASSIC_ENVS = ("Pendulum-v1", "MountainCarContinuous-v0")
MUJOCO_ENVS = (
    "InvertedPendulum-v5",
    "InvertedDoublePendulum-v5",
    "Reacher-v5",
    "Swimmer-v5",
    "HalfCheetah-v5",
    "Hopper-v5",
    "Walker2d-v5",
    "Ant-v5",
)
MAX_STEPS = 1000
MIN_FPS = 1.0
MAX_FPS = 240.0
#: Values per observation, action and render row of each env (wire::envs::ENVS, which the
#: server checks clips against; render rows only for the MuJoCo tasks).
WIDTHS: dict[str, tuple[int, int, Optional[int]]] = {
    "Pendulum-v1": (3, 1, None),
    "MountainCarContinuous-v0": (2, 1, None),
    "InvertedPendulum-v5": (4, 1, 2 + 3 * 5),
    "InvertedDoublePendulum-v5": (9, 1, 5 + 4 * 5),
    "Reacher-v5": (10, 2, 6 + 9 * 5),
    "Swimmer-v5": (8, 2, 2 + 3 * 5),
    "HalfCheetah-v5": (17, 6, 3 + 8 * 5),
    "Hopper-v5": (11, 3, 4 + 4 * 5),
    "Walker2d-v5": (17, 6, 3 + 7 * 5),
    "Ant-v5": (105, 8, 2 + 13 * 7 + 14 * 6),
}

#: The `info` key `RenderRows` writes: (row before the step, row after it).
INFO_KEY = "rlhf_render"


def _rows(name: str, a: Any, width: Optional[int] = None) -> list[list[float]]:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr.reshape(-1, 1)  # a scalar per step (a discrete action, a 1-D obs)
    elif arr.shape[0] > 0:
        arr = arr.reshape(arr.shape[0], -1)  # image-like observations flattened per row
    if not np.all(np.isfinite(arr)):
        i, j = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{name}[{i}][{j}]: must be a finite number")
    return arr.tolist()


@dataclass(frozen=True)
class Clip:
    env: str
    fps: float
    observations: list[list[float]]
    actions: list[list[float]]
    render: Optional[list[list[float]]] = None

    @staticmethod
    def from_arrays(env: str, observations: Any, actions: Any, *, fps: float = 30.0,
                    render: Any = None) -> "Clip":
        """A clip of T+1 observations and T actions (numpy arrays or nested lists).

        Checks here what the server would refuse (ValueError naming the field), so a bad clip
        fails where it is built; the server checks again (`ApiError` with `field`).
        """
        obs = _rows("observations", observations)
        acts = _rows("actions", actions)
        if not 1 <= len(acts) <= MAX_STEPS:
            raise ValueError(f"actions: must have between 1 and {MAX_STEPS} rows, got {len(acts)}")
        if len(obs) != len(acts) + 1:
            raise ValueError(f"observations: must have one more row than actions ({len(acts) + 1}), got {len(obs)}")
        if not (math.isfinite(fps) and MIN_FPS <= fps <= MAX_FPS):
            raise ValueError(f"fps: must be a number of frames per second from {MIN_FPS:g} to {MAX_FPS:g}")
        rows = None if render is None else _rows("render", render)
        obs_width, act_width, render_width = WIDTHS.get(env, (None, None, None))
        if rows is not None and env in WIDTHS and render_width is None:
            raise ValueError(f"render: {env} clips have no render rows: the labelling page draws them from their observations")
        if rows is not None and len(rows) != len(obs):
            raise ValueError(f"render: must have one row per observation ({len(obs)}), got {len(rows)}")
        if rows is None and env in MUJOCO_ENVS:
            raise ValueError(f"render: is required for {env} (mujoco_render_row, RenderRows)")
        for field, got, width in (("observations", obs, obs_width), ("actions", acts, act_width),
                                  ("render", rows, render_width)):
            bad = next((i for i, row in enumerate(got or []) if width is not None and len(row) != width), None)
            if bad is not None:
                raise ValueError(f"{field}[{bad}]: has {len(got[bad])} values, but each row of a {env} clip's {field} has {width}")
        return Clip(env=env, fps=float(fps), observations=obs, actions=acts, render=rows)

    @staticmethod
    def from_fragment(env: str, fragment: Any, *, fps: float = 30.0) -> "Clip":
        """A clip of an imitation `TrajectoryWithRew` fragment (`obs`: T+1, `acts`: T).

        For a MuJoCo task the fragment's `infos` must hold the render rows that `RenderRows`
        writes (`info["rlhf_render"]`): the row before step 0, then each step's row after it.
        """
        render = None
        infos = getattr(fragment, "infos", None)
        if infos is not None and len(infos) > 0 and INFO_KEY in infos[0]:
            render = [infos[0][INFO_KEY][0]] + [info[INFO_KEY][1] for info in infos]
        return Clip.from_arrays(env, fragment.obs, fragment.acts, fps=fps, render=render)

    def to_json(self) -> dict:
        j: dict = {"env": self.env, "fps": self.fps, "observations": self.observations,
                   "actions": self.actions}
        if self.render is not None:
            j["render"] = self.render
        return j

    @staticmethod
    def from_json(j: Mapping[str, Any]) -> "Clip":
        return Clip(j["env"], j["fps"], j["observations"], j["actions"], j.get("render"))


# mjtGeom: plane, hfield, sphere, capsule, ellipsoid, cylinder, box.
_PLANE, _SPHERE, _BOX = 0, 2, 6


def segments(model: Any, data: Any, u: int, v: int) -> list[float]:
    """`[ax, ay, bx, by, r]` per geom in model order, the floor plane skipped, on the plane of
    world axes `u`, `v` (trainer/src/env/mujoco/model.rs, `Sim::segments`): capsules and
    cylinders ± half-length along the local z axis, spheres a point, boxes ± the local-x half
    extent with the smaller other half extent as radius."""
    types = np.asarray(model.geom_type)
    sizes = np.asarray(model.geom_size, dtype=np.float64).reshape(-1, 3)
    pos = np.asarray(data.geom_xpos, dtype=np.float64).reshape(-1, 3)
    mat = np.asarray(data.geom_xmat, dtype=np.float64).reshape(-1, 9)
    out: list[float] = []
    for g in range(len(types)):
        p, r, s = pos[g], mat[g], sizes[g]
        t = int(types[g])
        if t == _PLANE:
            continue
        if t == _SPHERE:
            half, axis, radius = 0.0, (r[2], r[5], r[8]), s[0]
        elif t == _BOX:
            half, axis, radius = s[0], (r[0], r[3], r[6]), min(s[1], s[2])
        else:
            half, axis, radius = s[1], (r[2], r[5], r[8]), s[0]
        out += [p[u] - half * axis[u], p[v] - half * axis[v],
                p[u] + half * axis[u], p[v] + half * axis[v], radius]
    return [float(x) for x in out]


def _body(model: Any, name: str) -> int:
    try:
        return int(model.body(name).id)  # the mujoco bindings
    except AttributeError:
        return list(model.body_names).index(name)  # a stand-in model (tests)


def mujoco_render_row(env_id: str, model: Any, data: Any) -> list[float]:
    """The render row of a MuJoCo v5 task in its state now (`Env::render_state` of the Rust
    trainer; layouts in docs/MUJOCO.md). `model`, `data`: `env.unwrapped.model`, `.data`."""
    q = np.asarray(data.qpos, dtype=np.float64)
    if env_id == "InvertedPendulum-v5":
        head = [q[0], q[1]]
        uv = (0, 2)
    elif env_id == "InvertedDoublePendulum-v5":
        tip = np.asarray(data.site_xpos, dtype=np.float64).reshape(-1, 3)[0]
        qv = np.asarray(data.qvel, dtype=np.float64)
        head = [q[0], tip[0], tip[2], qv[1], qv[2]]
        uv = (0, 2)
    elif env_id == "Reacher-v5":
        x = np.asarray(data.xpos, dtype=np.float64).reshape(-1, 3)
        f, t = x[_body(model, "fingertip")], x[_body(model, "target")]
        head = [*f, *t]
        uv = (0, 1)
    elif env_id == "Swimmer-v5":
        head = [q[0], q[1]]
        uv = (0, 1)
    elif env_id in ("HalfCheetah-v5", "Walker2d-v5"):
        head = [q[0], q[1], q[2]]
        uv = (0, 2)
    elif env_id == "Hopper-v5":
        state = np.concatenate([q, np.asarray(data.qvel, dtype=np.float64)])[2:]
        head = [q[0], q[1], q[2], float(np.max(np.abs(state)))]  # NaN if any is NaN
        uv = (0, 2)
    elif env_id == "Ant-v5":
        xpos = np.asarray(data.xpos, dtype=np.float64).reshape(-1, 3)
        xquat = np.asarray(data.xquat, dtype=np.float64).reshape(-1, 4)
        row = [xpos[1][0], xpos[1][1]]
        for b in range(1, len(xpos)):
            row += [*xpos[b], *xquat[b]]
        row += np.clip(np.asarray(data.cfrc_ext, dtype=np.float64).ravel(), -1.0, 1.0).tolist()
        return [float(x) for x in row]
    else:
        raise ValueError(f"{env_id} is not one of the MuJoCo tasks {', '.join(MUJOCO_ENVS)}")
    return [float(x) for x in head] + segments(model, data, *uv)


def render_row_of(env: Any) -> list[float]:
    """`mujoco_render_row` of a Gymnasium MuJoCo env (its `spec.id`, `unwrapped.model/.data`)."""
    inner = env.unwrapped
    return mujoco_render_row(env.spec.id, inner.model, inner.data)


try:  # The wrapper only where Gymnasium is installed; the client does not need it.
    import gymnasium as _gym

    class RenderRows(_gym.Wrapper):
        """Adds `info["rlhf_render"] = (row before, row after)` to every step of a MuJoCo
        task, so that a trajectory's (and imitation's fragments') infos carry the render rows
        `Clip.from_fragment` sends."""

        def reset(self, **kwargs: Any):
            obs, info = self.env.reset(**kwargs)
            self._row = render_row_of(self.env)
            return obs, info

        def step(self, action: Any):
            obs, reward, terminated, truncated, info = self.env.step(action)
            row = render_row_of(self.env)
            info = {**info, INFO_KEY: (self._row, row)}
            self._row = row
            return obs, reward, terminated, truncated, info

except ImportError:  # pragma: no cover
    pass
