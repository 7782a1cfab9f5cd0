"""The ``posekit`` command line.

    posekit run [CONFIG | --profile NAME] [--store URL] [--workers N]
                [--runner process|thread|dask|ray] [--address ADDR] [--tensorboard DIR]
    posekit report [CONFIG | --profile NAME] [--store URL] --out DIR [--only ...] [--rebuild [KEY]]
    posekit plan [CONFIG | --profile NAME] [--store URL] [--json] [--verify]
    posekit status [CONFIG | --profile NAME] [--store URL] [--json]
    posekit config [--profile NAME]
    posekit show KEY | ls | verify [--against URL] | gc [CONFIG...] [--dry-run]
    posekit ui [--stop]
    posekit sweep --env ENV --expert ZIP [...]      (a dropout sweep without training)
    posekit score TRACK REFERENCE [...]             (score a recorded keypoint track)
    posekit score TRACK --reference-artifact KEY [--store URL] [...]

Every command takes ``--help``; the README's table says what each does.

A study command given neither CONFIG nor --profile works on the ``smoke`` profile, and says so.

Every command validates its input before doing any work; a bad input prints what is wrong
(the field's path, the value, what is allowed) and exits with status 2, without a traceback.

This module holds the parser and :func:`main`; the commands are in
:mod:`~posekit.flows.commands_study` (run, plan, status, config, ui),
:mod:`~posekit.flows.commands_report`, :mod:`~posekit.flows.commands_store` (show, ls, verify,
gc), :mod:`~posekit.flows.commands_sweep` and :mod:`~posekit.flows.commands_score`, and what
they share in :mod:`~posekit.flows.commands_common`.
"""

from __future__ import annotations

import argparse
import atexit
import gc
import os
import sys
from typing import Any

from pydantic import ValidationError

from posekit.corruption import RULES
from posekit.errors import PosekitError
from posekit.flows.commands_common import DEFAULT_PROFILE as DEFAULT_PROFILE
from posekit.flows.commands_common import DEFAULT_STORE
from posekit.flows.commands_report import NEWEST, cmd_report
from posekit.flows.commands_score import cmd_score
from posekit.flows.commands_store import cmd_gc, cmd_ls, cmd_show, cmd_verify
from posekit.flows.commands_study import cmd_config, cmd_plan, cmd_run, cmd_status, cmd_ui
from posekit.flows.commands_sweep import cmd_sweep
from posekit.pipeline.config import SweepConfig
from posekit.pipeline.loading import profile_names
from posekit.validation import format_validation_error

#: what ``--store`` says in every command's help
STORE_HELP = "artifact store: a folder or an fsspec URL (default %(default)s, or $POSEKIT_STORE)"


def _command(
    sub: argparse._SubParsersAction[_Parser], name: str, func, more: str = ""
) -> argparse.ArgumentParser:
    """The subcommand ``name`` that runs ``func``: its help is ``func``'s docstring, its
    description the docstring followed by ``more``."""
    p = sub.add_parser(name, help=func.__doc__, description=(func.__doc__ or "") + more)
    p.set_defaults(func=func, parser=p)
    return p


def store_url(text: str) -> str:
    """A ``--store`` or ``--against`` value: a folder or an fsspec URL, never empty (an empty
    path would be the working folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("is empty: give a folder or a URL")
    return text


def folder(text: str) -> str:
    """An output folder (``--out``, ``--tensorboard``), never empty (the working folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("is empty: give a folder")
    return text


class _Once(argparse.Action):
    """An option that may be given once: a second value is an error, not a silent override
    (``--profile smoke --profile paper`` would otherwise run the paper study)."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        given = f"_{self.dest}_given"
        if getattr(namespace, given, False):
            parser.error(f"argument {option_string}: given twice; give it once")
        setattr(namespace, given, True)
        setattr(namespace, self.dest, values)


class _Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose options that take a value take it once (:class:`_Once`),
    unless they say another action (``append``, ``store_true``); its subcommands' parsers
    are of this class too."""

    def add_argument(self, *args: Any, **kwargs: Any) -> argparse.Action:
        if args and args[0].startswith("-") and kwargs.get("action") is None:
            kwargs["action"] = _Once
        return super().add_argument(*args, **kwargs)


def _store_arg(p: argparse.ArgumentParser) -> None:
    """The ``--store`` option of a command that reads or writes a study's store."""
    p.add_argument("--store", default=DEFAULT_STORE, type=store_url, help=STORE_HELP)


def _study_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "config",
        nargs="?",
        help=f"a study YAML file (see `posekit config`); with neither it nor --profile, the "
        f"{DEFAULT_PROFILE!r} profile",
    )
    p.add_argument("--profile", help=f"a packaged profile: {', '.join(profile_names())}")
    _store_arg(p)


