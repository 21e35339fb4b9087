"""RoboNet trajectories (one HDF5 file each): read them, and convert them into rac episode shards.

The reader is strict: a missing group or attribute, a video that decodes to another frame count or size than
its attributes say, or lengths that disagree raise :class:`RobonetFormatError` naming the file and the field,
where RoboNet's loader would trim to the shortest array. See docs/data.md ("RoboNet") for the mapping to
rac's episodes and what it loses.

Modules, one job each (everything public is imported from here):

- :mod:`~rac_core.data.robonet.format`: the RoboNet file layout, :class:`RobonetFormatError` and
  :class:`RobonetTrajectory`.
- :mod:`~rac_core.data.robonet.hdf5`: strict access to a file's HDF5 groups, datasets and attributes.
- :mod:`~rac_core.data.robonet.video`: decoding a camera's mp4 or JPEG frames.
- :mod:`~rac_core.data.robonet.reader`: :func:`read_robonet_trajectory`.
- :mod:`~rac_core.data.robonet.mapping`: states, actions and gripper to rac's columns, :func:`robonet_episode`.
- :mod:`~rac_core.data.robonet.masks`: robot masks (:class:`NpzMasks`, :func:`fit_masks`) and calibration.
- :mod:`~rac_core.data.robonet.convert`: :func:`find_robonet_files` and :func:`convert_robonet` into shards.
"""

from rac_core.data.robonet.convert import RobonetConversion, convert_robonet, find_robonet_files
from rac_core.data.robonet.format import ROBONET_SUFFIX, RobonetFormatError, RobonetTrajectory
from rac_core.data.robonet.mapping import map_robonet_actions, map_robonet_states, robonet_episode
from rac_core.data.robonet.masks import (
    MaskProvider,
    MasksMode,  # noqa: F401  (importable from here as before; not in __all__)
    NpzMasks,
    fit_masks,
)
from rac_core.data.robonet.reader import read_robonet_trajectory

__all__ = [
    "ROBONET_SUFFIX",
    "MaskProvider",
    "NpzMasks",
    "RobonetConversion",
    "RobonetFormatError",
    "RobonetTrajectory",
    "convert_robonet",
    "find_robonet_files",
    "fit_masks",
    "map_robonet_actions",
    "map_robonet_states",
    "read_robonet_trajectory",
    "robonet_episode",
]
