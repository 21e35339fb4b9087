"""Training of the learned world models: trainer, scheduled sampling, checkpoints, data-parallel replicas.

Entry points: :func:`train` and :func:`finetune` (the ``rac train`` / ``rac finetune`` commands),
:func:`load_checkpoint` / :func:`save_checkpoint`.
"""

from rac_core.training.trainer import CHECKPOINT_NAME, TrainConfig, TrainResult, finetune, train
from rac_core.world_models.checkpoints import Checkpoint, CheckpointError, load_checkpoint, save_checkpoint

__all__ = [
    "CHECKPOINT_NAME",
    "Checkpoint",
    "CheckpointError",
    "TrainConfig",
    "TrainResult",
    "finetune",
    "load_checkpoint",
    "save_checkpoint",
    "train",
]
