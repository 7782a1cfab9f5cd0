"""Sweep throughput: the dropout sweep on >= 5,000 recorded Walker2d-v5 states vs the rollout
that records them.

`posekit sweep` rolls an expert out (5 deterministic episodes by default, up to 1000 steps
each, so at most 5,000 states) and then scores the dropout sweep, 3 rules x 5 rates x 5
corruption seeds = 75 alignments, on those fixed states: rewards only, no env steps. This
measures both parts on the same states.

States: :func:`posekit.rollout.rollout` of Walker2d-v5 with ``terminate_on_reference_end=False``
against a 1000-frame reference (:func:`posekit.reference.collect_reference`). By default the
env is made with ``terminate_when_unhealthy=False``, so each episode runs to the env's
1000-step time limit like an expert that never falls (a random policy falls in ~100 steps):
``--episodes`` 5 gives 5 x 1000 = 5,000 states, the largest `posekit sweep` input of the
default shape. ``--fall-ends-episode`` keeps the default env instead (episodes end when the
walker falls) and adds seeds until ``--min-states`` are recorded: many short episodes, which
costs the sweep more per state (its corruption is started per episode). The policy is
:class:`ActionReplay` of seeded uniform random actions (``--action-scale``), or an SB3 zip
(``--expert``, e.g. an expert's ``model.zip`` from a store), whose network makes each
rollout step slower; the reference is recorded from the same kind of policy.

Timed in wall-clock and this process's CPU time: the rollout (once; rerun with more seeds
only in ``--fall-ends-episode`` mode if too few states, and then only the final rollout
counts), and the sweep ``--repeats`` times (the median counts; the first call is shown too).
``--profile`` runs one more sweep under cProfile and prints the top functions.

Run:  python bench/bench_sweep.py [--episodes 5] [--min-states 5000] [--repeats 3]
      [--fall-ends-episode] [--expert model.zip] [--profile]
Target: the sweep (median wall time) under 1 s on >= 5,000 states; the rollout should
dominate `posekit sweep` (ratio rollout / sweep > 1).
"""

from __future__ import annotations

import argparse
import cProfile
import math
import pstats
import statistics
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from posekit.alignment import SWEEP_RATES, SWEEP_RULES, dropout_sweep
from posekit.policy import ActionReplay
from posekit.reference import collect_reference
from posekit.rollout import rollout

ENV_ID = "Walker2d-v5"
TARGET_S = 1.0
SWEEP_SEEDS = (0, 1, 2, 3, 4)


