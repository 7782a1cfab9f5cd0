"""Worker-pool shutdown: how long a flow waits for its process pool to close after PPO ran.

Two flows, one after the other, each open the study's process-pool task runner
(:class:`posekit.flows.resources.DagProcessPoolTaskRunner`, ``--workers`` workers), run on every
worker a task that trains a small SB3 PPO model on Hopper-v5 (``--steps`` steps; it fills the worker
with torch, SB3, MuJoCo and Prefect objects, as a study's cells do), and then time only the
runner's exit (the pool's shutdown, which waits for every worker process to end):

- ``default``: workers started with the study's initialiser
  (``posekit.flows.resources._init_worker``: one torch thread, and the heap frozen at exit so
  the interpreter's last collections skip it);
- ``plain exit``: the same with an initialiser that only sets one torch thread, so workers end
  with the interpreter's ordinary shutdown.

It prints both exit times and their ratio. Each flow starts a temporary Prefect server unless
``PREFECT_API_URL`` is set.

Run:  python bench/bench_pool_exit.py [--workers 2] [--steps 2048]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")

from prefect import flow, task  # noqa: E402

from posekit.flows.resources import DagProcessPoolTaskRunner, _init_worker  # noqa: E402


def _one_torch_thread() -> None:
    import torch

    torch.set_num_threads(1)


@task
def train_small(steps: int, seed: int) -> int:
    import gymnasium as gym
    from stable_baselines3 import PPO

    model = PPO(
        "MlpPolicy",
        gym.make("Hopper-v5"),
        n_steps=512,
        batch_size=64,
        seed=seed,
        device="cpu",
        verbose=0,
    )
    model.learn(steps)
    return model.num_timesteps


@flow(name="bench-pool-exit")
def timed_exit(initializer_name: str, workers: int, steps: int) -> float:
    initializer = {"default": _init_worker, "plain exit": _one_torch_thread}[initializer_name]
    runner = DagProcessPoolTaskRunner(max_workers=workers, initializer=initializer)
    runner.__enter__()
    try:
        futures = [runner.submit(train_small, {"steps": steps, "seed": i}) for i in range(workers)]
        assert all(f.result() >= steps for f in futures)
    finally:
        t0 = time.perf_counter()
        runner.__exit__(None, None, None)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--steps", type=int, default=2048)
    args = ap.parse_args()
    seconds = {
        name: timed_exit(name, args.workers, args.steps) for name in ("default", "plain exit")
    }
    for name, s in seconds.items():
        print(f"{name:10}: the pool of {args.workers} workers closed in {s:.2f} s")
    print(f"ratio default / plain exit: {seconds['default'] / seconds['plain exit']:.3f}")


if __name__ == "__main__":
    main()
