"""Pendulum clips whose oracle answer is known: upright (θ = 0) beats hanging (θ = π)."""

import numpy as np

from rlhf_client import Clip


def pendulum(theta: float, steps: int = 5) -> Clip:
    obs = np.tile([np.cos(theta), np.sin(theta), 0.0], (steps + 1, 1))
    return Clip.from_arrays("Pendulum-v1", obs, np.zeros((steps, 1)), fps=30)


class Fragment:
    """What imitation's TrajectoryWithRew fragment offers a gatherer: obs, acts, infos."""

    def __init__(self, clip: Clip):
        self.obs = np.asarray(clip.observations)
        self.acts = np.asarray(clip.actions)
        self.infos = None
