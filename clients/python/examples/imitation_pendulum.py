"""imitation 1.0.1's `PreferenceComparisons` on Pendulum-v1, its labels asked through this
project's server with `rlhf_client.RestGatherer` (issue 19, item 5).

The set-up is imitation's tutorial "Learning a Reward Function using Preference Comparisons",
the same one `bench/peers/imitation_pref.py` runs with imitation's own `SyntheticGatherer`
(keep the two in step): `make_vec_env` (8 envs), `BasicRewardNet` with a `RunningNorm` input,
`RandomFragmenter`, `BasicRewardTrainer` (cross-entropy, 3 epochs), the tutorial's PPO
(FeedForward32Policy, normalised features, 2048-step rollouts, lr 2e-3, clip 0.1, γ 0.97,
ent_coef 0.01), exploration_frac 0.05, initial_comparison_frac 0.1, initial_epoch_multiplier
4, the hyperbolic query schedule. Only the gatherer differs: every fragment pair becomes a
query of a run on the server, and whoever labels that run answers it.

Two ways to run it (a Python with imitation 1.0.1 and this package, e.g. bench/peers/.venv
plus `pip install ./clients/python`):

    # 1. Self-contained: start a server on a free port with a fresh database and a label-bot
    #    (the synthetic Boltzmann-rational teacher, β = 1: what SyntheticGatherer simulates).
    python imitation_pendulum.py --spawn-server target/release/server \
        --label-bot target/release/label-bot --result out.json

    # 2. Against a server you run: the admin token in RLHF_ADMIN_TOKEN; label in the browser
    #    (http://HOST:PORT/label?token=lab_…, a token from `server labeller add NAME`), or let a
    #    label-bot answer, or both.
    RLHF_ADMIN_TOKEN=... python imitation_pendulum.py --server http://127.0.0.1:8080 \
        --comparisons 100 --total-steps 24576 --iterations 5

Prints, and with --result writes as JSON: the final return of the policy imitation trained
(deterministic, 100 episodes, reset seeds 10000 + k, true reward: `bench/peers/peer_common.py`'s
protocol), the train time, the env steps, and how long training waited for the labels: each
`RestGatherer` call's seconds (post the pairs, then poll until every answer is in).
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from imitation.algorithms import preference_comparisons as pc
from imitation.policies.base import FeedForward32Policy, NormalizeFeaturesExtractor
from imitation.rewards.reward_nets import BasicRewardNet
from imitation.util.networks import RunningNorm
from imitation.util.util import make_vec_env
from stable_baselines3 import PPO

from rlhf_client import Client, RestGatherer

ENV = "Pendulum-v1"


class StepCounter(gym.Wrapper):
    """Counts every `step` of every env copy (imitation samples extra ones for fragments)."""

    total = [0]

    def step(self, action):
        StepCounter.total[0] += 1
        return self.env.step(action)


class TimedGatherer(RestGatherer):
    """`RestGatherer` that records, per call, the pairs asked, kept, and the seconds it took."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.rounds: list[dict] = []

    def __call__(self, fragment_pairs):
        asked, t0 = len(fragment_pairs), time.perf_counter()
        mu = super().__call__(fragment_pairs)
        self.rounds.append({"pairs": asked, "kept": len(mu), "seconds": time.perf_counter() - t0})
        return mu


