"""Pose-reward overhead in PPO: steps/s of a pose-reward cell against plain SB3 PPO.

Both variants train SB3 PPO with the study's settings (SPEC section 6) on Walker2d-v5, built
as :func:`posekit.training.train_ppo` builds them (one DummyVecEnv in VecMonitor, one torch
thread). The plain variant learns from the env's own reward; the pose-reward variant wraps
the same env in :class:`PoseRewardWrapper` with ``dropout-masked p=0.3`` against a reference
of at most 1000 frames, with ``terminate_on_reference_end=False`` so that both variants reset
only when the env terminates (the reference is collected from small random actions; its
length does not matter here).

This machine's speed drifts by several percent over tens of seconds (it is a shared VM), so
timing one variant's whole run and then the other's measures the drift as much as the
wrapper. Instead, for each seed the two models train side by side in one process: they take
turns, one PPO iteration (``n_steps`` env steps and the update that follows) at a time, with
the order flipped every iteration, and each turn's CPU time is added to its variant. The
ratio for a seed is pose/plain steps per second over all its iterations; the figure to quote
is the median over seeds (the two variants learn different behaviours from the same seed,
which changes how often they reset, so seeds differ in their own right). One untimed
iteration of each model comes first (torch's first updates, env construction).

Run:  python bench/bench_ppo_overhead.py [--steps 8192] [--seeds 8]
Target: ratio >= 0.95.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO

from posekit.config import PPOConfig
from posekit.corruption import parse
from posekit.policy import ActionReplay
from posekit.reference import collect_reference
from posekit.training import make_vec_env
from posekit.wrappers import PoseRewardWrapper

ENV_ID = "Walker2d-v5"
CONDITION = "dropout-masked p=0.3"


class CountResets(gym.Wrapper):
    """Counts the env's resets (the same thin wrapper in both variants)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.resets = 0

    def reset(self, **kwargs):
        self.resets += 1
        return self.env.reset(**kwargs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=8192, help="timed PPO steps per variant and seed")
    ap.add_argument("--seeds", type=int, default=8, help="seeds 0..N-1, one pair of models each")
    args = ap.parse_args()

    torch.set_num_threads(1)
    actions = np.random.default_rng(0).uniform(-0.05, 0.05, (1000, 6))
    reference = collect_reference(gym.make(ENV_ID), ActionReplay(actions), seed=0, length=1000)
    hyper = PPOConfig().sb3_kwargs()
    n_steps = hyper["n_steps"]
    iterations = max(1, args.steps // n_steps)
    builders = {
        "plain": lambda: CountResets(gym.make(ENV_ID)),
        "pose": lambda: PoseRewardWrapper(CountResets(gym.make(ENV_ID)), reference,
                                          parse(CONDITION), seed=0,
                                          terminate_on_reference_end=False),
    }  # fmt: skip
    ratios, rates = [], {name: [] for name in builders}
    for seed in range(args.seeds):
        models = {}
        for name, build in builders.items():
            models[name] = PPO("MlpPolicy", make_vec_env(build, False, False), seed=seed,
                               device="cpu", verbose=0, **hyper)  # fmt: skip
            models[name].learn(n_steps, reset_num_timesteps=False)  # warm-up, not timed
        cpu = dict.fromkeys(builders, 0.0)
        for i in range(iterations):
            for name in list(builders) if i % 2 == 0 else reversed(list(builders)):
                t0 = time.process_time()
                models[name].learn(n_steps, reset_num_timesteps=False)
                cpu[name] += time.process_time() - t0
        steps = iterations * n_steps
        rate = {name: steps / cpu[name] for name in builders}
        resets = {name: _resets(m) for name, m in models.items()}
        ratios.append(rate["pose"] / rate["plain"])
        for name in builders:
            rates[name].append(rate[name])
        print(f"seed {seed}: plain {rate['plain']:6.0f} steps/s, pose {rate['pose']:6.0f} "
              f"steps/s, ratio {ratios[-1]:.3f}  (resets incl. warm-up: plain "
              f"{resets['plain']}, pose {resets['pose']})", flush=True)  # fmt: skip
    median = statistics.median(ratios)
    pooled = statistics.mean(rates["pose"]) / statistics.mean(rates["plain"])
    print(f"env {ENV_ID}, pose condition {CONDITION!r}, reference T={reference.length}, "
          f"{args.seeds} seeds x {iterations} interleaved iterations of {n_steps} steps")
    print(f"[cpu] plain {statistics.mean(rates['plain']):6.0f} steps/s  pose "
          f"{statistics.mean(rates['pose']):6.0f} steps/s  ratio pose/plain: median "
          f"{median:.3f} over seeds (min {min(ratios):.3f}, max {max(ratios):.3f}), "
          f"of the mean rates {pooled:.3f}")  # fmt: skip
    print(f"target ratio >= 0.95 (median over seeds, CPU time): "
          f"{'MET' if median >= 0.95 else 'MISSED'}")


def _resets(model: PPO) -> int:
    env = model.get_env().envs[0]
    while not isinstance(env, CountResets):
        env = env.env
    return env.resets


if __name__ == "__main__":
    main()
