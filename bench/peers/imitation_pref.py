"""Peer 2: imitation's preference comparisons on Pendulum-v1, as its tutorial sets it up.

Follows imitation's tutorial "Learning a Reward Function using Preference Comparisons"
(docs/tutorials/5_train_preference_comparisons.ipynb) line for line: `make_vec_env` (8 envs),
`BasicRewardNet` with a `RunningNorm` input layer, `RandomFragmenter`, `SyntheticGatherer`
(its defaults: Boltzmann-rational with temperature 1, sampled), `PreferenceModel`,
`BasicRewardTrainer` (cross-entropy, 3 epochs), the tutorial's tuned PPO (FeedForward32Policy
with normalised features, n_steps 2048/8, batch 64, ent_coef 0.01, lr 2e-3, clip 0.1,
λ 0.95, γ 0.97, 10 epochs), `AgentTrainer` with exploration_frac 0.05, and
`PreferenceComparisons` with transition_oversampling 1, initial_comparison_frac 0.1,
initial_epoch_multiplier 4, the hyperbolic query schedule, and num_iterations 60 (the
tutorial's "Set to 60 for better performance"). Changed for the benchmark: fragment_length
(the tutorial's 100 → --fragment-len, 25 here), total_comparisons (200 → 1000), total_timesteps
(5,000 → the shared budget of agent steps, see below) and the seeds.

What is evaluated is the policy trained during preference comparisons (the tutorial's
`agent`), as for ours; the tutorial's optional second step, training a fresh PPO on the
final reward model, is not run (it would add env steps outside the shared budget).

Writes one JSON object to --result: train seconds, env steps (every step of every env copy,
including the extra transitions imitation samples for fragments), agent steps, the evaluation.
"""

import argparse

import numpy as np
from imitation.algorithms import preference_comparisons
from imitation.policies.base import FeedForward32Policy, NormalizeFeaturesExtractor
from imitation.rewards.reward_nets import BasicRewardNet
from imitation.util.networks import RunningNorm
from imitation.util.util import make_vec_env
from stable_baselines3 import PPO

from peer_common import StepCounter, Timer, evaluate, set_threads, versions, write_result


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--total-steps", type=int, default=249_856, help="agent steps")
    p.add_argument("--comparisons", type=int, default=1000)
    p.add_argument("--fragment-len", type=int, default=25)
    p.add_argument("--iterations", type=int, default=60)
    p.add_argument("--eval-episodes", type=int, default=100)
    p.add_argument("--eval-seed", type=int, default=10_000)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--result", required=True)
    args = p.parse_args()
    set_threads(args.threads)

    rng = np.random.default_rng(args.seed)
    venv = make_vec_env("Pendulum-v1", rng=rng, post_wrappers=[lambda env, _i: StepCounter(env)])
    reward_net = BasicRewardNet(
        venv.observation_space, venv.action_space, normalize_input_layer=RunningNorm
    )
    fragmenter = preference_comparisons.RandomFragmenter(warning_threshold=0, rng=rng)
    gatherer = preference_comparisons.SyntheticGatherer(rng=rng)
    preference_model = preference_comparisons.PreferenceModel(reward_net)
    reward_trainer = preference_comparisons.BasicRewardTrainer(
        preference_model=preference_model,
        loss=preference_comparisons.CrossEntropyRewardLoss(),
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
    trajectory_generator = preference_comparisons.AgentTrainer(
        algorithm=agent,
        reward_fn=reward_net,
        venv=venv,
        exploration_frac=0.05,
        rng=rng,
    )
    pref_comparisons = preference_comparisons.PreferenceComparisons(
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
    # train() runs num_iterations + 1 rounds (the initial comparisons get their own round, and
    # every round trains the agent for total_timesteps // num_iterations steps), and SB3 rounds
    # each round up to whole rollouts of 8 × 256 steps. So ask for per_round × num_iterations
    # with per_round a multiple of 2048: the agent then takes exactly --total-steps steps when
    # it is a multiple of 2048 × (iterations + 1), e.g. 249,856 = 61 × 4096.
    per_round = args.total_steps // (args.iterations + 1)
    with Timer() as t:
        stats = pref_comparisons.train(
            total_timesteps=per_round * args.iterations, total_comparisons=args.comparisons
        )
    result = {
        "train_seconds": t.seconds,
        "env_steps": StepCounter.total[0],
        "agent_steps": int(agent.num_timesteps),
        "comparisons": len(pref_comparisons.dataset),
        "reward_accuracy": float(stats["reward_accuracy"]),
        **evaluate(agent, args.eval_episodes, args.eval_seed),
        "versions": versions(),
    }
    write_result(args.result, result)


if __name__ == "__main__":
    main()
