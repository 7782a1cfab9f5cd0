"""A node's condition bound to its inputs (the detector families to the env's detect node)."""

from __future__ import annotations

from typing import Any

from posekit.condition import Condition
from posekit.errors import PosekitError
from posekit.keypoints import keypoint_spec
from posekit.phase import PhaseWindow
from posekit.pipeline.config import PhaseConfig
from posekit.pipeline.stages.base import Inputs
from posekit.pipeline.store import ArtifactStore


def _phase(config: PhaseConfig | None) -> PhaseWindow | None:
    return None if config is None else PhaseWindow(config.window, config.max_lag)


#: the stage of each input role whose name is not its stage's
INPUT_STAGES = {"detector": "detect"}


def _bound_condition(
    condition: Condition,
    inputs: Inputs,
    store: ArtifactStore,
    env_id: str,
    camera_hz: float | None,
) -> tuple[Condition, dict[str, Any]]:
    """``condition`` with every part bound to the node's inputs (the detector families to the
    env's detect node), called once per simulator step or, with ``camera_hz``, per camera
    frame, and what the node's summary says of the binding; unchanged (and nothing said)
    when no part binds to anything."""
    from posekit.corruption.base import BindContext, bind, binds_to
    from posekit.framerate import step_seconds

    roles = binds_to(condition.corruption)
    if not roles:
        return condition, {}
    missing = [role for role in roles if inputs.get(role) is None]
    if missing:
        raise PosekitError(
            f"condition {condition.text()!r} needs the detect node of {env_id} as its "
            f"{missing[0]!r} input (a study with a detector: section gives it)"
        )
    dt = step_seconds(env_id)
    call_seconds = dt if camera_hz is None else max(dt, 1.0 / camera_hz)

    def read_table(role: str, name: str) -> Any:
        return store.read_table(INPUT_STAGES.get(role, role), inputs[role], name)

    context = BindContext(keypoint_spec(env_id), call_seconds, read_table)
    corruption, said = bind(condition.corruption, context)
    return Condition(corruption, condition.channel), said
