"""The learned world-model kinds ``ra``, ``vf`` and ``vf_state``: configs, factory and WorldModel wrapper.

The wrapper turns the protocol's ``predict(observation, actions, robot)`` into one batched backbone
rollout: the V camera views are folded into the batch (row ``b * V + v`` is candidate b seen from
view v), the current robot masks come from ``observation.robot_masks`` and the future ones and the
future states from the robot's rollout P_r.

The current state is the robot model's own normalisation of the observed end-effector pose,
``robot.normalise(observation.robot_state.ee_pose)`` (x, y, z in [0, 1] by the workspace, yaw),
followed by the gripper command: the convention of :attr:`RobotRollout.ee_state`, so the start
state and the future states come from one normaliser.
"""

from __future__ import annotations

import warnings
from dataclasses import replace
from pathlib import Path
from typing import Callable, Literal

import torch
from pydantic import Field

from rac_core.hookspecs import hookimpl
from rac_core.images import to_model
from rac_core.protocols import Observation, Prediction, RobotRollout, RobotState
from rac_core.registry import BuildContext, ComponentConfig, Register
from rac_core.world_models.checkpoints import load_checkpoint
from rac_core.world_models.svg import SVG, SVGOptions, SVGSpec, make_spec

__all__ = [
    "LearnedWorldConfig",
    "RAWorldConfig",
    "VFWorldConfig",
    "VFStateWorldConfig",
    "LearnedWorldModel",
    "build_learned_world_model",
]

Normaliser = Callable[[torch.Tensor], torch.Tensor]


class LearnedWorldConfig(ComponentConfig, SVGOptions):
    """Config shared by the learned kinds (the backbone size fields come from :class:`SVGOptions`).

    Attributes:
        checkpoint: trained weights; the network shape is read from it, and size fields given
            here must agree with it. Without a checkpoint the network is built from the preset
            with freshly initialised (untrained) weights, seeded by the controller's seed.
        sample: draw z from the learned prior (stochastic rollouts); False uses the prior mean.
        action_dim: A, the action size.
        compile: run the planning rollout through ``torch.compile`` (see :class:`LearnedWorldModel`).
    """

    checkpoint: Path | None = None
    sample: bool = False
    action_dim: int = Field(2, ge=1)
    compile: bool = False


class RAWorldConfig(LearnedWorldConfig):
    """``ra``: robot-aware world model (masked RGB + masks + states in, world-pixel loss).

    Attributes:
        world_memory: fill the pixels a prediction uncovers with the world last seen there in the
            episode (``observation.world_memory``, kept by the controller), where one was seen;
            False is the paper's model.
    """

    kind: Literal["ra"] = "ra"
    world_memory: bool = True


class VFWorldConfig(LearnedWorldConfig):
    """``vf``: the Visual Foresight baseline (image + action, whole-image loss)."""

    kind: Literal["vf"] = "vf"


class VFStateWorldConfig(LearnedWorldConfig):
    """``vf_state``: Visual Foresight with the end-effector state (VF+State)."""

    kind: Literal["vf_state"] = "vf_state"


