"""A contact sheet of an expert's reference: every Nth frame of its stored states, rendered
with posekit's tracking camera, each frame labelled with its index and the root's height.

Run:  MUJOCO_GL=egl python docs/results/paper/reference_frames.py STORE ENV [--every 15]
          [--out sheet.png]

Reads the store's reference artifact of ENV (there must be one), renders frames 0, N, 2N, ...
and the last, five to a row, and prints per frame the root's height (``qpos[2]``) and forward
speed (``qvel[0]``): what a reader checks before explaining why a reference is short.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from posekit.render import render_states
from posekit.pipeline.stages import load_reference
from posekit.pipeline.store import ArtifactStore


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("store", help="the study's artifact store")
    ap.add_argument("env", help="e.g. Humanoid-v5")
    ap.add_argument("--every", type=int, default=15, help="frames between two shown")
    ap.add_argument("--size", type=int, default=320, help="pixels per frame")
    ap.add_argument("--out", type=Path, default=Path("reference_frames.png"))
    args = ap.parse_args()
    store = ArtifactStore(args.store)
    keys = [
        k
        for k in store.keys("reference")
        if store.manifest("reference", k).params["env"] == args.env
    ]
    if len(keys) != 1:
        raise SystemExit(f"{len(keys)} references of {args.env} in {args.store}: {keys}")
    ref = load_reference(store, keys[0])
    shown = sorted({*range(0, ref.length, args.every), ref.length - 1})
    images = list(
        render_states(args.env, ref.qpos[shown], ref.qvel[shown], width=args.size, height=args.size)
    )
    print(
        f"reference {keys[0]} of {args.env}: {ref.length} frames, env return {ref.env_return:.1f}"
    )
    for t, image in zip(shown, images, strict=True):
        z, v = ref.qpos[t, 2], ref.qvel[t, 0]
        print(f"frame {t:4d}: root height {z:.2f} m, forward speed {v:+.2f} m/s")
        ImageDraw.Draw(pil := Image.fromarray(image)).text((6, 6), f"t={t} z={z:.2f}", fill="white")
        image[:] = np.asarray(pil)
    blank = np.zeros_like(images[0])
    images += [blank] * (-len(images) % 5)
    rows = [np.concatenate(images[i : i + 5], axis=1) for i in range(0, len(images), 5)]
    Image.fromarray(np.concatenate(rows, axis=0)).save(args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
