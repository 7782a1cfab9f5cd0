"""Expert and cell cost: PPO training steps/s per env, and what the paper profile costs.

For each env, trains (one process, one torch thread) an expert with the paper profile's
expert settings (Humanoid: SAC with the zoo's Humanoid-v3 settings, timed with every step
learning, as all but its 10,000 warm-up steps do) and a pose-reward cell
(``dropout-masked p=0.3``, the study's PPO settings) for ``--steps`` steps, and prints
steps/s. Then it prices the paper profile: every expert's (the other experts of an env
included) and cell's budget at those rates, as core-hours, and as wall hours on N cores for
N = 1, 2, 8, 32 (assuming the ideal parallel efficiency; bench_parallel.py measures the real
one).

Run:  python bench/bench_training_cost.py [--steps 4096] [--envs Walker2d-v5 Hopper-v5 ...]
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict

import gymnasium as gym
import numpy as np

from posekit.corruption import parse
from posekit.pipeline.loading import load_profile
from posekit.policy import ActionReplay
from posekit.reference import collect_reference
from posekit.training import train_ppo
from posekit.wrappers import PoseRewardWrapper


def sac_rate(make_env, steps: int, hyper: dict) -> float:
    from posekit.offpolicy import train_sac

    t0 = time.perf_counter()
    train_sac(make_env, steps, seed=0, hyperparameters=hyper | {"learning_starts": 0})
    return steps / (time.perf_counter() - t0)


def rate(make_env, steps: int, hyper: dict, normalize: bool = False) -> float:
    t0 = time.perf_counter()
    train_ppo(
        make_env,
        steps,
        seed=0,
        hyperparameters=hyper,
        normalize=normalize,
        log_every=10**9,
        label="bench",
    )
    return steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=4096)
    ap.add_argument("--envs", nargs="+", default=["Walker2d-v5", "Hopper-v5", "Humanoid-v5"])
    args = ap.parse_args()
    cfg = load_profile("paper")
    expert_rate, cell_rate = {}, {}
    for env_id in args.envs:
        ex = cfg.experts[env_id]
        dim = gym.make(env_id).action_space.shape[0]
        actions = np.random.default_rng(0).uniform(-0.05, 0.05, (200, dim))
        ref = collect_reference(gym.make(env_id), ActionReplay(actions), seed=0, length=200)
        if ex.algo == "sac":
            expert_rate[env_id] = sac_rate(
                lambda e=env_id: gym.make(e), min(args.steps, 2000), ex.sac.sb3_kwargs()
            )
        else:
            expert_rate[env_id] = rate(
                lambda e=env_id: gym.make(e), args.steps, ex.ppo.sb3_kwargs(), ex.normalize
            )
        masked = parse("dropout-masked p=0.3")
        cell_rate[env_id] = rate(
            lambda e=env_id, r=ref, c=masked: PoseRewardWrapper(gym.make(e), r, c),
            args.steps,
            cfg.ppo.sb3_kwargs(),
        )
        print(
            f"{env_id:12} expert {expert_rate[env_id]:6.0f} steps/s   "
            f"cell {cell_rate[env_id]:6.0f} steps/s",
            flush=True,
        )

    seconds = defaultdict(float)
    for env_id in args.envs:
        count = 1 + len(cfg.expert_seeds(env_id))
        seconds["experts"] += count * cfg.experts[env_id].budget / expert_rate[env_id]
    for cell in cfg.cells():
        if cell.env in cell_rate:
            seconds["cells"] += cell.budget / cell_rate[cell.env]
    total = sum(seconds.values())
    print(
        f"paper profile ({', '.join(args.envs)}): experts {seconds['experts'] / 3600:.1f} "
        f"core-h, cells {seconds['cells'] / 3600:.1f} core-h, total {total / 3600:.1f} core-h"
    )
    for n in (1, 2, 8, 32):
        print(f"  on {n:2} cores: at least {total / n / 3600:6.1f} h of wall time")


if __name__ == "__main__":
    main()