class SpawnedServer:
    """`server` on 127.0.0.1 with a free port and a fresh database in a temporary folder, and
    a `label-bot` with a labeller of its own; both stopped on exit."""

    def __init__(self, server_bin: str, bot_bin: str | None, bot_args: list[str]):
        self.folder = tempfile.TemporaryDirectory(prefix="imitation-pendulum-")
        self.token = "adm_" + secrets.token_hex(16)
        self.server_bin, self.bot_bin, self.bot_args = server_bin, bot_bin, bot_args
        self.procs: list[subprocess.Popen] = []

    def __enter__(self) -> "SpawnedServer":
        folder = Path(self.folder.name)
        out = open(folder / "server.out", "w+")
        log = open(folder / "server.log", "w")
        proc = subprocess.Popen(
            [self.server_bin, "--bind", "127.0.0.1:0", "--database-url",
             f"sqlite://{folder}/db/rlhf.db", "--admin-token", self.token],
            stdout=out, stderr=log,
        )  # fmt: skip
        self.procs.append(proc)
        self.url = None
        for _ in range(600):
            out.seek(0)
            for line in out:
                if line.startswith("listening on "):
                    self.url = line.split()[-1]
            if self.url or proc.poll() is not None:
                break
            time.sleep(0.05)
        if self.url is None:
            self.__exit__()
            sys.exit(f"the server did not start; see {folder}/server.log")
        if self.bot_bin:
            with Client(self.url, self.token, max_wait=60) as admin:
                labeller = admin.create_labeller(f"label-bot-{secrets.token_hex(3)}")
            self.procs.append(subprocess.Popen(
                [self.bot_bin, "--server", self.url, "--token", labeller.token, *self.bot_args],
                stdout=subprocess.DEVNULL, stderr=open(folder / "label-bot.log", "w"),
            ))  # fmt: skip
        return self

    def __exit__(self, *exc) -> None:
        for proc in reversed(self.procs):
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
        self.folder.cleanup()


def evaluate(model, episodes: int, eval_seed: int) -> dict:
    """Deterministic policy, true reward, episode k reset with seed eval_seed + k."""
    env = gym.make(ENV)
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


def train(args, admin: Client) -> dict:
    torch.set_num_threads(args.threads)
    run = admin.create_run(
        f"imitation PreferenceComparisons, seed {args.seed}", ENV,
        config={"from": "clients/python/examples/imitation_pendulum.py", "seed": args.seed,
                "total_steps": args.total_steps, "comparisons": args.comparisons},
    )  # fmt: skip
    print(f"run {run.id} on {admin.url}; a person labels at {admin.url}/label", file=sys.stderr)

    rng = np.random.default_rng(args.seed)
    venv = make_vec_env(ENV, rng=rng, post_wrappers=[lambda env, _i: StepCounter(env)])
    reward_net = BasicRewardNet(
        venv.observation_space, venv.action_space, normalize_input_layer=RunningNorm
    )
    fragmenter = pc.RandomFragmenter(warning_threshold=0, rng=rng)
    gatherer = TimedGatherer(
        admin, run.id, ENV, fps=args.fps, timeout=args.label_timeout,
        poll_seconds=args.poll_seconds, progress=args.progress,
    )  # fmt: skip
    preference_model = pc.PreferenceModel(reward_net)
    reward_trainer = pc.BasicRewardTrainer(
        preference_model=preference_model,
        loss=pc.CrossEntropyRewardLoss(),
        epochs=3,
        rng=rng,
    )
    agent = PPO(
        policy=FeedForward32Policy,
        policy_kwargs=dict(
            features_extractor_class=NormalizeFeaturesExtractor,
            features_extractor_kwargs=dict(normalize_class=RunningNorm),
        ),
        env=venv,
        seed=args.seed,
        n_steps=2048 // venv.num_envs,
        batch_size=64,
        ent_coef=0.01,
        learning_rate=2e-3,
        clip_range=0.1,
        gae_lambda=0.95,
        gamma=0.97,
        n_epochs=10,
        device="cpu",
    )
    trajectory_generator = pc.AgentTrainer(
        algorithm=agent, reward_fn=reward_net, venv=venv, exploration_frac=0.05, rng=rng
    )
    comparisons = pc.PreferenceComparisons(
        trajectory_generator,
        reward_net,
        num_iterations=args.iterations,
        fragmenter=fragmenter,
        preference_gatherer=gatherer,
        reward_trainer=reward_trainer,
        fragment_length=args.fragment_len,
        transition_oversampling=1,
        initial_comparison_frac=0.1,
        allow_variable_horizon=False,
        initial_epoch_multiplier=4,
        query_schedule="hyperbolic",
    )
    # train() runs iterations + 1 rounds of total_timesteps // iterations agent steps each,
    # rounded up to whole 2048-step rollouts (see bench/peers/imitation_pref.py): asking for
    # per_round × iterations makes the agent take exactly --total-steps when that is a
    # multiple of 2048 × (iterations + 1), e.g. 249,856 = 61 × 4096.
    per_round = args.total_steps // (args.iterations + 1)
    t0 = time.perf_counter()
    stats = comparisons.train(
        total_timesteps=per_round * args.iterations, total_comparisons=args.comparisons
    )
    train_seconds = time.perf_counter() - t0
    run_stats = admin.stats(run.id)
    admin.set_run_status(run.id, "finished")
    waits = [r["seconds"] for r in gatherer.rounds]
    per_pair = [r["seconds"] / r["pairs"] for r in gatherer.rounds if r["pairs"]]
    return {
        "run_id": run.id,
        "train_seconds": train_seconds,
        "env_steps": StepCounter.total[0],
        "agent_steps": int(agent.num_timesteps),
        "comparisons": len(comparisons.dataset),
        "pairs_asked": sum(r["pairs"] for r in gatherer.rounds),
        "reward_accuracy": float(stats["reward_accuracy"]),
        "labels": {
            "rounds": len(gatherer.rounds),
            "wait_seconds_total": float(sum(waits)),
            "wait_seconds_median_round": float(np.median(waits)) if waits else None,
            "wait_seconds_max_round": float(max(waits)) if waits else None,
            "seconds_per_pair_median": float(np.median(per_pair)) if per_pair else None,
            "labellers": [
                {"name": s.name, "answers": s.answers,
                 "median_answer_seconds": s.median_answer_seconds}
                for s in run_stats.labellers
            ],  # fmt: skip
            "per_round": gatherer.rounds,
        },
        **evaluate(agent, args.eval_episodes, args.eval_seed),
        "versions": versions(),
    }


