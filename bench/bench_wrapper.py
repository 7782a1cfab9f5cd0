"""Cost of the pose-reward wrapper: env steps per second, plain Walker2d-v5 vs wrapped.

Both loops do the same env work, on the same env instance: the plain loop steps the
``gymnasium.make`` env, the wrapped loop steps a :class:`PoseRewardWrapper` around that same
env (``dropout-masked p=0.3``, reference from 1000 steps of small random actions). Both play
the same pre-drawn random actions (a fixed seeded generator) from the same reset seed and reset
on ``terminated or truncated``. The wrapper never changes the observation or the env's
termination, and runs with ``terminate_on_reference_end=False``, so its episodes end exactly
where the plain env's do (checked: both loops must count the same resets).

The two loops alternate in many short rounds (their order flips every round) so machine noise
hits both. Each loop is timed in wall-clock time and in this process's CPU time (which leaves
out the time other processes on a shared machine take from it). Reported per clock: each
variant's rate over all its rounds, and the ratio wrapped/plain as the median over rounds of
each round's paired ratio (robust to bursts of noise), with its quartiles.

Run:  python bench/bench_wrapper.py [--steps 500] [--rounds 60] [--profile] [--verbose]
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
CLOCKS = {"cpu": time.process_time, "wall": time.perf_counter}


def make_reference(length: int = 1000, seed: int = 0):
    """Reference from ``length`` steps of small random actions (shorter if the walker falls)."""
    env = gym.make(ENV_ID)
    actions = np.random.default_rng(seed).uniform(-0.05, 0.05, (length, env.action_space.shape[0]))
    ref = collect_reference(env, ActionReplay(actions), seed=seed, length=length)
    env.close()
    return ref


def run(env: gym.Env, actions: np.ndarray, reset_seed: int) -> tuple[dict[str, float], int]:
    """Step ``env`` through ``actions``; return (seconds per clock, number of resets)."""
    env.reset(seed=reset_seed)
    resets = 0
    wall, cpu = time.perf_counter(), time.process_time()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
            resets += 1
    seconds = {"cpu": time.process_time() - cpu, "wall": time.perf_counter() - wall}
    return seconds, resets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=500, help="env steps per loop and round")
    parser.add_argument("--rounds", type=int, default=60, help="alternating rounds")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--profile", action="store_true", help="cProfile one wrapped loop")
    parser.add_argument("--verbose", action="store_true", help="print every round")
    args = parser.parse_args()

    reference = make_reference()
    plain = gym.make(ENV_ID)
    wrapped = PoseRewardWrapper(
        plain,
        reference,
        corruption=parse(CONDITION),
        seed=args.seed,
        terminate_on_reference_end=False,
    )
    rng = np.random.default_rng(args.seed)
    actions = rng.uniform(-1.0, 1.0, (args.steps, plain.action_space.shape[0]))

    # warm-up (first-call costs, caches)
    run(plain, actions, args.seed)
    run(wrapped, actions, args.seed)

    if args.profile:
        profiler = cProfile.Profile()
        profiler.enable()
        for _ in range(10):
            run(wrapped, actions, args.seed)
        profiler.disable()
        pstats.Stats(profiler).sort_stats("tottime").print_stats(25)
        return

    totals = {(v, c): 0.0 for v in ("plain", "wrapped") for c in CLOCKS}
    ratios: dict[str, list[float]] = {c: [] for c in CLOCKS}
    per_round = []
    resets = 0
    for r in range(args.rounds):
        order = ("plain", "wrapped") if r % 2 == 0 else ("wrapped", "plain")
        this = {}
        for name in order:
            this[name] = run(plain if name == "plain" else wrapped, actions, args.seed)
        (plain_s, plain_resets), (wrapped_s, wrapped_resets) = this["plain"], this["wrapped"]
        if plain_resets != wrapped_resets:
            raise SystemExit(
                f"loops did different env work: resets {plain_resets} vs {wrapped_resets}"
            )
        resets = plain_resets
        per_round.append({"plain": plain_s, "wrapped": wrapped_s})
        for c in CLOCKS:
            totals["plain", c] += plain_s[c]
            totals["wrapped", c] += wrapped_s[c]
            ratios[c].append(plain_s[c] / wrapped_s[c])
        if args.verbose:
            print(
                f"round {r:3d}: wall plain {args.steps / plain_s['wall']:7.0f}/s wrapped "
                f"{args.steps / wrapped_s['wall']:7.0f}/s ratio {ratios['wall'][-1]:.3f}   "
                f"cpu ratio {ratios['cpu'][-1]:.3f}"
            )

    total = args.steps * args.rounds
    print(
        f"env {ENV_ID}, condition {CONDITION!r}, reference T={reference.length}, "
        f"{args.rounds} rounds x {args.steps} steps per variant "
        f"({resets} resets per round)"
    )
    medians = {}
    for c in CLOCKS:
        best = {v: min(t[v][c] for t in per_round) for v in ("plain", "wrapped")}
        q1, med, q3 = statistics.quantiles(ratios[c], n=4)
        medians[c] = med
        plain_rate, wrapped_rate = total / totals["plain", c], total / totals["wrapped", c]
        print(
            f"[{c:4s}] plain {plain_rate:7.0f} steps/s  wrapped {wrapped_rate:7.0f} steps/s  "
            f"ratio wrapped/plain: median {med:.3f} (quartiles {q1:.3f}-{q3:.3f}), "
            f"overall {wrapped_rate / plain_rate:.3f}, fastest rounds "
            f"{best['plain'] / best['wrapped']:.3f}"
        )
    verdict = "met" if medians["cpu"] >= 0.90 else "MISSED"
    print(f"target ratio >= 0.90 (median paired ratio, CPU time): {verdict}")


if __name__ == "__main__":
    main()
