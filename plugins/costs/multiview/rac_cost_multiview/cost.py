"""The multi-view cost: any installed cost evaluated per camera, combined with per-view weights."""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Literal

import torch
from pydantic import (
    Field,
    FieldSerializationInfo,
    ValidationError,
    ValidationInfo,
    field_serializer,
    field_validator,
)

from rac_core.build import build_component
from rac_core.occlusion import fill_hidden_pixels
from rac_core.plugins import get_registry
from rac_core.protocols import Cost, Goal, Prediction, RobotRollout
from rac_core.registry import BuildContext, ComponentConfig

__all__ = ["MultiviewCostConfig", "MultiviewCost"]

Steps = Literal["last", "all"]
Reduce = Literal["mean", "sum"]


class MultiviewCostConfig(ComponentConfig):
    """Config of the ``multiview`` cost, e.g. ``{kind: multiview, inner: {kind: ra}, weights: [1, 1]}``.

    Attributes:
        inner: config of the per-view cost, any installed cost kind, validated by that kind's model.
            Leave its ``steps`` unset: the multiview cost decides which steps are scored.
        weights: one non-negative weight per view (None: every view weighs 1).
        reduce: ``"mean"`` divides the weighted sum by the sum of the weights, ``"sum"`` does not.
        steps: ``"last"`` scores the final predicted step only; ``"all"`` sums the per-step costs.
    """

    kind: str = "multiview"
    inner: ComponentConfig
    weights: tuple[float, ...] | None = Field(None, min_length=1)
    reduce: Reduce = "mean"
    steps: Steps = "last"

    @field_validator("inner", mode="before")
    @classmethod
    def _validate_inner(cls, value: Any, info: ValidationInfo) -> ComponentConfig:
        # Two-step validation: read the inner kind, then validate with that kind's registered model,
        # from the registry in the validation context if the caller gives one, else the installed one.
        if isinstance(value, ComponentConfig):
            value = value.model_dump(exclude_unset=True) | {"kind": value.kind}
        if not isinstance(value, dict) or not isinstance(value.get("kind"), str):
            raise ValueError(f"inner must be a cost config with a kind, e.g. {{kind: ra}}, got {value!r}")
        registry = (info.context or {}).get("registry")
        if registry is None:
            registry = get_registry()
        kind = value["kind"]
        if kind not in registry.names("cost"):
            raise ValueError(registry.describe_unknown("cost", kind))
        try:
            inner = registry.get("cost", kind).config_model.model_validate(value)
        except ValidationError as exc:
            problems = "; ".join(f"{'.'.join(map(str, e['loc'])) or kind}: {e['msg']}" for e in exc.errors())
            raise ValueError(f"inner cost {kind!r}: {problems}") from None
        if "steps" in inner.model_fields_set:
            raise ValueError(f"inner cost {kind!r} sets steps; set steps on the multiview cost instead")
        return inner

    @field_serializer("inner")
    def _dump_inner(self, inner: ComponentConfig, info: FieldSerializationInfo) -> dict[str, Any]:
        # Only the fields that were set, so a dumped config validates again to the same config.
        return {"kind": inner.kind, **inner.model_dump(mode=info.mode, exclude_unset=True)}

    @field_validator("weights")
    @classmethod
    def _validate_weights(cls, value: tuple[float, ...] | None) -> tuple[float, ...] | None:
        if value is not None and (any(w < 0 for w in value) or sum(value) <= 0):
            raise ValueError(f"weights must be >= 0 with a positive sum, got {list(value)}")
        return value


