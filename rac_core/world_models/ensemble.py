"""The ``ensemble`` world-model kind: several world models predict every candidate, the cost is their mean.

Two trainings of the same recipe that differ only in their seed predict alike on average and still
disagree on which candidate pushes the object best, so which of them plans better is a matter of
luck. An ensemble plans with the mean cost over its members: a candidate has to look good to every
model. With two seeds of the demo's RA model it pushed 26/40 and 27/40 on fresh Franka and UR5
instances where the seeds alone pushed 31 and 16, 24 and 21 (benchmarks/RESULTS.md, "An ensemble of
two training seeds"). The cost of the mean prediction would not do: for a squared-error cost it is
the mean cost minus the members' disagreement, so it would favour the candidates the models disagree
on.

Each member predicts the B candidates; the prediction's ``images`` are the members' mean (what a
picture of the plan shows) and ``members`` holds each member's, which the controller scores one by one
and averages, so every cost works unchanged. Planning costs M times one member's prediction.
"""

from __future__ import annotations

from typing import Any, Literal

import torch
from pydantic import Field, field_validator

from rac_core.hookspecs import hookimpl
from rac_core.protocols import Observation, Prediction, RobotRollout, WorldModel
from rac_core.registry import BuildContext, ComponentConfig, Register

__all__ = ["EnsembleWorldConfig", "EnsembleWorldModel", "build_ensemble_world_model"]


class EnsembleWorldConfig(ComponentConfig):
    """Config of the ``ensemble`` world model.

    Attributes:
        members: two or more world-model sections, e.g. ``[{kind: ra, checkpoint: a.pt}, {kind: ra,
            checkpoint: b.pt}]``, each built through the registry; their ``action_dim`` defaults to
            this one's.
        action_dim: A, the action size (every member's must agree).
    """

    kind: Literal["ensemble"] = "ensemble"
    members: list[dict[str, Any]] = Field(min_length=2)
    action_dim: int = Field(2, ge=1)

    @field_validator("members")
    @classmethod
    def _member_kinds(cls, members: list[dict[str, Any]]) -> list[dict[str, Any]]:
        for i, section in enumerate(members):
            kind = section.get("kind")
            if not isinstance(kind, str) or not kind:
                raise ValueError(f"members[{i}] needs a kind, e.g. {{kind: ra, checkpoint: ...}}")
            if kind == "ensemble":
                raise ValueError(f"members[{i}] is itself an ensemble; list its members here instead")
        return members


class EnsembleWorldModel:
    """Predicts every candidate with each member; see the module docstring.

    Attributes:
        members: the M world models.
        action_dim, image_size: the members' (all equal).
    """

    def __init__(self, members: list[WorldModel]) -> None:
        if len(members) < 2:
            raise ValueError(f"an ensemble needs at least 2 members, got {len(members)}")
        dims = {m.action_dim for m in members}
        sizes = {tuple(m.image_size) for m in members}
        if len(dims) != 1 or len(sizes) != 1:
            raise ValueError(f"ensemble members must agree on action_dim and image_size, got {sorted(dims)} and {sorted(sizes)}")
        self.members = list(members)
        self.action_dim = members[0].action_dim
        self.image_size = members[0].image_size

    def predict(self, observation: Observation, actions: torch.Tensor, robot: RobotRollout) -> Prediction:
        """Images ``[B, T, V, 3, H, W]``, the members' mean, with each member's in ``members`` [M, B, ...]."""
        if actions.ndim != 3 or actions.shape[-1] != self.action_dim:
            raise ValueError(f"actions must be [B, T, {self.action_dim}], got {tuple(actions.shape)}")
        members = torch.stack([member.predict(observation, actions, robot).images for member in self.members])
        prediction = Prediction.starting_at(observation, members.mean(0), robot)
        prediction.members = members
        return prediction

    def close(self) -> None:
        for member in self.members:
            member.close()


def build_ensemble_world_model(config: EnsembleWorldConfig, context: BuildContext) -> EnsembleWorldModel:
    """Factory: build every member through ``context.registry``, closing those built if a later one fails."""
    if context.registry is None:
        raise ValueError("the ensemble world model builds its members through the registry, but the build context has none")
    members: list[WorldModel] = []
    try:
        for i, section in enumerate(config.members):
            member_config = context.registry.config("world_model", {"action_dim": config.action_dim, **section})
            member = context.registry.get("world_model", member_config.kind).factory(member_config, context)
            if not isinstance(member, WorldModel):
                raise ValueError(f"members[{i}] ({member_config.kind!r}) built a {type(member).__name__}, which is no rac_core.WorldModel")
            members.append(member)
            if member.action_dim != config.action_dim:
                raise ValueError(f"members[{i}] takes {member.action_dim}-D actions, but the ensemble config says action_dim={config.action_dim}")
        return EnsembleWorldModel(members)
    except Exception:
        for member in members:
            member.close()
        raise


@hookimpl
def rac_register_world_models(register: Register) -> None:
    """The built-in plugin ``builtins.ensemble``."""
    register("ensemble", EnsembleWorldConfig, build_ensemble_world_model,
             description="several world models, the cost averaged over them (e.g. two training seeds)")