def _sweep_rules() -> list[str]:
    """The dropout rules a sweep can take: those of the registered dropout families."""
    from posekit.corruption import known_names

    return [n.removeprefix("dropout-") for n in known_names() if n.startswith("dropout-")]


def _version() -> str:
    """The installed posekit's version (its package metadata)."""
    from importlib import metadata

    try:
        return metadata.version("posekit")
    except metadata.PackageNotFoundError:
        return "(not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="posekit",
        description="Measure how pose-estimation errors corrupt dense imitation rewards, and "
        "what PPO learns from them. A study is a Prefect DAG of cached, content-addressed "
        "stages; reruns recompute only what changed.",
    )
    parser.add_argument("--version", action="version", version=f"posekit {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = _command(sub, "run", cmd_run)
    _study_args(p)
    p.add_argument("--workers", type=int, help="worker processes (default: one per core)")
    p.add_argument(
        "--runner",
        default="process",
        choices=["process", "thread", "dask", "ray"],
        help="task runner: local worker processes (default), threads, a Dask "
        "cluster (prefect-dask) or a Ray cluster (prefect-ray)",
    )
    p.add_argument(
        "--address",
        metavar="ADDR",
        help="the cluster to run on with --runner dask (a scheduler, e.g. "
        "tcp://10.0.0.5:8786) or ray (e.g. ray://10.0.0.5:10001); a local cluster "
        "of --workers processes if not given",
    )
    p.add_argument(
        "--tensorboard",
        metavar="DIR",
        type=folder,
        help="also write SB3's TensorBoard logs to DIR, one run per training node "
        "named after its cell (needs tensorboard; not part of any key)",
    )

    p = _command(sub, "status", cmd_status)
    _study_args(p)
    p.add_argument("--json", action="store_true", help="machine-readable output")

    p = _command(sub, "plan", cmd_plan)
    _study_args(p)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument(
        "--verify",
        action="store_true",
        help="also check cached artifacts' sha256 (a damaged one will run)",
    )

    p = _command(sub, "report", cmd_report)
    _study_args(p)
    p.add_argument("--out", required=True, type=folder, help="folder to copy the report files to")
    p.add_argument(
        "--only", nargs="+", metavar="EXT", help="only files ending so, e.g. --only .md .png .csv"
    )
    p.add_argument(
        "--rebuild",
        nargs="?",
        const=NEWEST,
        metavar="KEY",
        help="build the report with this posekit's report code from the inputs that report "
        "node KEY (a key prefix; default: the study's newest report in the store that "
        "matches) read, for a store an older posekit wrote; its input roles, budgets, "
        "reference length and episode counts must be this config's. Put the config before "
        "it, or write --rebuild=KEY",
    )

    p = _command(sub, "config", cmd_config)
    p.add_argument(
        "--profile",
        default=DEFAULT_PROFILE,
        help=f"one of {', '.join(profile_names())} (default: %(default)s)",
    )

    _store_arg(_command(sub, "ls", cmd_ls))

    p = _command(sub, "verify", cmd_verify)
    _store_arg(p)
    p.add_argument(
        "--against",
        metavar="URL",
        type=store_url,
        help="another store (folder or fsspec URL) whose copies of the same keys "
        "must hold the same content",
    )

    p = _command(sub, "show", cmd_show)
    p.add_argument("key", help="an artifact key (or a unique prefix)")
    _store_arg(p)
    p.add_argument("--json", action="store_true", help="print the manifest alone, as JSON")

    p = _command(sub, "gc", cmd_gc)
    p.add_argument("configs", nargs="*", help="study YAML files whose artifacts are kept")
    p.add_argument("--profile", action="append", default=[], help="a profile to keep")
    _store_arg(p)
    p.add_argument("--dry-run", action="store_true", help="list, remove nothing")

    p = _command(
        sub,
        "sweep",
        cmd_sweep,
        " Writes sweep.parquet/.csv (one row per rule x rate x seed) and sweep.png.",
    )
    p.add_argument("--env", required=True, help="gymnasium id, e.g. Walker2d-v5")
    p.add_argument("--expert", required=True, help="an SB3 PPO or SAC zip (posekit's or your own)")
    p.add_argument("--vecnormalize", help="the expert's VecNormalize statistics (.pkl)")
    p.add_argument(
        "--reference",
        help="a folder with keypoints.parquet and frames.parquet "
        "(a posekit reference artifact); default: collect one from the expert",
    )
    p.add_argument(
        "--reference-length",
        type=int,
        default=1000,
        help="frames of the reference collected from the expert, >= 1 "
        "(default %(default)s; fewer if the expert falls, with a warning)",
    )
    p.add_argument(
        "--episodes",
        type=int,
        default=5,
        help="deterministic expert episodes, >= 1 (default %(default)s)",
    )
    sweep_defaults = SweepConfig()
    sweep_rules = _sweep_rules()
    p.add_argument(
        "--rules",
        nargs="+",
        default=list(sweep_defaults.rules),
        choices=sweep_rules,
        metavar="RULE",
        help=f"dropout rules, of {', '.join(sweep_rules)} "
        f"(default: {' '.join(sweep_defaults.rules)})",
    )
    p.add_argument(
        "--rates",
        nargs="+",
        type=float,
        default=list(sweep_defaults.rates),
        metavar="P",
        help="dropout rates, each in [0, 1] "
        f"(default: {' '.join(f'{r:g}' for r in sweep_defaults.rates)})",
    )
    p.add_argument(
        "--seeds", type=int, default=5, help="corruption seeds 0..N-1, N >= 1 (default %(default)s)"
    )
    p.add_argument(
        "--alpha",
        type=float,
        default=5.0,
        help="reward sharpness in exp(-alpha * error), > 0 (default %(default)s)",
    )
    p.add_argument(
        "--out", default="sweep-out", type=folder, help="output folder (default %(default)s)"
    )

    p = _command(
        sub,
        "score",
        cmd_score,
        " Tracks are CSV or Parquet (columns frame, keypoint, x, y, or x, z as posekit stores"
        " keypoints, and optionally confidence) or COCO-style keypoint JSON (per frame,"
        " keypoints: [x, y, c, ...]; c = 0 is absent). The reference is a file or, with"
        " --reference-artifact KEY, a study's reference artifact in --store (its"
        " keypoints.parquet, checked against its manifest's sha256)."
        " A track keypoint is missing where its row is absent or its confidence is below"
        " --min-confidence; frame-number gaps are frames with every keypoint missing. The"
        " reference must hold every keypoint in every frame. Under --rule masked a frame with"
        " no visible keypoint is not scored: NaN error and reward, left out of the means."
        " Coordinates are used as given (pixels or metres, the same in both files): --root"
        " and --scale optionally normalise them. Writes per_frame.csv/.parquet,"
        " per_keypoint.csv/.parquet and score.png to --out; a malformed file exits with"
        " status 2, naming its rows and columns.",
    )
    p.add_argument("track", help="the recorded track: .csv, .parquet or COCO-style .json")
    p.add_argument(
        "reference",
        nargs="?",
        help="the reference track, in any of the same formats (or give --reference-artifact)",
    )
    p.add_argument(
        "--reference-artifact",
        metavar="KEY",
        help="instead of REFERENCE: a study's reference artifact, by its key or a unique "
        "prefix (`posekit ls` lists them), read from --store",
    )
    p.add_argument(
        "--store",
        type=store_url,
        help="with --reference-artifact: the "
        + STORE_HELP.replace("%(default)s", DEFAULT_STORE.replace("%", "%%")),
    )
    p.add_argument(
        "--map",
        action="append",
        default=[],
        metavar="TRACK_NAME=REFERENCE_NAME",
        help="rename a track keypoint to the reference's name (repeat it; TRACK_NAME= drops "
        "one); names not mapped keep theirs, and the two keypoint sets must then be equal",
    )
    p.add_argument(
        "--config",
        metavar="FILE",
        help="a YAML or JSON file with any of: map (track name: reference name), names, "
        "reference_names, body_set; the options given here take precedence",
    )
    p.add_argument(
        "--names",
        metavar="A,B,C",
        help="the track's keypoint names, for COCO JSON (default: its categories[0].keypoints)",
    )
    p.add_argument(
        "--reference-names",
        metavar="A,B,C",
        help="the reference's keypoint names, for COCO JSON (default: its categories[0].keypoints)",
    )
    p.add_argument(
        "--body-set",
        metavar="ENV",
        help="require every reference keypoint name to be one of an env's keypoint bodies, "
        "e.g. Humanoid-v5 (a subset is fine), and order the tables as that env's bodies",
    )
    p.add_argument(
        "--rule",
        default="masked",
        choices=RULES,
        help="missing keypoints: zero puts them at (0, 0), hold keeps the last value seen (the "
        "first seen before it is seen), masked leaves them out of a weighted mean over the "
        "visible ones (default %(default)s)",
    )
    p.add_argument(
        "--min-confidence",
        type=float,
        default=0.0,
        metavar="C",
        help="a keypoint whose confidence is below C is missing, >= 0 (default %(default)s: "
        "only absent keypoints are missing)",
    )
    p.add_argument(
        "--confidence-weighting",
        action="store_true",
        help="weight each keypoint by the track's confidence (the weighted-mean form; a "
        "zeroed keypoint weighs 1, a held one its held confidence)",
    )
    p.add_argument(
        "--phase-window",
        type=int,
        metavar="W",
        help="phase-aligned indexing: each frame is scored against the best-matching "
        "reference frame in [j, j + W] after the last matched j, W >= 0 (default: fixed "
        "indexing, track frame t against reference frame min(t, T-1))",
    )
    p.add_argument(
        "--max-lag",
        type=int,
        metavar="L",
        help="with --phase-window, keep the index within L frames of the frame count",
    )
    p.add_argument(
        "--alpha",
        type=float,
        default=5.0,
        help="reward sharpness in exp(-alpha * error), > 0, in 1/units² (default %(default)s)",
    )
    p.add_argument(
        "--root",
        metavar="NAME",
        help="optional: subtract this (reference-named) keypoint from every keypoint, per frame "
        "(a frame whose root is missing has every keypoint missing)",
    )
    p.add_argument(
        "--scale",
        metavar="A,B",
        help="optional: divide each track by its own median length of segment A-B "
        "(reference names), for bodies or cameras of different sizes",
    )
    p.add_argument(
        "--out", default="score-out", type=folder, help="output folder (default %(default)s)"
    )

    p = _command(sub, "ui", cmd_ui)
    p.add_argument(
        "--stop", action="store_true", help="stop the server; returns once it has exited"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    # Freeze the heap at exit so the interpreter's last full collections skip it (Prefect's
    # and pydantic's objects: about 0.8 s of every `posekit run` here, docs/performance.md);
    # every exit handler still runs and the operating system frees the memory.
    atexit.register(gc.freeze)
    args, unknown = build_parser().parse_known_args(argv)
    if unknown:  # said by the command's own parser, with its usage (exits 2)
        args.parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    try:
        return args.func(args)
    except PosekitError as exc:
        print(f"posekit {args.command}: {exc}", file=sys.stderr)
        return 2
    except ValidationError as exc:
        message = format_validation_error(exc, "arguments", heading="invalid arguments:")
        print(f"posekit {args.command}: {message}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `posekit plan | head`: the reader left; not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