def versions() -> dict:
    import importlib.metadata as md

    names = ["torch", "stable-baselines3", "gymnasium", "imitation", "numpy", "rlhf-client"]
    return {n: md.version(n) for n in names} | {"torch_threads": torch.get_num_threads()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--server", help="URL of a running server (admin token: RLHF_ADMIN_TOKEN)")
    where.add_argument("--spawn-server", metavar="SERVER_BIN",
                       help="start this `server` binary on a free port with a fresh database")  # fmt: skip
    p.add_argument("--label-bot", metavar="LABEL_BOT_BIN",
                   help="with --spawn-server: start this `label-bot` to answer")  # fmt: skip
    p.add_argument("--bot-args", default="--teacher stochastic --teacher-beta 1 --poll-seconds 0.1",
                   help="the label-bot's flags (default: Boltzmann-rational, β = 1, like "
                        "imitation's SyntheticGatherer; 0.1 s polls while idle)")  # fmt: skip
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--total-steps", type=int, default=249_856, help="agent steps")
    p.add_argument("--comparisons", type=int, default=1000)
    p.add_argument("--fragment-len", type=int, default=25)
    p.add_argument("--iterations", type=int, default=60)
    p.add_argument("--eval-episodes", type=int, default=100)
    p.add_argument("--eval-seed", type=int, default=10_000)
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--fps", type=float, default=30.0, help="clips' playback rate (people: 15)")
    p.add_argument("--label-timeout", type=float, default=None,
                   help="seconds a round waits for its answers (default: until all are in)")  # fmt: skip
    p.add_argument("--poll-seconds", type=float, default=0.2, help="gatherer's polling period")
    p.add_argument("--progress", action="store_true", help="a tqdm bar per round")
    p.add_argument("--result", help="write the result as JSON here")
    args = p.parse_args()
    if args.label_bot and not args.spawn_server:
        p.error("--label-bot goes with --spawn-server (against --server, run your own bot)")

    if args.spawn_server:
        with SpawnedServer(args.spawn_server, args.label_bot, shlex.split(args.bot_args)) as s:
            with Client(s.url, s.token, max_wait=60) as admin:
                result = train(args, admin)
    else:
        with Client(args.server, os.environ["RLHF_ADMIN_TOKEN"], max_wait=60) as admin:
            result = train(args, admin)
    if args.result:
        Path(args.result).write_text(json.dumps(result, indent=2) + "\n")
    lab = result["labels"]
    print(f"final return {result['mean_return']:.1f} ± {result['std_return']:.1f} over "
          f"{result['episodes']} episodes; {result['comparisons']} comparisons in "
          f"{lab['rounds']} rounds, training waited {lab['wait_seconds_total']:.1f} s for "
          f"labels (median round {lab['wait_seconds_median_round']:.2f} s); train "
          f"{result['train_seconds']:.0f} s")  # fmt: skip


if __name__ == "__main__":
    main()
