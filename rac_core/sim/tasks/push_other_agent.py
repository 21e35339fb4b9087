"""Push toward goal images that show another agent: the paper's "Imitating human goal images".

The paper records five goal images of human pushing demonstrations, the human arm in view, and
masks the arm out of the robot-aware cost: RA/RA reaches all five, RA/Pixel none. This task is
:class:`~rac_core.sim.tasks.PushTask` with the same instances (the same seed gives the same object
start, goal and gripper start, so results pair with the push rows), whose goal image also shows
an arm reaching toward the table near the object's goal (:mod:`rac_core.sim.other_agent`), in a
pose drawn from the instance's seed. The arm is drawn into the goal render only: it has no body in
the MuJoCo model, so the episode's physics and observations never contain it. Its pixels, from
MuJoCo's segmentation of that render, are the goal's ``exclusion_mask`` [V, H, W] in every camera
of the environment, which the ``ra`` cost ignores and the ``pixel`` cost cannot.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from pydantic import Field

from rac_core.protocols import Goal
from rac_core.robot.spec import RobotSpec
from rac_core.sim.env import TabletopEnv
from rac_core.sim.other_agent import ArmPose, capsule_arm, sample_arm_pose
from rac_core.sim.scene import RGBA
from rac_core.sim.tasks.common import with_others_parked
from rac_core.sim.tasks.push import PushInstance, PushTask, PushTaskConfig

__all__ = ["PushOtherAgentTaskConfig", "PushOtherAgentInstance", "PushOtherAgentTask"]

_AGENT_STREAM = 1  # the agent's pose comes from its own random stream of the seed: push's draws stay as they are


class PushOtherAgentTaskConfig(PushTaskConfig):
    """Push with another agent in the goal image; the push geometry fields are push's.

    Attributes:
        agent: what the other agent is: ``capsule_arm``, a human arm of capsules (upper arm, forearm,
            hand) entering from the image border.
        exclusion_mask: give the goal the agent's pixels as ``exclusion_mask``; false keeps the same
            goal image without the mask (the ablation: the mask is what lets the ``ra`` cost ignore
            the agent).
        agent_rgba: colour of the upper arm and forearm (a sleeve).
        hand_rgba: colour of the hand.
        standoff: how far the agent reaches: every piece's footprint on the table stays this far
            from the object's goal centre, the closest exactly this far (metres; at least 3 cm, past
            the default block's half-diagonal). The default 6 cm, one push length, keeps the hand off
            the goal object's pixels in the main view (seeds 0-39; 4 cm would touch them on 6 seeds:
            a 3 cm-thick hand seen from above reaches further in the image than on the table).
    """

    kind: str = "push_other_agent"
    agent: Literal["capsule_arm"] = "capsule_arm"
    exclusion_mask: bool = True
    agent_rgba: RGBA = (0.2, 0.3, 0.55, 1.0)
    hand_rgba: RGBA = (0.87, 0.67, 0.55, 1.0)
    standoff: float = Field(0.06, ge=0.03, le=0.2)


@dataclass(frozen=True, kw_only=True)
class PushOtherAgentInstance(PushInstance):
    """A push instance (:class:`~rac_core.sim.tasks.PushInstance`, the same for the same seed) and
    the other agent's pose in its goal image.

    Attributes:
        agent: the arm's joints (:class:`~rac_core.sim.other_agent.ArmPose`).
    """

    agent: ArmPose


class PushOtherAgentTask(PushTask):
    """Push whose goal image shows another agent, with its pixels as the goal's exclusion mask."""

    name = "push_other_agent"
    config: PushOtherAgentTaskConfig

    def __init__(self, config: PushOtherAgentTaskConfig | None = None) -> None:
        super().__init__(config or PushOtherAgentTaskConfig())

    def instance(self, seed: int, robot: RobotSpec) -> PushOtherAgentInstance:
        """The instance of ``seed`` for ``robot``: push's, and the agent's pose."""
        return self.sample(seed, robot.push_height)

    def sample(self, seed: int, push_height: float) -> PushOtherAgentInstance:
        """Push's instance of ``seed`` and an agent pose near its goal, drawn from a stream of the seed of its own."""
        push = super().sample(seed, push_height)
        rng = np.random.default_rng([seed, _AGENT_STREAM])
        pose = sample_arm_pose(push.object_goal[:2], rng, self.config.standoff)
        return PushOtherAgentInstance(push.seed, push.object_start, push.object_goal, push.ee_start, agent=pose)

    def goal(self, env: TabletopEnv, instance: PushInstance) -> Goal:
        """The object-only goal image with the agent drawn in, and (``exclusion_mask: true``) its
        pixels ``[V, H, W]`` bool as the goal's exclusion mask; no ee pose, as push's goal.

        Raises:
            TypeError: ``instance`` has no agent pose (a plain push instance).
        """
        if not isinstance(instance, PushOtherAgentInstance):
            raise TypeError(f"the {self.name} task needs its own instances (task.instance(seed, robot)), got {type(instance).__name__}")
        capsules = capsule_arm(instance.agent, self.config.agent_rgba, self.config.hand_rgba)
        images, agent = env.render_world_with(with_others_parked(env, instance.object_goal), capsules)
        mask = torch.from_numpy(agent) if self.config.exclusion_mask else None
        return Goal(images=torch.from_numpy(images), exclusion_mask=mask)
