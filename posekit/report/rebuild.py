"""A study's report built by this posekit's report code from the inputs an older report read.

A report node's key covers its inputs' keys, and theirs the code version of every stage
above them, so a posekit whose code-version scheme changed (CHANGELOG.md, the key
schemes) finds none of an older store's nodes: `posekit report` has nothing to copy, and
`posekit run` would recompute the whole study. But the report reads its inputs by role
only (:func:`posekit.report.data.load_study`), so this posekit's report code can read the
very artifacts an older report node of the same study read, named in that node's manifest.
Nothing is recomputed, re-keyed or written to the store; the inputs stay what their own code
made, and the rebuilt report's opening notice says so and names the report it was built from.

A source must be a report of the same grid: the same input roles and the same budgets,
reference length and episode counts (:data:`GRID`), since the report's tables and prose state
them from the current config; and every artifact it read must have been made with the
parameters this config's node of the same role has (:func:`input_differences`: a sweep at
other rates, a reward with another alpha), since the report would otherwise label another
config's numbers as this one's. :func:`newest_report` takes the newest report of the study
that passes, and lists the others' reasons when none does.

Example:
    >>> params = ReportParams(study="s", experts=[], cells=[], reference_length=9,
    ...                       eval_episodes=2)
    >>> source = Manifest("report", "9541da6f", {"cell": "s", "inputs": {},
    ...                   "params": params.model_dump(mode="json") | {"eval_episodes": 5}})
    >>> try:
    ...     source_inputs(params, source)
    ... except PosekitError as refused:
    ...     print(refused)
    report 9541da6f was made for another grid: eval_episodes 5 there, 2 here
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pydantic import BaseModel

from posekit.errors import PosekitError
from posekit.pipeline.params import ReportParams
from posekit.pipeline.plan import is_key_text
from posekit.pipeline.store import ArtifactStore, Manifest

__all__ = [
    "GRID",
    "newest_report",
    "source_inputs",
    "check_inputs",
    "input_differences",
    "rebuilt_params",
    "rebuild_notice",
]

#: the report parameters that describe what its inputs are (not how it is drawn, nor its
#: provenance): a source report's must equal the current config's. A field an older
#: posekit did not record is not compared; ``clips`` and ``detectors`` default to none.
GRID = ("experts", "cells", "reference_length", "eval_episodes", "clips", "detectors")
_DEFAULTS: dict[str, Any] = {"clips": [], "detectors": []}


def newest_report(
    store: ArtifactStore, params: ReportParams, planned: Mapping[str, BaseModel] | None = None
) -> Manifest:
    """The most recently created report node in ``store`` that :func:`source_inputs` accepts
    for ``params`` (and, with ``planned``, whose inputs :func:`input_differences` accepts).

    :raises PosekitError: the store has no report of the study, or none of its reports
        matches (each one's reason is listed, newest first)
    """
    readable = [k for k in store.keys("report") if store.manifest_problem("report", k) is None]
    found = [
        m
        for m in (store.manifest("report", key) for key in readable)
        if m is not None and m.data.get("cell") == params.study
    ]
    if not found:
        raise PosekitError(f"{store.url} has no report of study {params.study!r} to rebuild from")
    found.sort(key=lambda m: (str(m.data.get("created", "")), m.key), reverse=True)
    reasons = []
    for manifest in found:
        try:
            inputs = source_inputs(params, manifest)
            if planned is not None:
                check_inputs(store, manifest, inputs, planned)
        except PosekitError as refused:
            reasons.append(f"  {manifest.data.get('created', '?')}: {refused}")
            continue
        return manifest
    raise PosekitError(
        f"none of the {len(found)} reports of study {params.study!r} in {store.url} read what "
        "this config's report reads:\n" + "\n".join(reasons)
    )


def source_inputs(params: ReportParams, source: Manifest) -> dict[str, str]:
    """The keys ``source`` (a report node's manifest) read, one per input role of ``params``.

    :raises PosekitError: ``source`` is not a report of ``params.study``, its roles are not
        exactly ``params``' (a different grid, envs or clips: another study's report), or its
        :data:`GRID` parameters differ (the same cells with other budgets, say)
    """
    study = params.study
    if source.stage != "report":
        raise PosekitError(f"{source.stage}/{source.key} is not a report node")
    _well_formed(source)
    if source.data.get("cell") != study:
        raise PosekitError(
            f"report {source.key} is of study {source.data.get('cell')!r}, not {study!r}"
        )
    wanted, recorded = params.input_roles(), set(source.inputs)
    if wanted != recorded:
        lacking, extra = sorted(wanted - recorded), sorted(recorded - wanted)
        raise PosekitError(
            f"report {source.key} did not read the inputs this config's report reads: "
            f"{len(lacking)} missing ({', '.join(lacking[:3]) or 'none'}"
            f"{', ...' if len(lacking) > 3 else ''}), {len(extra)} more "
            f"({', '.join(extra[:3]) or 'none'}{', ...' if len(extra) > 3 else ''})"
        )
    differences = _grid_differences(params, source.params)
    if differences:
        raise PosekitError(
            f"report {source.key} was made for another grid: {'; '.join(differences[:3])}"
            f"{'; ...' if len(differences) > 3 else ''}"
        )
    return {role: source.inputs[role] for role in sorted(wanted)}


def _well_formed(source: Manifest) -> None:
    """Refuse a report manifest whose params or inputs are not mappings, or whose inputs name
    anything but artifact keys (hexadecimal digits: no path can hide in one)."""
    params, inputs = source.data.get("params", {}), source.data.get("inputs", {})
    if not isinstance(params, dict) or not isinstance(inputs, dict):
        raise PosekitError(
            f"report {source.key}: its manifest's params and inputs are not both mappings"
        )
    for role, key in sorted(inputs.items()):
        if not is_key_text(key):
            raise PosekitError(
                f"report {source.key}: its input {role!r} names {key!r}, which is not an "
                "artifact key"
            )


def check_inputs(
    store: ArtifactStore,
    source: Manifest,
    inputs: Mapping[str, str],
    planned: Mapping[str, BaseModel],
) -> None:
    """Refuse ``source`` if an artifact it read was made with other parameters than
    ``planned`` (this config's input nodes' parameters, by role) name.

    :raises PosekitError: the differences, the first three by role
    """
    differences = input_differences(store, inputs, planned)
    if differences:
        raise PosekitError(
            f"report {source.key} read artifacts made with other parameters than this "
            f"config's: {'; '.join(differences[:3])}"
            f"{f'; and {len(differences) - 3} more' if len(differences) > 3 else ''}"
        )


def input_differences(
    store: ArtifactStore, inputs: Mapping[str, str], planned: Mapping[str, BaseModel]
) -> list[str]:
    """What differs between the parameters each artifact of ``inputs`` (key by role) was
    made with, as its manifest records them, and those of this config's node of that role
    (``planned``): ``"role: field X there, Y here"``. The recorded parameters are read
    through this posekit's parameter model where they validate, so an older form of the same
    value is not a difference. A field that one side does not have (an older posekit did not
    record it) is not compared; a role ``planned`` lacks is left to :func:`source_inputs`.
    """
    out = []
    for role, key in sorted(inputs.items()):
        if role not in planned:
            continue
        manifest = store.manifest(role.split("/", 1)[0], key)
        if manifest is None:
            out.append(f"{role}: no artifact {key} in the store")
            continue
        here = planned[role].model_dump(mode="json")
        recorded = manifest.params if isinstance(manifest.params, dict) else {}
        try:  # an older posekit's form of a value (a condition as text), read as this one's
            read = type(planned[role]).model_validate(recorded).model_dump(mode="json")
            there = {name: read[name] for name in recorded if name in read}
        except (ValueError, TypeError):  # pydantic's ValidationError is a ValueError
            there = recorded
        out += [
            f"{role}: {name} {there[name]} there, {here[name]} here"
            for name in sorted(here.keys() & there.keys())
            if there[name] != here[name]
        ]
    return out


def _grid_differences(params: ReportParams, recorded: dict[str, Any]) -> list[str]:
    """What differs between ``params`` and a source report's recorded params, per field of
    :data:`GRID` (an entry of a list by its label or env)."""
    current = params.model_dump(mode="json")
    out = []
    for field in GRID:
        if field not in recorded and field not in _DEFAULTS:
            continue
        there, here = (
            recorded.get(field, _DEFAULTS.get(field)),
            current.get(field, _DEFAULTS.get(field)),
        )
        if field in _DEFAULTS:  # lists of labels or envs: their order draws nothing
            there, here = sorted(there or []), sorted(here or [])
        if there == here:
            continue
        if field in ("experts", "cells") and isinstance(there, list):
            name = "env" if field == "experts" else "label"
            old = {e.get(name): e for e in there}
            for entry in here or []:
                before = old.get(entry[name], {})
                changed = [
                    f"{k} {before.get(k)} there, {v} here"
                    for k, v in entry.items()
                    if k in before and before[k] != v
                ]
                out += [f"{entry[name]}: {c}" for c in changed]
        else:
            out.append(f"{field} {there} there, {here} here")
    return out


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
