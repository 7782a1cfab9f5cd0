"""Audit a pose reward before training: the dropout sweep on an expert's own rollouts.

``posekit sweep`` runs this: given an env and an expert (posekit's or a user's SB3 zip, with
optional VecNormalize statistics), it collects a reference from the expert (or takes one
given), rolls the expert out deterministically, and reports how well dropout-corrupted pose
rewards rank the expert's states like the clean reward. No PPO training: seconds to a minute.
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import pandas as pd

from posekit.alignment import SWEEP_RATES, SWEEP_RULES, dropout_sweep
from posekit.policy import Policy
from posekit.reference import Reference, collect_reference
from posekit.rollout import rollout

__all__ = ["audit_reward"]


def audit_reward(
    env_id: str,
    expert: Policy,
    reference: Reference | None = None,
    *,
    reference_seed: int = 0,
    reference_length: int = 1000,
    eval_seeds: Sequence[int] = (10_000, 10_001, 10_002, 10_003, 10_004),
    rules: Sequence[str] = SWEEP_RULES,
    rates: Sequence[float] = SWEEP_RATES,
    seeds: Sequence[int] = (0, 1, 2, 3, 4),
    alpha: float = 5.0,
) -> tuple[Reference, pd.DataFrame]:
    """The reference used and the sweep table (one row per rule x rate x seed)."""
    if reference is None:
        reference = collect_reference(gym.make(env_id), expert, reference_seed, reference_length)
    played = rollout(lambda: gym.make(env_id), expert, reference, list(eval_seeds))
    return reference, dropout_sweep(played, reference, rules, rates, seeds, alpha)
