"""How experts and cells learn: the learners' settings (PPO, SAC), how a training run's
model is chosen as the expert, and the expert's config. Each is a field of the study config
(:class:`posekit.pipeline.config.StudyConfig`).

Example:
    >>> PPOConfig().n_steps, SACConfig().learning_starts, ExpertConfig().algo
    (1024, 10000, 'ppo')
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import Field, field_validator, model_validator

from posekit.errors import PosekitError
from posekit.pipeline.fields import _Model
from posekit.validation import MAX_LAYERS, MAX_WIDTH

__all__ = ["PPOConfig", "SACConfig", "ExpertSelection", "ExpertConfig"]


class PPOConfig(_Model):
    """SB3 PPO settings (the method's defaults, docs/method.md)."""

    n_steps: int = Field(1024, gt=0)
    batch_size: int = Field(64, gt=0)
    n_epochs: int = Field(10, gt=0)
    learning_rate: float = Field(3e-4, gt=0)
    gamma: float = Field(0.99, gt=0, le=1)
    gae_lambda: float = Field(0.95, ge=0, le=1)
    clip_range: float = Field(0.2, gt=0)
    ent_coef: float = Field(0.0, ge=0)
    vf_coef: float = Field(0.5, ge=0)
    max_grad_norm: float = Field(0.5, gt=0)
    policy_kwargs: dict[str, Any] = Field(
        default_factory=dict,
        description="net_arch, log_std_init, ortho_init, activation_fn (relu | tanh)",
    )

    def sb3_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``stable_baselines3.PPO``."""
        kwargs = self.model_dump()
        policy_kwargs = dict(kwargs.pop("policy_kwargs"))
        if "activation_fn" in policy_kwargs:
            import torch.nn as nn

            policy_kwargs["activation_fn"] = {"relu": nn.ReLU, "tanh": nn.Tanh}[
                policy_kwargs["activation_fn"]
            ]
        if policy_kwargs:
            kwargs["policy_kwargs"] = policy_kwargs
        return kwargs

    @field_validator("policy_kwargs")
    @classmethod
    def _known_policy_kwargs(cls, value: dict[str, Any]) -> dict[str, Any]:
        allowed = {"net_arch", "log_std_init", "ortho_init", "activation_fn"}
        unknown = set(value) - allowed
        if unknown:
            raise ValueError(f"unknown policy_kwargs {sorted(unknown)}; allowed {sorted(allowed)}")
        if value.get("activation_fn", "relu") not in ("relu", "tanh"):
            raise ValueError("activation_fn must be 'relu' or 'tanh'")
        return value


class SACConfig(_Model):
    """SB3 SAC settings: SB3's defaults, but for ``learning_starts`` (RL Baselines3 Zoo's
    MuJoCo entries, Humanoid's among them, warm up for 10,000 random steps)."""

    learning_rate: float = Field(3e-4, gt=0)
    buffer_size: int = Field(1_000_000, gt=0, le=10_000_000, description="replay buffer steps")
    learning_starts: int = Field(10_000, ge=0, description="random steps before learning")
    batch_size: int = Field(256, gt=0)
    tau: float = Field(0.005, gt=0, le=1)
    gamma: float = Field(0.99, gt=0, le=1)
    train_freq: int = Field(1, gt=0, description="env steps between updates")
    gradient_steps: int = Field(1, gt=0, description="gradient steps per update")
    net_arch: list[int] = Field(
        default_factory=lambda: [256, 256], description="hidden layers of actor and critics"
    )

    @field_validator("net_arch")
    @classmethod
    def _net_arch(cls, value: list[int]) -> list[int]:
        if not value or any(not 0 < n <= MAX_WIDTH for n in value) or len(value) > MAX_LAYERS:
            raise ValueError(f"net_arch must be 1 to {MAX_LAYERS} layers of 1 to {MAX_WIDTH} units")
        return value

    def sb3_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``stable_baselines3.SAC``."""
        kwargs = self.model_dump()
        kwargs["policy_kwargs"] = {"net_arch": kwargs.pop("net_arch")}
        return kwargs


class ExpertSelection(_Model):
    """Which of a training run's models becomes the expert (RL Baselines3 Zoo's practice).

    The final model of a single run is a lottery: the reference of one checkpoint may be far
    shorter or longer than the next one's (docs/method.md, "Expert selection"). So the run
    is evaluated ``evaluations`` times at even intervals (and once at its end), one
    deterministic episode per seed, capped at the reference length, and the model with the
    highest mean env return is kept (ties keep the earlier).
    """

    evaluations: int = Field(
        20,
        ge=0,
        description="evaluations over the budget (0: final model); at most one per PPO "
        "rollout, so a budget of fewer rollouts gets fewer",
    )
    seeds: list[int] = Field(
        default_factory=lambda: [20_000 + i for i in range(5)],
        min_length=1,
        description="reset seeds of the evaluation episodes; not the reference's",
    )


class ExpertConfig(_Model):
    """A default-reward expert: trained with PPO (the method's recipe) or SAC, or loaded from
    a user's SB3 PPO zip."""

    budget: int = Field(1_000_000, gt=0, description="training env steps (ignored with path)")
    seed: int = Field(0, ge=0)
    algo: Literal["ppo", "sac"] = Field("ppo", description="the learner: ppo or sac")
    ppo: PPOConfig = Field(default_factory=PPOConfig, description="used with algo: ppo")
    sac: SACConfig = Field(default_factory=SACConfig, description="used with algo: sac")
    normalize: bool = Field(False, description="VecNormalize observation normalisation")
    norm_reward: bool = Field(False, description="also normalise rewards under VecNormalize")
    selection: ExpertSelection = Field(default_factory=ExpertSelection)
    deviation: str = Field(
        "", description="why this expert departs from the method's recipe (shown in Table 1)"
    )
    path: Path | None = Field(None, description="a user's SB3 PPO zip; replaces training")
    vecnormalize: Path | None = Field(None, description="VecNormalize statistics for path")

    @model_validator(mode="after")
    def _files_exist(self) -> ExpertConfig:
        if self.vecnormalize is not None and self.path is None:
            raise ValueError("vecnormalize is given without an expert path")
        for name in ("path", "vecnormalize"):
            file = getattr(self, name)
            if file is not None and not Path(file).is_file():
                raise ValueError(f"{name} {str(file)!r} is not a file")
        if self.path is not None:
            from posekit.sb3zip import check_sb3_zip

            try:
                check_sb3_zip(self.path)
            except PosekitError as exc:
                raise ValueError(str(exc)) from None
        return self
