"""Train a small policy for TwipBalance-v0 with stable-baselines3 (PPO) and score it beside the
project's LQR controller on the same seeded episodes.

    .venv/bin/python examples/train_sb3.py                    # 100 000 steps, about 3 minutes
    .venv/bin/python examples/train_sb3.py --timesteps 2048   # the smoke run the tests make

Needs the ``sb3`` extra (stable-baselines3, which brings torch). The score is the mean
episode return over ``--episodes`` evaluation episodes (seeds 1000, 1001, ...); an episode that
stays up for its 5 s scores at most 500.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import gymnasium
import numpy as np

# Importing the package registers the environments.
from twip_fmu.gym.policies import LqrPolicy, run_episode

EVALUATION_SEED = 1000


class _Trained:
    """A trained SB3 model as a policy of ``run_episode``: deterministic actions."""

    def __init__(self, model: object) -> None:
        self.model = model

    def reset(self, obs: np.ndarray) -> None:
        del obs

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        action, _ = self.model.predict(obs, deterministic=True)  # type: ignore[attr-defined]
        return np.asarray(action)


def score(env: gymnasium.Env, policy: object, episodes: int) -> tuple[float, int]:
    """``(mean return, episodes that fell)`` over the evaluation seeds."""
    returns, falls = [], 0
    for i in range(episodes):
        total, _, fell, _ = run_episode(env, policy, seed=EVALUATION_SEED + i)  # type: ignore[arg-type]
        returns.append(total)
        falls += fell
    return float(np.mean(returns)), falls


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--timesteps",
        type=int,
        default=100_000,
        help="environment steps of training (default 100000)",
    )
    parser.add_argument(
        "--episodes", type=int, default=10, help="evaluation episodes per policy (default 10)"
    )
    parser.add_argument("--seed", type=int, default=0, help="training seed (default 0)")
    parser.add_argument("--fmu", type=Path, help="plant FMU (default: the cached native FMU)")
    parser.add_argument("--save", type=Path, help="write the trained model here (.zip)")
    args = parser.parse_args(argv)
    if args.timesteps < 64 or args.episodes < 1:
        parser.error("--timesteps must be >= 64 and --episodes >= 1")
    if args.fmu is not None and not args.fmu.is_file():
        parser.error(f"--fmu {args.fmu}: no such file; give a plant FMU or leave it out")
    import torch
    from stable_baselines3 import PPO

    # One thread: a small MLP gains nothing from more, and the environment needs the core.
    torch.set_num_threads(1)

    kwargs = {} if args.fmu is None else {"fmu": args.fmu}
    env = gymnasium.make("TwipBalance-v0", **kwargs)
    # Small rollouts so that a smoke run of a few thousand steps still makes several updates.
    n_steps = min(1024, max(64, args.timesteps // 4))
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=n_steps,
        batch_size=64,
        seed=args.seed,
        verbose=0,
        device="cpu",
        policy_kwargs={"net_arch": [64, 64]},
    )
    model.learn(total_timesteps=args.timesteps)
    if args.save is not None:
        model.save(args.save)
    trained, trained_falls = score(env, _Trained(model), args.episodes)
    lqr, lqr_falls = score(env, LqrPolicy(env), args.episodes)
    env.close()
    print(f"TwipBalance-v0, {args.episodes} episodes (seeds {EVALUATION_SEED}...), max 500")
    print(f"PPO after {args.timesteps} steps: mean return {trained:.1f}, fell {trained_falls}")
    print(f"LQR baseline:          mean return {lqr:.1f}, fell {lqr_falls}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
