"""The paper's experiments at a scale a CPU can run: cached stages, the robot-transfer experiment
(``rac demo``, ``rac experiment transfer``) and their reports."""

from rac_core.experiments.runs import load_transfer_config, run_experiment
from rac_core.experiments.stages import Stage, StageRunner
from rac_core.experiments.transfer import TransferResults, run_transfer
from rac_core.experiments.transfer_config import TransferConfig

__all__ = ["Stage", "StageRunner", "TransferConfig", "TransferResults", "load_transfer_config", "run_experiment", "run_transfer"]
