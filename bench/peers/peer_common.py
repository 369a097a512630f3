"""Shared by the two Python peers: thread settings, an env-step counter, and the evaluation
protocol that matches `trainer`'s final evaluation (trainer/src/ppo/eval.rs).

Evaluation: one Gymnasium `Pendulum-v1` (200-step episodes), episode k reset with seed
`eval_seed + k` (10000, 10001, ...), the policy's deterministic action (the Gaussian's mean,
clipped to the action space by SB3's `predict`), the true reward summed over the episode; mean
and population std over the episodes.
"""

import json
import time

import gymnasium as gym
import numpy as np


def set_threads(n: int) -> None:
    """Pins torch's intra-op pool to `n` threads (1 here: our PPO is one thread)."""
    import torch

    torch.set_num_threads(n)


class StepCounter(gym.Wrapper):
    """Counts every `step` of the wrapped env, in one shared list cell per process."""

    total = [0]

    def step(self, action):
        StepCounter.total[0] += 1
        return self.env.step(action)


def evaluate(model, episodes: int, eval_seed: int, env_id: str = "Pendulum-v1") -> dict:
    env = gym.make(env_id)
    returns = []
    for k in range(episodes):
        obs, _ = env.reset(seed=eval_seed + k)
        ret, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action)
            ret += float(reward)
            done = terminated or truncated
        returns.append(ret)
    r = np.asarray(returns)
    return {"episodes": episodes, "mean_return": float(r.mean()), "std_return": float(r.std())}


def write_result(path: str, result: dict) -> None:
    with open(path, "w") as f:
        json.dump(result, f, indent=2)


def versions() -> dict:
    import importlib.metadata as md

    import torch

    names = ["torch", "stable-baselines3", "gymnasium", "imitation", "numpy"]
    out = {n: md.version(n) for n in names}
    out["torch_threads"] = torch.get_num_threads()
    return out


class Timer:
    def __enter__(self):
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.seconds = time.perf_counter() - self.t0

