"""Humanoid-v5 expert candidates: env steps/s of each SB3 learner on this CPU, one torch thread.

Trains each candidate (RL Baselines3 Zoo's Humanoid settings) for ``--warmup`` steps of its
own warm-up (``learning_starts``, for an off-policy learner: no gradient step yet) and then
``--steps`` steps of real training, and prints the learning-phase rate and what the zoo's
budget would cost at it: PPO with the paper profile's expert settings (the zoo's Humanoid-v4
entry, 1e7 steps), SAC (zoo Humanoid-v3: SB3 defaults, 2e6 steps), TD3 (zoo MuJoCo defaults,
2e6 steps) and, where sb3-contrib is installed, TQC (2e6 steps).

Run:  python bench/bench_humanoid_learners.py [--steps 2000] [--learners ppo sac td3 tqc]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import torch

#: (budget the zoo trains for, constructor kwargs) per learner
ZOO = {
    "sac": (2_000_000, {"learning_starts": 10_000}),
    "td3": (2_000_000, {"learning_starts": 10_000, "noise_std": 0.1}),
    "tqc": (2_000_000, {"learning_starts": 10_000, "top_quantiles_to_drop_per_net": 2}),
}


def offpolicy_rate(name: str, warmup: int, steps: int) -> float:
    import stable_baselines3 as sb3
    from stable_baselines3.common.noise import NormalActionNoise

    env = gym.make("Humanoid-v5")
    _, kwargs = ZOO[name]
    kwargs = dict(kwargs, learning_starts=warmup)
    if name == "tqc":
        from sb3_contrib import TQC

        cls = TQC
    else:
        cls = {"sac": sb3.SAC, "td3": sb3.TD3}[name]
    if "noise_std" in kwargs:
        dim = env.action_space.shape[0]
        kwargs["action_noise"] = NormalActionNoise(
            np.zeros(dim), kwargs.pop("noise_std") * np.ones(dim)
        )
    model = cls("MlpPolicy", env, seed=0, device="cpu", **kwargs)
    model.learn(warmup)
    t0 = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - t0)


def ppo_rate(steps: int) -> float:
    from posekit.pipeline.loading import load_profile
    from posekit.training import train_ppo

    ex = load_profile("paper").experts["Humanoid-v5"]
    assert ex.ppo is not None
    t0 = time.perf_counter()
    train_ppo(
        lambda: gym.make("Humanoid-v5"),
        steps,
        seed=0,
        hyperparameters=ex.ppo.sb3_kwargs(),
        normalize=ex.normalize,
        norm_reward=ex.norm_reward,
        log_every=10**9,
        label="bench",
    )
    return steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000, help="learning steps timed per learner")
    ap.add_argument("--warmup", type=int, default=1000, help="off-policy learning_starts")
    ap.add_argument("--learners", nargs="+", default=["ppo", "sac", "td3", "tqc"])
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(f"torch threads {torch.get_num_threads()}; Humanoid-v5; {args.steps} timed steps")
    for name in args.learners:
        if name == "ppo":
            rate, budget = ppo_rate(max(args.steps, 4096)), 10_000_000
        else:
            try:
                rate = offpolicy_rate(name, args.warmup, args.steps)
            except ImportError as e:
                print(f"{name}: not installed ({e})")
                continue
            budget = ZOO[name][0]
        hours = budget / rate / 3600
        print(f"{name}: {rate:.1f} steps/s; the zoo's {budget:,} steps: {hours:.1f} core-hours")


if __name__ == "__main__":
    main()
