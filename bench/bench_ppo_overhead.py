"""Pose-reward overhead in PPO: steps/s of a pose-reward cell against plain SB3 PPO.

Every variant trains SB3 PPO with the study's settings (docs/method.md) on Walker2d-v5, built
as :func:`posekit.training.train_ppo` builds it (one DummyVecEnv in VecMonitor, one torch
thread):

- ``plain``: the env's own reward;
- ``pose``: the env in :class:`PoseRewardWrapper`, ``dropout-masked p=0.3`` against a
  reference of at most 1000 frames (collected from small random actions), with
  ``terminate_on_reference_end=False`` so that every variant resets only when the env
  terminates;
- ``wrapper``: the same wrapper computing the same pose reward, but PPO is handed the env's
  own reward (``info["env_reward"]``): it learns from the same reward as ``plain``, so it
  separates the wrapper's own work from what learning from the pose reward changes;
- ``plain-again``: a second plain model, the control. Its ratio to ``plain`` is this
  measurement's own noise.

This machine's speed drifts by several percent over tens of seconds (a shared VM), so timing
one variant's whole run and then another's measures the drift as much as the wrapper.
Instead, for each seed the models train side by side in one process, taking turns one PPO
iteration (``n_steps`` env steps and the update after them) at a time, the order rotating
every iteration; each turn's CPU time is added to its variant. The models share torch's
random stream, so even the two plain models sample different actions and learn different
behaviours, which changes how often they reset: seeds differ in their own right, which is
why the figures are medians over seeds. One untimed iteration of each model comes first.

Run:  python bench/bench_ppo_overhead.py [--steps 8192] [--seeds 8]
Target: pose/plain ratio >= 0.95.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO

from posekit.corruption import parse
from posekit.pipeline.config import PPOConfig
from posekit.policy import ActionReplay
from posekit.reference import collect_reference
from posekit.training import make_vec_env
from posekit.wrappers import PoseRewardWrapper

ENV_ID = "Walker2d-v5"
CONDITION = "dropout-masked p=0.3"


class EnvRewardBack(gym.Wrapper):
    """Hands PPO the env's own reward that the pose-reward wrapper kept in ``info``."""

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)
        return obs, info["env_reward"], terminated, truncated, info


class CountResets(gym.Wrapper):
    """Counts the env's resets (the same thin wrapper in every variant)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.resets = 0

    def reset(self, **kwargs):
        self.resets += 1
        return self.env.reset(**kwargs)


def resets(model: PPO) -> int:
    env = model.get_env().envs[0]
    while not isinstance(env, CountResets):
        env = env.env
    return env.resets


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=8192, help="timed PPO steps per variant and seed")
    ap.add_argument("--seeds", type=int, default=8, help="seeds 0..N-1, one set of models each")
    args = ap.parse_args()

    torch.set_num_threads(1)
    actions = np.random.default_rng(0).uniform(-0.05, 0.05, (1000, 6))
    reference = collect_reference(gym.make(ENV_ID), ActionReplay(actions), seed=0, length=1000)
    hyper = PPOConfig().sb3_kwargs()
    n_steps = hyper["n_steps"]
    iterations = max(1, args.steps // n_steps)

    def pose_env() -> gym.Env:
        return PoseRewardWrapper(
            CountResets(gym.make(ENV_ID)),
            reference,
            parse(CONDITION),
            seed=0,
            terminate_on_reference_end=False,
        )

    builders = {
        "plain": lambda: CountResets(gym.make(ENV_ID)),
        "pose": pose_env,
        "wrapper": lambda: EnvRewardBack(pose_env()),
        "plain-again": lambda: CountResets(gym.make(ENV_ID)),
    }
    names = list(builders)
    ratios: dict[str, list[float]] = {name: [] for name in names[1:]}
    rates: dict[str, list[float]] = {name: [] for name in names}
    for seed in range(args.seeds):
        models = {}
        for name, build in builders.items():
            models[name] = PPO(
                "MlpPolicy",
                make_vec_env(build, False, False),
                seed=seed,
                device="cpu",
                verbose=0,
                **hyper,
            )
            models[name].learn(n_steps, reset_num_timesteps=False)  # warm-up, not timed
        cpu = dict.fromkeys(names, 0.0)
        for i in range(iterations):
            for name in names[i % len(names) :] + names[: i % len(names)]:
                t0 = time.process_time()
                models[name].learn(n_steps, reset_num_timesteps=False)
                cpu[name] += time.process_time() - t0
        rate = {name: iterations * n_steps / cpu[name] for name in names}
        for name in names:
            rates[name].append(rate[name])
        for name in ratios:
            ratios[name].append(rate[name] / rate["plain"])
        print(
            f"seed {seed}: "
            + ", ".join(
                f"{name} {rate[name]:.0f} steps/s ({resets(models[name])} resets)" for name in names
            )
            + "; /plain: "
            + ", ".join(f"{name} {ratios[name][-1]:.3f}" for name in ratios),
            flush=True,
        )
    print(
        f"env {ENV_ID}, pose condition {CONDITION!r}, reference T={reference.length}, "
        f"{args.seeds} seeds x {iterations} interleaved iterations of {n_steps} steps (CPU time)"
    )
    print("mean steps/s: " + ", ".join(f"{n} {statistics.mean(rates[n]):.0f}" for n in names))
    for name, label in (
        ("pose", "pose-reward cell"),
        ("wrapper", "wrapper's work only (env reward learned)"),
        ("plain-again", "control: a second plain model"),
    ):
        r = ratios[name]
        print(
            f"{label:42} / plain: median {statistics.median(r):.3f} over seeds "
            f"(min {min(r):.3f}, max {max(r):.3f})"
        )
    median = statistics.median(ratios["pose"])
    print(f"target pose/plain >= 0.95 (median over seeds): {'MET' if median >= 0.95 else 'MISSED'}")


if __name__ == "__main__":
    main()
