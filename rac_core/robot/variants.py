"""Appearance and geometry variants of a robot: the paper's recoloured and lengthened arms.

A :class:`RobotVariant` changes how a robot looks (colour) or how long some of its links are
(``link_scale``) without a new URDF. Lengthening is applied consistently to the kinematics and to the
geometry by :func:`rac_core.robot.urdf.load_urdf`; colours are applied to the MuJoCo model by
:mod:`rac_core.robot.mujoco_model`. Link names are checked against the URDF when a variant is used
with a robot, not here, since a variant does not know its robot.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

__all__ = ["DEFAULT_ROBOT_RGBA", "RGBA", "RobotVariant"]

RGBA = tuple[float, float, float, float]

# The paper trains on a uniformly grey robot; every geom gets this colour unless a variant says otherwise.
DEFAULT_ROBOT_RGBA: RGBA = (0.6, 0.6, 0.62, 1.0)


def _check_rgba(what: str, rgba: Iterable[float]) -> RGBA:
    values = tuple(float(c) for c in rgba)
    if len(values) != 4 or not all(0.0 <= c <= 1.0 for c in values):
        raise ValueError(f"{what} must be 4 values (RGBA) in [0, 1], got {rgba!r}")
    return (values[0], values[1], values[2], values[3])


@dataclass(frozen=True)
class RobotVariant:
    """A recoloured and/or lengthened version of a robot.

    Attributes:
        name: label used in logs and dataset metadata, e.g. ``"long_forearm"``.
        colour: RGBA in [0, 1] applied to every robot geom; ``None`` keeps :data:`DEFAULT_ROBOT_RGBA`.
        link_colours: per-link RGBA overrides (URDF link name -> RGBA), applied after ``colour``;
            e.g. the paper's silver forearm.
        link_scale: URDF link name -> length factor (> 0). The offsets of the link's child joints are
            multiplied by the factor and the link's geometry is stretched by it along the direction of
            its longest child-joint offset, so everything downstream of the link moves out with it
            (see :func:`rac_core.robot.urdf.load_urdf` for the exact rule and its limits).
    """

    name: str = "default"
    colour: RGBA | None = None
    link_colours: Mapping[str, RGBA] = field(default_factory=dict)
    link_scale: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.colour is not None:
            object.__setattr__(self, "colour", _check_rgba(f"variant {self.name!r} colour", self.colour))
        colours = {
            str(link): _check_rgba(f"variant {self.name!r} colour of link {link!r}", rgba)
            for link, rgba in dict(self.link_colours).items()
        }
        scales: dict[str, float] = {}
        for link, factor in dict(self.link_scale).items():
            factor = float(factor)
            if not (math.isfinite(factor) and factor > 0.0):
                raise ValueError(f"variant {self.name!r}: scale of link {link!r} must be finite and > 0, got {factor}")
            scales[str(link)] = factor
        object.__setattr__(self, "link_colours", colours)
        object.__setattr__(self, "link_scale", scales)

    def __hash__(self) -> int:
        # Mappings are not hashable; hash their sorted items so variants can key caches.
        return hash(
            (self.name, self.colour, tuple(sorted(self.link_colours.items())), tuple(sorted(self.link_scale.items())))
        )

    def rgba(self, link: str) -> RGBA:
        """Colour of the geoms of ``link`` under this variant."""
        return self.link_colours.get(link, self.colour if self.colour is not None else DEFAULT_ROBOT_RGBA)
