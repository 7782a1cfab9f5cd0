"""Pose-reward overhead in PPO: steps/s of a pose-reward cell against plain SB3 PPO.

Both variants train SB3 PPO with the study's settings (SPEC section 6) on Walker2d-v5 through
:func:`posekit.training.train_ppo` (one DummyVecEnv in VecMonitor, one torch thread), for the
same number of steps and seed. The plain variant learns from the env's own reward; the
pose-reward variant wraps the same env in :class:`PoseRewardWrapper` with
``dropout-masked p=0.3`` against a reference of at most 1000 frames, with
``terminate_on_reference_end=False`` so that both variants reset only when the env
terminates (the reference is collected from small random actions; its length does not
matter here). One untimed warm-up run of each comes first. The variants alternate over
rounds (order flipped every round) so machine noise hits both; the ratio is the median over
rounds of pose/plain steps per second (CPU time of this process, which leaves out time
other processes take from it; wall time is printed too).

Run:  python bench/bench_ppo_overhead.py [--steps 8192] [--rounds 5]
Target: ratio >= 0.95.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np

from posekit.config import PPOConfig
from posekit.corruption import parse
from posekit.policy import ActionReplay
from posekit.reference import collect_reference
from posekit.training import train_ppo
from posekit.wrappers import PoseRewardWrapper

ENV_ID = "Walker2d-v5"
CONDITION = "dropout-masked p=0.3"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=8192, help="PPO steps per variant and round")
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()

    actions = np.random.default_rng(0).uniform(-0.05, 0.05, (1000, 6))
    reference = collect_reference(gym.make(ENV_ID), ActionReplay(actions), seed=0, length=1000)
    hyper = PPOConfig().sb3_kwargs()
    variants = {
        "plain": lambda: gym.make(ENV_ID),
        "pose": lambda: PoseRewardWrapper(gym.make(ENV_ID), reference, parse(CONDITION),
                                          seed=0, terminate_on_reference_end=False),
    }  # fmt: skip
    rates: dict[str, list[tuple[float, float]]] = {name: [] for name in variants}
    for name in variants:  # warm-up, not timed: torch's first updates, env construction
        train_ppo(variants[name], 2048, seed=99, hyperparameters=hyper, log_every=10**9,
                  label="warm-up")  # fmt: skip
    for r in range(args.rounds):
        order = list(variants) if r % 2 == 0 else list(reversed(variants))
        for name in order:
            cpu, wall = time.process_time(), time.perf_counter()
            train_ppo(variants[name], args.steps, seed=r, hyperparameters=hyper,
                      log_every=10**9, label=name)  # fmt: skip
            cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
            rates[name].append((args.steps / cpu, args.steps / wall))
            print(f"round {r} {name:5}: {args.steps / cpu:7.0f} steps/s (CPU), "
                  f"{args.steps / wall:7.0f} steps/s (wall)", flush=True)  # fmt: skip
    print(f"env {ENV_ID}, pose condition {CONDITION!r}, reference T={reference.length}, "
          f"{args.rounds} rounds x {args.steps} PPO steps per variant")  # fmt: skip
    for clock, i in (("cpu", 0), ("wall", 1)):
        ratios = [p[i] / q[i] for p, q in zip(rates["pose"], rates["plain"])]
        print(f"[{clock:4}] plain {statistics.mean(x[i] for x in rates['plain']):6.0f} steps/s  "
              f"pose {statistics.mean(x[i] for x in rates['pose']):6.0f} steps/s  "
              f"ratio pose/plain: median {statistics.median(ratios):.3f} "
              f"(rounds {', '.join(f'{x:.3f}' for x in ratios)})")  # fmt: skip
    median = statistics.median(p[0] / q[0] for p, q in zip(rates["pose"], rates["plain"]))
    print(f"target ratio >= 0.95 (median, CPU time): {'MET' if median >= 0.95 else 'MISSED'}")


if __name__ == "__main__":
    main()