class LearnedWorldModel:
    """A trained (or fresh) SVG backbone behind the :class:`~rac_core.protocols.WorldModel` protocol.

    Attributes:
        kind: ``ra``, ``vf`` or ``vf_state``.
        network: the backbone, in eval mode.
        action_dim: A.
        image_size: (W, H).
        sample: default for stochastic (True) or prior-mean (False) rollouts.
        world_memory: fill uncovered pixels from ``observation.world_memory`` (robot-aware kinds).
        seed: seed of the model's own noise generator.
        compile: :meth:`predict` runs the rollout through ``torch.compile`` (static shapes). Each new
            batch shape and thread count compiles once (1.5-2 minutes on 2 CPU cores; inductor keeps
            the result in its on-disk cache, so later processes take seconds), then plans 1.2-1.6x
            faster per step on CPU (benchmarks/RESULTS.md). If compiling fails (no C++ compiler,
            say) it warns once and goes on uncompiled. :meth:`predict_sequences` (evaluation,
            varying batches) stays eager.
        stochastic: always True: SVG models can draw several futures (best-of-K evaluation).
    """

    stochastic = True

    def __init__(
        self,
        kind: str,
        network: SVG,
        *,
        normalise: Normaliser | None = None,
        sample: bool = False,
        seed: int = 0,
        world_memory: bool = False,
        compile: bool = False,
    ) -> None:
        if world_memory and not network.spec.robot_aware:
            raise ValueError(f"world_memory needs a robot-aware model; a {kind!r} model does not know which pixels the robot uncovers")
        self.world_memory = world_memory
        self.seed = seed
        self.kind = kind
        self.network = network.eval()
        self.spec: SVGSpec = network.spec
        self.action_dim = self.spec.action_dim
        self.image_size = self.spec.image_size
        self.sample = sample
        self.normalise = normalise
        self._device = next(network.parameters()).device
        self._generator = torch.Generator(self._device).manual_seed(seed)
        self.compile = compile
        self._compiled: Callable[..., torch.Tensor] | None = torch.compile(network.rollout, dynamic=False) if compile else None

    def _planning_rollout(self, *args: object, **kwargs: object) -> torch.Tensor:
        """``network.rollout``, compiled if asked; a failed compilation falls back to eager for good."""
        if self._compiled is None:
            return self.network.rollout(*args, **kwargs)
        try:
            return self._compiled(*args, **kwargs)
        except (ValueError, TypeError):  # the inputs' own errors, raised as the eager rollout raises them
            raise
        except Exception as error:  # noqa: BLE001 - whatever the compiler stack raises (a missing C++ compiler, ...)
            warnings.warn(
                f"torch.compile of the {self.kind!r} rollout failed ({type(error).__name__}: {str(error)[:300]}); planning goes on uncompiled",
                RuntimeWarning,
                stacklevel=3,
            )
            self._compiled = None
            return self.network.rollout(*args, **kwargs)

    @classmethod
    def from_checkpoint(
        cls,
        path: str | Path,
        *,
        device: str | torch.device = "cpu",
        normalise: Normaliser | None = None,
        sample: bool = False,
        seed: int = 0,
        world_memory: bool = False,
        compile: bool = False,
    ) -> "LearnedWorldModel":
        """Load a checkpoint written by :func:`rac_core.training.train`."""
        checkpoint = load_checkpoint(path)
        network = SVG(checkpoint.spec)
        network.load_state_dict(checkpoint.model)
        return cls(checkpoint.kind, network.to(device), normalise=normalise, sample=sample, seed=seed, world_memory=world_memory, compile=compile)

    def filling_from_memory(self) -> "LearnedWorldModel":
        """The same network (shared, not copied) with ``world_memory`` on: the ``NAME+memory`` rows of evaluations."""
        return LearnedWorldModel(
            self.kind, self.network, normalise=self.normalise, sample=self.sample, seed=self.seed, world_memory=True, compile=self.compile
        )

    def current_state(self, state: RobotState) -> torch.Tensor:
        """Normalised state [5] of the observed robot (see the module docstring)."""
        if self.normalise is None:
            raise ValueError(
                f"world model {self.kind!r} conditions on the end-effector state and needs the robot's "
                "normaliser (BuildContext.robot.normalise) to compute the current one"
            )
        pose = self.normalise(state.ee_pose.reshape(1, 4).to(self._device, torch.float32))[0]
        return torch.cat([pose, state.gripper.reshape(1).to(pose)])

    def predict(self, observation: Observation, actions: torch.Tensor, robot: RobotRollout) -> Prediction:
        """Images ``[B, T, V, 3, H, W]`` for ``actions [B, T, A]`` (robot-aware kinds: robot pixels zeroed).

        With a ``mask_margin`` the prediction's ``robot.masks`` are the grown masks the network
        zeroed, so a cost that skips robot pixels skips the same ones.
        """
        images = observation.images
        width, height = self.image_size
        if images.ndim != 4 or tuple(images.shape[1:]) != (height, width, 3):
            raise ValueError(f"observation images must be [V, {height}, {width}, 3], got {tuple(images.shape)}")
        if actions.ndim != 3 or actions.shape[-1] != self.action_dim:
            raise ValueError(f"actions must be [B, T, {self.action_dim}], got {tuple(actions.shape)}")
        views = images.shape[0]
        batch, steps = actions.shape[:2]
        device = self._device
        with torch.inference_mode():
            start = to_model(images.to(device))  # [V, 3, H, W]; one view is broadcast by the rollout
            if views > 1:
                start = start.repeat(batch, 1, 1, 1)  # [B*V, 3, H, W], row b*V+v
            masks = states = None
            if self.spec.robot_aware:
                masks = self._masks(observation, robot, batch, steps, views).to(device)
            if self.spec.state_dim:
                expected = (batch, steps, self.spec.state_dim)
                if tuple(robot.ee_state.shape) != expected:
                    raise ValueError(f"robot.ee_state must be [B, T, 5] = {list(expected)}, got {tuple(robot.ee_state.shape)}")
                now = self.current_state(observation.robot_state).expand(batch, 1, -1)
                states = torch.cat([now, robot.ee_state.to(device, torch.float32)], 1).repeat_interleave(views, 0)
            frames = self._planning_rollout(
                start,
                actions.to(device, torch.float32).repeat_interleave(views, 0),
                masks,
                states,
                sample=self.sample,
                generator=self._generator,
                memory=self._memory(observation, batch),
            )
        frames = frames.unflatten(0, (batch, views)).transpose(1, 2)  # [B, T, V, 3, H, W]
        if self.spec.mask_margin:
            # The pixels the network counts as robot are zeroed in the frames: costs must skip them too.
            robot = replace(robot, masks=self.network.robot_masks(robot.masks))
        return Prediction.starting_at(observation, frames, robot)

    def _memory(self, observation: Observation, batch: int) -> tuple[torch.Tensor, torch.Tensor] | None:
        """The observation's world memory in the rows of the images ([1 or B*V, 3, H, W], [1 or B*V, H, W]), if used."""
        memory = observation.world_memory
        if not self.world_memory or memory is None:
            return None
        views = observation.images.shape[0]
        if memory.views != views:
            raise ValueError(f"observation.world_memory holds {memory.views} view(s) but the observation has {views}")
        colours, known = memory.colours.to(self._device), memory.known.to(self._device)
        if views > 1:  # row b * V + v, like the start frames
            colours, known = colours.repeat(batch, 1, 1, 1), known.repeat(batch, 1, 1)
        return colours, known

    def _masks(self, observation: Observation, robot: RobotRollout, batch: int, steps: int, views: int) -> torch.Tensor:
        """Current + future masks in the rows of the images: [B*V, T+1, H, W] bool."""
        width, height = self.image_size
        if observation.robot_masks is None:
            raise ValueError("the robot-aware world model needs observation.robot_masks [V, H, W] (the controller renders them)")
        current = observation.robot_masks
        if tuple(current.shape) != (views, height, width):
            raise ValueError(f"observation.robot_masks must be [V, H, W] = {[views, height, width]}, got {tuple(current.shape)}")
        if tuple(robot.masks.shape) != (batch, steps, views, height, width):
            raise ValueError(f"robot.masks must be [B, T, V, H, W] = {[batch, steps, views, height, width]}, got {tuple(robot.masks.shape)}")
        masks = torch.cat([current.to(robot.masks.device).expand(batch, 1, -1, -1, -1), robot.masks], 1)  # [B, T+1, V, H, W]
        return masks.transpose(1, 2).reshape(batch * views, steps + 1, height, width)

    def close(self) -> None:
        """Nothing to release: the network is freed with the model."""

    def predict_sequences(
        self,
        start: torch.Tensor,
        actions: torch.Tensor,
        masks: torch.Tensor | None,
        states: torch.Tensor | None,
        *,
        sample: bool,
        generator: torch.Generator | None = None,
        memory: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> torch.Tensor:
        """Roll out N sequences with their own start frames (evaluation on recorded data).

        Args:
            start: [N, 3, H, W] float start frames.
            actions: [N, T, A].
            masks: [N, T+1, H, W] bool recorded robot masks (start frame first).
            states: [N, T+1, 5] recorded normalised states.
            sample: draw z from the prior instead of taking its mean.
            generator: noise source (defaults to the model's own).
            memory: (colours [N, 3, H, W], known [N, H, W]) of the episode up to each start frame;
                used only when the model was made with ``world_memory``.

        Returns:
            [N, T, 3, H, W] on the model's device.
        """
        device = self._device
        with torch.inference_mode():
            return self.network.rollout(
                start.to(device),
                actions.to(device, torch.float32),
                masks.to(device) if self.spec.robot_aware else None,
                states.to(device, torch.float32) if self.spec.state_dim else None,
                sample=sample,
                generator=self._generator if generator is None else generator,
                memory=tuple(m.to(device) for m in memory) if self.world_memory and memory is not None else None,
            )


def build_learned_world_model(config: LearnedWorldConfig, context: BuildContext) -> LearnedWorldModel:
    """Factory of the learned kinds: load ``config.checkpoint`` (or build fresh weights) for the cameras."""
    if not context.cameras:
        raise ValueError(f"world model {config.kind!r} needs at least one camera to know its image size")
    sizes = sorted({(c.width, c.height) for c in context.cameras})
    if len(sizes) > 1:
        raise ValueError(f"world model {config.kind!r} predicts one image size but the cameras are {', '.join(f'{w}x{h}' for w, h in sizes)}")
    image_size = sizes[0]
    if config.checkpoint is None:
        spec = make_spec(config.kind, config, image_size, config.action_dim)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(context.seed)
            network = SVG(spec)
    else:
        checkpoint = load_checkpoint(config.checkpoint)
        network = SVG(_checked_spec(config, checkpoint.kind, checkpoint.spec, image_size))
        network.load_state_dict(checkpoint.model)
    robot = context.robot
    normalise = robot.normalise if robot is not None else None  # RobotModel.normalise: the state convention of P_r
    memory = getattr(config, "world_memory", False)  # a field of the ra kind only
    return LearnedWorldModel(
        config.kind,
        network.to(context.device),
        normalise=normalise,
        sample=config.sample,
        seed=context.seed,
        world_memory=memory,
        compile=config.compile,
    )


def _checked_spec(config: LearnedWorldConfig, kind: str, found: SVGSpec, image_size: tuple[int, int]) -> SVGSpec:
    """The checkpoint's spec, after checking it against the config and the cameras' ``image_size`` (W, H)."""
    path = config.checkpoint
    if kind != config.kind:
        raise ValueError(f"checkpoint {path} holds a {kind!r} world model, but the config asks for kind {config.kind!r}")
    if found.image_size != image_size:
        raise ValueError(
            f"checkpoint {path} predicts {found.image_size[0]}x{found.image_size[1]} images, "
            f"but the cameras are {image_size[0]}x{image_size[1]}"
        )
    if found.action_dim != config.action_dim:
        raise ValueError(f"checkpoint {path} takes {found.action_dim}-D actions, but the config says action_dim={config.action_dim}")
    if config.model_fields_set & set(SVGOptions.model_fields):
        wanted = make_spec(config.kind, config, image_size, config.action_dim)
        differ = [
            f"{name}: config {getattr(wanted, name)!r}, checkpoint {getattr(found, name)!r}"
            for name in SVGOptions.model_fields
            if name != "preset"
            if getattr(wanted, name) != getattr(found, name)
        ]
        if differ:
            raise ValueError(
                f"checkpoint {path} has another network shape than the config ({'; '.join(differ)}); "
                "drop the size fields to use the checkpoint's"
            )
    return found


@hookimpl
def rac_register_world_models(register: Register) -> None:
    """The built-in plugin ``builtins.learned``: ``ra``, ``vf`` and ``vf_state``."""
    register("ra", RAWorldConfig, build_learned_world_model, description="robot-aware SVG world model: masked inputs, world-pixel loss")
    register("vf", VFWorldConfig, build_learned_world_model, description="Visual Foresight baseline: SVG on image + action")
    register("vf_state", VFStateWorldConfig, build_learned_world_model, description="VF+State baseline: SVG on image + action + state")
