"""Cost of the pose-reward wrapper: env steps per second, plain Walker2d-v5 vs wrapped.

Both loops do the same env work: the same pre-drawn random actions (a fixed seeded
generator), the same reset seeds, reset on ``terminated or truncated``. The wrapper never
changes the observation or the env's termination, and runs with
``terminate_on_reference_end=False`` so its episodes end exactly where the plain env's do.
The two loops alternate in many short rounds (their order flips every round) so machine noise
hits both. Reported: each variant's rate over all its rounds, and the ratio wrapped/plain as
the median over rounds of each round's paired ratio (robust to bursts of noise from other
processes on the machine) next to the ratio of the overall rates.

Run:  python bench/bench_wrapper.py [--steps 2000] [--rounds 30] [--profile]
Target: ratio >= 0.90 (the wrapper costs at most 10%).
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import time

import gymnasium as gym
import numpy as np

from posekit.corruption import parse
from posekit.policy import ActionReplay
from posekit.reference import collect_reference
from posekit.wrappers import PoseRewardWrapper

ENV_ID = "Walker2d-v5"
CONDITION = "dropout-masked p=0.3"


def make_reference(length: int = 1000, seed: int = 0):
    env = gym.make(ENV_ID)
    actions = np.random.default_rng(seed).uniform(-0.05, 0.05, (length, env.action_space.shape[0]))
    ref = collect_reference(env, ActionReplay(actions), seed=seed, length=length)
    env.close()
    return ref


def run(env: gym.Env, actions: np.ndarray, reset_seed: int) -> tuple[float, int]:
    """Step ``env`` through ``actions``; return (seconds, number of resets)."""
    env.reset(seed=reset_seed)
    resets = 0
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
            resets += 1
    return time.perf_counter() - start, resets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="env steps per loop")
    parser.add_argument("--rounds", type=int, default=30, help="alternating rounds")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--profile", action="store_true", help="cProfile one wrapped loop")
    parser.add_argument("--verbose", action="store_true", help="print every round")
    args = parser.parse_args()

    reference = make_reference()
    plain = gym.make(ENV_ID)
    wrapped = PoseRewardWrapper(
        gym.make(ENV_ID), reference, corruption=parse(CONDITION), seed=args.seed,
        terminate_on_reference_end=False,
    )  # fmt: skip
    rng = np.random.default_rng(args.seed)
    actions = rng.uniform(-1.0, 1.0, (args.steps, plain.action_space.shape[0]))

    # warm-up (first-call costs, caches)
    run(plain, actions[:500], args.seed)
    run(wrapped, actions[:500], args.seed)

    if args.profile:
        profiler = cProfile.Profile()
        profiler.enable()
        run(wrapped, actions, args.seed)
        profiler.disable()
        pstats.Stats(profiler).sort_stats("cumulative").print_stats(25)
        return

    times = {"plain": 0.0, "wrapped": 0.0}
    ratios = []
    for r in range(args.rounds):
        order = ("plain", "wrapped") if r % 2 == 0 else ("wrapped", "plain")
        this = {}
        for name in order:
            seconds, resets = run(plain if name == "plain" else wrapped, actions, args.seed)
            this[name] = (seconds, resets)
            times[name] += seconds
        if this["plain"][1] != this["wrapped"][1]:
            raise SystemExit(f"loops did different env work: resets {this}")
        ratios.append(this["plain"][0] / this["wrapped"][0])
        if args.verbose:
            print(
                f"round {r}: plain {args.steps / this['plain'][0]:8.0f} steps/s   "
                f"wrapped {args.steps / this['wrapped'][0]:8.0f} steps/s   "
                f"ratio {ratios[-1]:.3f}   (resets {this['plain'][1]})"
            )
    total = args.steps * args.rounds
    plain_rate, wrapped_rate = total / times["plain"], total / times["wrapped"]
    quartiles = statistics.quantiles(ratios, n=4)
    median = quartiles[1]
    print(f"env {ENV_ID}, condition {CONDITION!r}, {args.rounds} rounds x {args.steps} steps")
    print(f"plain   {plain_rate:8.0f} steps/s")
    print(f"wrapped {wrapped_rate:8.0f} steps/s")
    print(f"ratio wrapped/plain: median of paired rounds {median:.3f} "
          f"(quartiles {quartiles[0]:.3f}-{quartiles[2]:.3f}), of overall rates "
          f"{wrapped_rate / plain_rate:.3f}")
    print(f"target ratio >= 0.90: {'met' if median >= 0.90 else 'MISSED'}")  # fmt: skip

if __name__ == "__main__":
    main()