class MultiviewCost:
    """``combine_v(weight_v * inner(view v))`` where ``combine`` is a sum or a weighted mean.

    Each view is scored by the inner cost on its own (the prediction and goal sliced to that view),
    so per-view normalisations such as the ``ra`` cost's world-pixel count apply per camera. With
    ``reduce: mean`` a view-independent term of the inner cost (the ``ra`` end-effector term) keeps
    its weight; with ``reduce: sum`` it counts once per view.
    """

    def __init__(
        self, inner: Cost, weights: tuple[float, ...] | None = None, reduce: Reduce = "mean", steps: Steps = "last"
    ) -> None:
        self.inner = inner
        self.weights = weights
        self.reduce = reduce
        self.steps = steps

    @classmethod
    def from_config(cls, config: MultiviewCostConfig, context: BuildContext) -> "MultiviewCost":
        inner = build_component("cost", config.inner, context, get_registry() if context.registry is None else context.registry)
        return cls(inner, weights=config.weights, reduce=config.reduce, steps=config.steps)

    def __call__(self, prediction: Prediction, goal: Goal) -> torch.Tensor:
        """Cost ``[B]`` of ``prediction.images [B, T, V, 3, H, W]`` against ``goal.images [V, H, W, 3]``."""
        images = prediction.images
        if images.ndim != 6:
            raise ValueError(f"predicted images must be [B, T, V, 3, H, W], got {tuple(images.shape)}")
        B, T, V = images.shape[:3]
        if goal.images.ndim != 4 or goal.images.shape[0] != V:
            raise ValueError(
                f"goal images have shape {tuple(goal.images.shape)} but predicted images {tuple(images.shape)} "
                f"have {V} view(s); goal images must be [V, H, W, 3] with V = {V}"
            )
        if tuple(prediction.robot.masks.shape[:3]) != (B, T, V):
            raise ValueError(
                f"robot masks have shape {tuple(prediction.robot.masks.shape)} but predicted images "
                f"{tuple(images.shape)} need masks [B, T, V, H, W] with [B, T, V] = {[B, T, V]}"
            )
        weights = torch.ones(V) if self.weights is None else torch.tensor(self.weights)
        if weights.numel() != V:
            raise ValueError(f"the multiview cost has {weights.numel()} weights but the prediction has {V} view(s)")
        weights = weights.to(images.device, images.dtype)

        # Fold the scored steps into the batch: the inner cost sees [B * S, 1, 1, ...] per view, so it is
        # called once per view whatever its own notion of steps.
        steps = slice(-1, None) if self.steps == "last" else slice(None)
        if getattr(self.inner, "fills_hidden", False):
            # Filling looks back along the whole rollout, which folding the steps would cut; filled
            # predictions fill to themselves, so the inner cost's own fill changes nothing.
            prediction = fill_hidden_pixels(prediction, getattr(self.inner, "never_seen", "exclude"))
        folded = _fold_steps(prediction, steps)
        S = folded.images.shape[0] // B
        per_view = torch.stack(
            [self.inner(_view(folded, v), _goal_view(goal, v)).reshape(B, S).sum(dim=1) for v in range(V)], dim=1
        )  # [B, V]
        total = (per_view * weights).sum(dim=1)
        return total / weights.sum() if self.reduce == "mean" else total


def _fold_steps(prediction: Prediction, steps: slice) -> Prediction:
    """``[B, T, ...]`` -> ``[B * S, 1, ...]`` for every tensor, keeping the steps selected by ``steps``."""

    def fold(x: torch.Tensor) -> torch.Tensor:
        x = x[:, steps]
        return x.reshape(x.shape[0] * x.shape[1], 1, *x.shape[2:])

    robot = prediction.robot
    return Prediction(
        images=fold(prediction.images),
        robot=RobotRollout(
            ee_pose=fold(robot.ee_pose),
            ee_state=fold(robot.ee_state),
            joint_positions=fold(robot.joint_positions),
            masks=fold(robot.masks),
            reachable=fold(robot.reachable),
        ),
        start_images=prediction.start_images,
        start_masks=prediction.start_masks,
        start_memory=prediction.start_memory,
    )


def _view(prediction: Prediction, v: int) -> Prediction:
    robot = prediction.robot
    return Prediction(
        images=prediction.images[:, :, v : v + 1],
        robot=RobotRollout(
            robot.ee_pose, robot.ee_state, robot.joint_positions, robot.masks[:, :, v : v + 1], robot.reachable
        ),
        start_images=None if prediction.start_images is None else prediction.start_images[v : v + 1],
        start_masks=None if prediction.start_masks is None else prediction.start_masks[v : v + 1],
        start_memory=None if prediction.start_memory is None else prediction.start_memory.view(v),
    )


def _goal_view(goal: Goal, v: int) -> Goal:
    """View ``v`` of ``goal``; its robot-state fields (end-effector pose, gripper) are kept."""
    mask = None if goal.exclusion_mask is None else goal.exclusion_mask[v : v + 1]
    return replace(goal, images=goal.images[v : v + 1], exclusion_mask=mask)
