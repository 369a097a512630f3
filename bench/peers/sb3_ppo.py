"""Peer 1: Stable-Baselines3 PPO on Pendulum-v1's true reward, with rl-zoo's tuned settings.

The hyperparameters are rl-zoo3 2.9.2's `hyperparams/ppo.yml` entry for Pendulum-v1, which
sets n_envs 4, n_timesteps 1e5, policy MlpPolicy, n_steps 1024, gae_lambda 0.95, gamma 0.9,
n_epochs 10, ent_coef 0.0, learning_rate 1e-3, clip_range 0.2, use_sde True, sde_sample_freq 4.
Everything else is SB3's default (batch_size 64, vf_coef 0.5, max_grad_norm 0.5, net_arch
[64, 64] with tanh, no observation or reward normalisation: the entry has no `normalize`).
SB3 runs whole rollouts, so 1e5 requested steps become 25 × 4 × 1024 = 102,400.

Writes one JSON object to --result: train seconds, env steps, the evaluation, versions.
"""

import argparse

from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

from peer_common import StepCounter, Timer, evaluate, set_threads, versions, write_result


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--total-steps", type=int, default=100_000)
    p.add_argument("--eval-episodes", type=int, default=100)
    p.add_argument("--eval-seed", type=int, default=10_000)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--result", required=True)
    args = p.parse_args()
    set_threads(args.threads)

    env = make_vec_env("Pendulum-v1", n_envs=4, seed=args.seed, wrapper_class=StepCounter)
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=1024,
        gae_lambda=0.95,
        gamma=0.9,
        n_epochs=10,
        ent_coef=0.0,
        learning_rate=1e-3,
        clip_range=0.2,
        use_sde=True,
        sde_sample_freq=4,
        seed=args.seed,
        device="cpu",
        verbose=0,
    )
    with Timer() as t:
        model.learn(total_timesteps=args.total_steps)
    result = {
        "train_seconds": t.seconds,
        "env_steps": StepCounter.total[0],
        "agent_steps": int(model.num_timesteps),
        **evaluate(model, args.eval_episodes, args.eval_seed),
        "versions": versions(),
    }
    write_result(args.result, result)


if __name__ == "__main__":
    main()
