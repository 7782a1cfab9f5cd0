"""Peak memory of one SAC checkpoint (capture and save, then load and restore) over the bytes
of its filled replay buffer, on Hopper-v5 with a buffer of --filled transitions: the rise of
the process's peak resident memory (Linux ``VmHWM``, reset before each step through
``/proc/self/clear_refs``) above its resident memory before the step.

Run:  python bench/bench_checkpoint_memory.py [--filled 200000]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC

from posekit import checkpoint, offpolicy


def _kib(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise RuntimeError(f"no {field} in /proc/self/status")


def _rise(step) -> tuple[object, int]:
    """``step()``'s result and how far it raised the peak resident memory, in bytes."""
    Path("/proc/self/clear_refs").write_text("5")  # the peak starts again from now
    before = _kib("VmRSS")
    result = step()
    return result, (_kib("VmHWM") - before) * 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--filled", type=int, default=200_000, help="transitions in the buffer")
    args = parser.parse_args()
    torch.set_num_threads(1)
    model = SAC("MlpPolicy", gym.make("Hopper-v5"), buffer_size=args.filled, device="cpu")
    model.learn(200)  # sets up the loop state a checkpoint holds
    buffer = model.replay_buffer
    rng = np.random.default_rng(0)
    for name in offpolicy.BUFFER_ARRAYS:
        array = getattr(buffer, name)
        array[...] = rng.standard_normal(array.shape)
    buffer.pos, buffer.full = 0, True
    held = sum(getattr(buffer, name).nbytes for name in offpolicy.BUFFER_ARRAYS)
    with tempfile.TemporaryDirectory() as folder:
        t0 = time.perf_counter()
        path, peak = _rise(
            lambda: checkpoint.save(Path(folder), 1, {"model": offpolicy.model_state(model)})
        )
        seconds = time.perf_counter() - t0
        size = path.stat().st_size
        _, load_peak = _rise(
            lambda: offpolicy.set_model_state(model, checkpoint.load(path)["model"])
        )
    print(f"buffer {held / 1e6:.0f} MB filled; checkpoint {size / 1e6:.0f} MB in {seconds:.1f} s")
    print(f"save: peak memory +{peak / 1e6:.0f} MB = {peak / held:.2f} x the buffer")
    print(f"load: peak memory +{load_peak / 1e6:.0f} MB = {load_peak / held:.2f} x the buffer")


if __name__ == "__main__":
    main()
