"""A study's report built by this posekit's report code from the inputs an older report read.

A report node's key covers its inputs' keys, and theirs the code version of every stage
above them, so a posekit whose code-version scheme changed (README changelog, "key scheme
3") finds none of an older store's nodes: `posekit report` has nothing to copy, and
`posekit run` would recompute the whole study. But the report reads its inputs by role
only (:func:`posekit.report.data.load_study`), so this posekit's report code can read the
very artifacts an older report node of the same study read, named in that node's manifest.
Nothing is recomputed, re-keyed or written to the store; the inputs stay what their own code
made, and the rebuilt report's opening notice says so and names the report it was built from.

Example:
    >>> source = Manifest("report", "9541da6f", {"cell": "s", "inputs": {"expert/E": "ab"}})
    >>> source_inputs({"expert/E"}, "s", source)
    {'expert/E': 'ab'}
"""

from __future__ import annotations

from collections.abc import Iterable

from posekit.errors import PosekitError
from posekit.params import ReportParams
from posekit.store import ArtifactStore, Manifest

__all__ = ["newest_report", "source_inputs", "rebuilt_params", "rebuild_notice"]


def newest_report(store: ArtifactStore, study: str) -> Manifest:
    """The most recently created report node of ``study`` in ``store``."""
    found = [
        m
        for m in (store.manifest("report", key) for key in store.keys("report"))
        if m is not None and m.data.get("cell") == study
    ]
    if not found:
        raise PosekitError(f"{store.url} has no report of study {study!r} to rebuild from")
    return max(found, key=lambda m: str(m.data.get("created", "")))


def source_inputs(roles: Iterable[str], study: str, source: Manifest) -> dict[str, str]:
    """The keys ``source`` (a report node's manifest) read, one per role of ``roles``.

    :raises PosekitError: ``source`` is not a report of ``study``, or its roles are not
        exactly ``roles`` (a different grid, envs or clips: another study's report)
    """
    if source.stage != "report":
        raise PosekitError(f"{source.stage}/{source.key} is not a report node")
    if source.data.get("cell") != study:
        raise PosekitError(
            f"report {source.key} is of study {source.data.get('cell')!r}, not {study!r}"
        )
    wanted, recorded = set(roles), set(source.inputs)
    if wanted != recorded:
        lacking, extra = sorted(wanted - recorded), sorted(recorded - wanted)
        raise PosekitError(
            f"report {source.key} did not read the inputs this config's report reads: "
            f"{len(lacking)} missing ({', '.join(lacking[:3]) or 'none'}"
            f"{', ...' if len(lacking) > 3 else ''}), {len(extra)} more "
            f"({', '.join(extra[:3]) or 'none'}{', ...' if len(extra) > 3 else ''})"
        )
    return {role: source.inputs[role] for role in sorted(wanted)}


def rebuilt_params(params: ReportParams, command: str) -> ReportParams:
    """``params`` with the command that rebuilds the report, for its header."""
    return params.model_copy(update={"command": command})


def rebuild_notice(params: ReportParams, source: Manifest) -> str:
    """The notice a rebuilt report opens with: what it was built from, and by which code.

    The header's code and library versions are this posekit's (the report code that ran);
    the inputs' own are in their manifests and in the source report's.
    """
    created = source.data.get("created", "an unknown time")
    return (
        f"This report was rebuilt by posekit {params.posekit_version or '(unknown version)'} "
        f"from the artifacts that report node {source.key} (created {created}, code-version "
        f"scheme {source.data.get('code_scheme', 'unknown')}) read: its tables and figures "
        "are this version's report code, its inputs were computed by the code their own "
        "manifests name (the code and library versions in the header are this version's, "
        f"not the inputs'; `posekit show {source.key}` lists the source report's)."
    )
