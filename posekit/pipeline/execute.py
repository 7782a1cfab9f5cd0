"""Computing one node: checked against the code and libraries it was planned with, inside the
key's lease, its inputs verified, its checkpoints cleaned up once it is committed."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from posekit.errors import PosekitError
from posekit.pipeline.codeversion import SCHEME
from posekit.pipeline.params import (
    RunOptions,
    StageParams,
)
from posekit.pipeline.stages import STAGES, ProgressHook, RunContext
from posekit.pipeline.store import CURRENT, ArtifactStore, ArtifactWriter, PlannedId, VerifiedStore


@dataclass(frozen=True)
class NodeSpec:
    """Everything a worker needs to compute one node (a plan node without its upstream graph).

    :param libraries: the library versions its key was made with
    """

    stage: str
    cell: str
    name: str
    key: str
    code_version: str
    params: StageParams
    options: RunOptions
    inputs: dict[str, str]
    libraries: dict[str, str]


def manifest_fields(spec: NodeSpec) -> dict[str, Any]:
    """What a node's manifest records of how it was made (besides its summary and files)."""
    return {
        "cell": spec.cell,
        "name": spec.name,
        "params": spec.params.model_dump(mode="json"),
        "inputs": spec.inputs,
        "code_version": spec.code_version,
        "code_scheme": SCHEME,
        "libraries": spec.libraries,
        "seed": getattr(spec.params, "seed", None),
    }


def _refuse_a_way_out(store: ArtifactStore, folder: Path, name: str) -> None:
    """Raise if a local store's checkpoint folder (or a folder above it) is a symlink that
    leads out of the store: training would write, and clean up, where the link points."""
    if not store._local or not (folder.exists() or folder.is_symlink()):
        return
    root = Path(store.root).resolve()
    if folder.resolve() != root / folder.relative_to(store.root):
        raise PosekitError(
            f"{name}: its checkpoint folder {folder} leads out of the store (a symlink); "
            "remove it to train the node"
        )


def execute(
    spec: NodeSpec,
    store: ArtifactStore,
    on_progress: ProgressHook | None = None,
    *,
    force: bool = True,
    planned_id: PlannedId = CURRENT,
    on_wait: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Compute one node once (:meth:`ArtifactStore.compute_once`); returns its summary.

    With ``force`` (the default: a caller of ``execute`` wants the node computed) an
    artifact that is there is computed again, unless another run commits one other than
    ``planned_id`` (the manifest id seen when planning; by default the one there now)
    while this run waits for the key's lease: that one is reused. The summary is that of
    the committed artifact, whichever run computed it; ``on_wait`` hears of each run
    holding the lease while this one waits.

    :param on_progress: called by training nodes with (steps done, budget, steps/s)

    Refuses to run on a code version or library versions other than the ones the node was
    planned with (a worker on different code would store results under a key that does not
    describe them).
    """
    stage = STAGES[spec.stage]
    here = stage.node_code_version(spec.params)
    if here != spec.code_version:
        raise PosekitError(
            f"{spec.name}: planned with {spec.stage} code {spec.code_version}, but this worker "
            f"runs {here}; run the same posekit version everywhere"
        )
    if stage.library_versions != spec.libraries:
        raise PosekitError(
            f"{spec.name}: planned with {spec.libraries}, but this worker has "
            f"{stage.library_versions}; install the same versions everywhere"
        )

    def compute(out: ArtifactWriter) -> dict[str, Any]:
        # inside the lease: only the run computing the node touches its checkpoints
        folder = store.checkpoint_dir(spec.stage, spec.key)
        _refuse_a_way_out(store, folder, spec.name)
        if folder.is_dir():  # a run killed while saving a checkpoint left a temporary file
            from posekit import checkpoint

            checkpoint.drop_partial(folder)
        inputs = VerifiedStore(store, strict=True)  # every input checked against its sha256
        summary = stage.run(
            spec.params, spec.inputs, inputs, out, RunContext(spec.options, on_progress)
        )
        stage.check_outputs(spec.name, (file.name for file in out.folder.iterdir()))
        return dict(**manifest_fields(spec), summary=summary)

    manifest, computed = store.compute_once(
        spec.stage,
        spec.key,
        compute,
        name=spec.name,
        planned_id=planned_id,
        force=force,
        on_wait=on_wait,
    )
    if computed:  # committed: its checkpoints are of no more use
        shutil.rmtree(store.checkpoint_dir(spec.stage, spec.key), ignore_errors=True)
    return manifest.summary
