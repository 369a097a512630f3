"""Clips from arrays and fragments, and the MuJoCo render rows on a stand-in model whose
numbers are worked out by hand (the layouts of docs/MUJOCO.md, "Render states")."""

from types import SimpleNamespace

import numpy as np
import pytest

from rlhf_client import Clip, mujoco_render_row, segments
from rlhf_client.clips import INFO_KEY


def test_a_clip_from_numpy_arrays():
    clip = Clip.from_arrays("Pendulum-v1", np.zeros((4, 3), np.float32), np.ones(3), fps=15)
    assert (len(clip.observations), len(clip.actions), clip.actions[0]) == (4, 3, [1.0])
    assert clip.to_json()["fps"] == 15.0 and "render" not in clip.to_json()


@pytest.mark.parametrize("obs, acts, kwargs, field", [
    (np.zeros((3, 3)), np.zeros((3, 1)), {}, "observations"),
    (np.zeros((1, 3)), np.zeros((0, 1)), {}, "actions"),
    (np.array([[0, 0, 0], [0, np.nan, 0]]), np.zeros((1, 1)), {}, "observations[1][1]"),
    (np.zeros((2, 3)), np.zeros((1, 1)), {"fps": 0}, "fps"),
    (np.zeros((2, 3)), np.zeros((1, 1)), {"fps": 1e-320}, "fps"),
    (np.zeros((2, 3)), np.zeros((1, 1)), {"fps": 241}, "fps"),
    (np.zeros((2, 3)), np.zeros((1, 1)), {"render": np.zeros((2, 2))}, "render"),
    (np.zeros((2, 100_000)), np.zeros((1, 1)), {}, "observations[0]"),
    (np.zeros((2, 3)), np.zeros((1, 2)), {}, "actions[0]"),
])
def test_a_bad_clip_fails_where_it_is_built_naming_the_field(obs, acts, kwargs, field):
    with pytest.raises(ValueError, match=rf"^{field.replace('[', '.').replace(']', '.')}: "):
        Clip.from_arrays("Pendulum-v1", obs, acts, **kwargs)


def test_a_mujoco_clip_needs_its_render_rows():
    with pytest.raises(ValueError, match="render: is required for Hopper-v5"):
        Clip.from_arrays("Hopper-v5", np.zeros((2, 11)), np.zeros((1, 3)))


def test_mujoco_render_rows_have_the_tasks_width():
    with pytest.raises(ValueError, match=r"^render.0.: has 9 values, but each row of a Hopper-v5 clip's render has 24"):
        Clip.from_arrays("Hopper-v5", np.zeros((2, 11)), np.zeros((1, 3)), render=np.zeros((2, 9)))


def test_a_fragment_with_render_rows_in_its_infos():
    rows = [[float(i)] * 24 for i in range(4)]  # Hopper: 4 + 4 geoms × 5
    infos = [{INFO_KEY: (rows[i], rows[i + 1])} for i in range(3)]
    fragment = SimpleNamespace(obs=np.zeros((4, 11)), acts=np.zeros((3, 3)), infos=infos)
    clip = Clip.from_fragment("Hopper-v5", fragment, fps=20)
    assert clip.render == rows and clip.fps == 20.0


# A stand-in model: a floor plane, a capsule along z, a box, a sphere (mjtGeom 0, 3, 6, 2).
def _model_and_data(nq=6, nbody=3):
    eye = np.eye(3).ravel()
    model = SimpleNamespace(
        geom_type=np.array([0, 3, 6, 2]),
        geom_size=np.array([[1, 1, 1], [0.05, 0.2, 0], [0.3, 0.1, 0.02], [0.07, 0, 0]]),
        body_names=["world", "fingertip", "target"],
    )
    data = SimpleNamespace(
        geom_xpos=np.array([[0, 0, 0], [1, 2, 3], [0, 0, 1], [4, 5, 6]], float),
        geom_xmat=np.tile(eye, (4, 1)),
        qpos=np.arange(nq, dtype=float) * 0.5,
        qvel=-np.arange(nq, dtype=float),
        site_xpos=np.array([[0.1, 0.2, 0.9]]),
        xpos=np.arange(nbody * 3, dtype=float).reshape(nbody, 3),
        xquat=np.tile([1.0, 0, 0, 0], (nbody, 1)),
        cfrc_ext=np.full((nbody, 6), 3.0),
    )
    return model, data


def test_segments_of_each_geom_kind_on_the_side_plane():
    model, data = _model_and_data()
    # capsule at (1,2,3), axis z, half-length 0.2: x 1..1, z 2.8..3.2, r 0.05
    # box at (0,0,1), axis x, half 0.3: x -0.3..0.3, z 1..1, r min(0.1, 0.02)
    # sphere at (4,5,6): a point, r 0.07; the plane skipped
    assert segments(model, data, 0, 2) == pytest.approx(
        [1, 2.8, 1, 3.2, 0.05, -0.3, 1, 0.3, 1, 0.02, 4, 6, 4, 6, 0.07])


def test_render_row_layouts():
    model, data = _model_and_data()
    seg = segments(model, data, 0, 2)
    assert mujoco_render_row("Hopper-v5", model, data) == pytest.approx([0, 0.5, 1.0, 5.0] + seg)
    assert mujoco_render_row("Walker2d-v5", model, data)[:3] == [0, 0.5, 1.0]
    assert mujoco_render_row("InvertedDoublePendulum-v5", model, data)[:5] == [0, 0.1, 0.9, -1, -2]
    reacher = mujoco_render_row("Reacher-v5", model, data)
    assert reacher[:6] == [3, 4, 5, 6, 7, 8] and reacher[6:] == segments(model, data, 0, 1)
    ant = mujoco_render_row("Ant-v5", model, data)
    assert len(ant) == 2 + 2 * 7 + 3 * 6 and ant[:2] == [3, 4] and ant[-1] == 1.0
    with pytest.raises(ValueError):
        mujoco_render_row("Pendulum-v1", model, data)