def timed(fn, *args, **kwargs):
    """(result, wall seconds, CPU seconds of this process)."""
    wall, cpu = time.perf_counter(), time.process_time()
    result = fn(*args, **kwargs)
    return result, time.perf_counter() - wall, time.process_time() - cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5, help="rollout episodes (seeds)")
    parser.add_argument("--min-states", type=int, default=5000, help="states to record at least")
    parser.add_argument("--length", type=int, default=1000, help="reference frames")
    parser.add_argument("--repeats", type=int, default=3, help="timed sweeps")
    parser.add_argument(
        "--fall-ends-episode",
        action="store_true",
        help="default env (episodes end on a fall); more seeds as needed",
    )
    parser.add_argument(
        "--action-scale",
        type=float,
        default=0.3,
        help="random actions uniform in [-s, s] (ActionReplay policy)",
    )
    parser.add_argument("--expert", type=Path, help="an SB3 PPO zip to roll out instead")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--profile", action="store_true", help="cProfile one more sweep")
    args = parser.parse_args()

    env_kwargs = {} if args.fall_ends_episode else {"terminate_when_unhealthy": False}

    def make_env() -> gym.Env:
        return gym.make(ENV_ID, **env_kwargs)

    probe = make_env()
    action_dim = probe.action_space.shape[0]
    probe.close()
    rng = np.random.default_rng(args.seed)

    def make_policy(steps: int):
        if args.expert is not None:
            from posekit.sb3zip import load_expert

            return load_expert(args.expert, ENV_ID)
        return ActionReplay(rng.uniform(-args.action_scale, args.action_scale, (steps, action_dim)))

    ref_policy = make_policy(args.length)  # the reference comes from the same kind of policy
    reference = collect_reference(make_env(), ref_policy, seed=args.seed, length=args.length)

    episodes, attempts = args.episodes, 0
    while True:
        attempts += 1
        seeds = [10_000 + i for i in range(episodes)]
        policy = make_policy(episodes * 1000)
        played, t_roll, c_roll = timed(
            rollout, make_env, policy, reference, seeds, terminate_on_reference_end=False
        )
        states = len(played.step)
        if states >= args.min_states:
            break
        if not args.fall_ends_episode:
            raise SystemExit(
                f"{episodes} episodes recorded {states} states < --min-states "
                f"{args.min_states}; give more --episodes"
            )
        episodes = math.ceil(episodes * args.min_states / states * 1.1)
    lengths = np.diff(np.searchsorted(played.episode, np.arange(played.num_episodes + 1)))

    rules, rates = SWEEP_RULES, SWEEP_RATES
    t_sweep, c_sweep = [], []
    for _ in range(args.repeats):
        table, wall, cpu = timed(dropout_sweep, played, reference, rules, rates, SWEEP_SEEDS)
        t_sweep.append(wall)
        c_sweep.append(cpu)
    expected_rows = len(rules) * len(rates) * len(SWEEP_SEEDS)
    if len(table) != expected_rows or not (table["n_steps"] == states).all():
        raise SystemExit(f"sweep table has {len(table)} rows, expected {expected_rows}")

    policy_name = (
        f"SB3 expert {args.expert}"
        if args.expert
        else (f"ActionReplay(uniform +-{args.action_scale})")
    )
    env_name = ENV_ID + ("" if args.fall_ends_episode else " (terminate_when_unhealthy=False)")
    print(f"env {env_name}, policy {policy_name}, reference {reference.length} frames")
    print(
        f"rollout: {states} states in {played.num_episodes} episodes (length min "
        f"{lengths.min()}, median {int(np.median(lengths))}, max {lengths.max()})"
        + (f", after {attempts} attempts" if attempts > 1 else "")
    )
    print(
        f"rollout time:  wall {t_roll:7.3f} s  cpu {c_roll:7.3f} s  "
        f"({states / t_roll:,.0f} states/s wall)"
    )
    sweep_wall, sweep_cpu = statistics.median(t_sweep), statistics.median(c_sweep)
    print(
        f"sweep time:    wall {sweep_wall:7.3f} s  cpu {sweep_cpu:7.3f} s  (median of "
        f"{args.repeats}; first wall {t_sweep[0]:.3f} s; all wall "
        f"{', '.join(f'{t:.3f}' for t in t_sweep)}) for {len(table)} alignments "
        f"({len(rules)} rules x {len(rates)} rates x {len(SWEEP_SEEDS)} seeds), "
        f"{sweep_wall / len(table) * 1e3:.1f} ms each"
    )
    ratio = t_roll / sweep_wall
    share = t_roll / (t_roll + sweep_wall)
    print(
        f"ratio rollout / sweep: wall {ratio:.2f}, cpu {c_roll / sweep_cpu:.2f}; the rollout "
        f"is {share:.0%} of rollout + sweep -> "
        f"{'the rollout dominates' if ratio > 1 else 'the SWEEP dominates'}"
    )

    if args.profile:
        profiler = cProfile.Profile()
        profiler.enable()
        dropout_sweep(played, reference, rules, rates, SWEEP_SEEDS)
        profiler.disable()
        stats = pstats.Stats(profiler)
        print("\n--- cProfile of one sweep, by cumulative time ---")
        stats.sort_stats("cumulative").print_stats(25)
        print("--- by own (total) time ---")
        stats.sort_stats("tottime").print_stats(20)

    verdict = "MET" if sweep_wall < TARGET_S else "MISSED"
    hint = "" if verdict == "MET" or args.profile else " (rerun with --profile to see why)"
    print(
        f"target sweep under {TARGET_S:.0f} s on {states} states "
        f"(median wall {sweep_wall:.3f} s): {verdict}{hint}"
    )


if __name__ == "__main__":
    main()
