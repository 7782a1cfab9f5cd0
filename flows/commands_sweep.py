"""``posekit sweep``: the dropout sweep on an expert's own rollouts, without training."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from pydantic import ValidationError

from posekit.errors import PosekitError
from posekit.flows.commands_common import writable_folder, written_into
from posekit.pipeline.config import SweepConfig
from posekit.validation import format_validation_error


def cmd_sweep(args) -> int:
    """Audit a pose reward without training: the dropout sweep on an expert's own rollouts."""
    from posekit.audit import audit_reward
    from posekit.keypoints import known_envs
    from posekit.sb3zip import load_expert, zip_algo

    for flag, value in (
        ("--episodes", args.episodes),
        ("--seeds", args.seeds),
        ("--reference-length", args.reference_length),
    ):
        if value < 1:
            raise PosekitError(f"{flag} must be >= 1, got {value}")
    if not (args.alpha > 0 and math.isfinite(args.alpha)):
        raise PosekitError(f"--alpha must be a finite number > 0, got {args.alpha}")
    if args.env not in known_envs():
        raise PosekitError(
            f"--env: unknown env {args.env!r}; known envs are {', '.join(known_envs())}"
        )
    try:
        sweep = SweepConfig(rules=args.rules, rates=args.rates, seeds=list(range(args.seeds)))
    except ValidationError as exc:
        names = {"rules": "--rules", "rates": "--rates", "seeds": "--seeds"}
        raise PosekitError(
            format_validation_error(
                exc, "sweep", heading="bad arguments:", model=SweepConfig, names=names
            )
        ) from None
    from posekit.pipeline.stages.reference import FRAMES, KEYPOINTS

    if args.reference:
        folder = Path(args.reference)
        missing = [o.file for o in (KEYPOINTS, FRAMES) if not (folder / o.file).is_file()]
        if missing:
            raise PosekitError(
                f"--reference {args.reference!r} has no {' or '.join(missing)} "
                "(give a posekit reference artifact's folder)"
            )
    reference = _given_reference(args, KEYPOINTS.file, FRAMES.file) if args.reference else None
    vecnormalize = Path(args.vecnormalize) if args.vecnormalize else None
    expert = load_expert(Path(args.expert), args.env, vecnormalize, zip_algo(Path(args.expert)))
    out = Path(args.out)
    writable_folder(out)
    t0 = time.perf_counter()
    reference, table = audit_reward(
        args.env,
        expert,
        reference,
        reference_length=args.reference_length,
        eval_seeds=[10_000 + i for i in range(args.episodes)],
        rules=sweep.rules,
        rates=sweep.rates,
        seeds=sweep.seeds,
        alpha=args.alpha,
    )
    from posekit import report

    with written_into(out) as stage:
        table.to_parquet(stage / "sweep.parquet", index=False)
        table.to_csv(stage / "sweep.csv", index=False)
        reference.keypoint_table().to_parquet(stage / "reference_keypoints.parquet", index=False)
        figure = report.sweep_figure(table, args.env)
        figure.savefig(stage / "sweep.png", dpi=120, bbox_inches="tight")
    summary = table.groupby(["rule", "p"])["spearman"].mean().unstack("p")
    print(f"reference: {reference.length} frames (return {reference.env_return:.1f})")
    if not args.reference and reference.length < args.reference_length:
        why = "the expert fell" if reference.terminated else "its episode ended"
        print(
            f"warning: the reference is shorter than asked: {why} after {reference.length} "
            f"of the {args.reference_length} frames asked, so the sweep scores "
            f"{reference.length} frames",
            file=sys.stderr,
        )
    print(f"Spearman (mean over {len(sweep.seeds)} seeds), rows: rule, columns: p")
    print(summary.round(3).to_string())
    print(
        f"wrote {out / 'sweep.parquet'} and {out / 'sweep.png'} in {time.perf_counter() - t0:.1f} s"
    )
    return 0


def _given_reference(args, keypoints: str, frames: str):
    """The reference of ``--reference FOLDER`` (a reference artifact's two tables), read and
    checked before any work: a file that is not such a table is one line, not a traceback."""
    import pandas as pd
    import pyarrow

    from posekit.reference import Reference
    from posekit.score.tracks import first_line

    folder = Path(args.reference)
    tables = []
    for name in (keypoints, frames):
        try:
            tables.append(pd.read_parquet(folder / name))
        except (OSError, ValueError, pyarrow.ArrowException) as exc:
            raise PosekitError(
                f"--reference {args.reference!r}: {name} is not a table ({first_line(exc)})"
            ) from None
    try:
        return Reference.from_tables(args.env, 0, *tables)
    except (KeyError, ValueError, TypeError, IndexError) as exc:
        raise PosekitError(
            f"--reference {args.reference!r}: its tables are not a reference artifact's "
            f"({type(exc).__name__}: {exc})"
        ) from None
