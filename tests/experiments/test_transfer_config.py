"""The transfer experiment's config refuses, when it is loaded, what would fail after hours of stages."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from pydantic import ValidationError

from rac_core.experiments import TransferConfig, load_transfer_config
from rac_core.validation import SEED_MAX


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"seed": 2**70}, "seed"),
        ({"seed": SEED_MAX + 1}, "seed"),
        ({"seed": -1}, "seed"),
        ({"train": {"device": "banana"}}, "unknown torch device 'banana'"),
        ({"train": {"preset": "huge"}}, "train.preset"),
        ({"train": {"lr": math.inf}}, "train.lr"),
        ({"train": {"schedule_k": math.nan}}, "train.schedule_k"),
        ({"train": {"extra": {"kl_weight": math.inf}}}, r"kl_weight: Input should be a finite number \(got inf\)"),
        ({"train": {"extra": {"n_futur": 4}}}, r"n_futur: Extra inputs are not permitted"),
        ({"collect": {"episodes": 10**9}}, "collect.episodes"),
        ({"control": {"stop": {"ratio": 1.5}}}, "control.stop.ratio"),
        ({"control": {"stop": {"fraction": 0.5}}}, "control.stop.fraction"),
        ({"samples": 10**6}, "samples"),
        ({"control": {"episodes": 10**9}}, "control.episodes"),
        ({"control": {"action_low": [-math.inf, -0.03]}}, "control.action_low.0"),
        ({"control": {"action_low": [0.05, -0.03]}}, r"action_low must not exceed action_high, but does on dimension\(s\) \[0\]"),
        ({"control": {"planner": {"kind": "cem", "samples": 0}}}, r"control.planner.samples: Input should be greater than or equal to 1"),
        ({"control": {"planner": {"kind": "cem", "samples": 10**9}}}, r"control.planner.samples: Input should be less than or equal to 100000"),
        ({"control": {"planner": {"kind": "cme"}}}, r"control.planner.kind: unknown planner kind 'cme'"),
        ({"control": {"controllers": [{"world_model": "ra", "cost": "pixle"}]}}, r"control.controllers.0.cost: unknown cost kind 'pixle'"),
        ({"control": {"controllers": [{"world_model": "ra", "cost": "ra", "cost_options": {"hidden": "behind"}}]}},
         r"control.controllers.0.cost_options.hidden: Input should be 'exclude' or 'last_seen'"),
        ({"control": {"controllers": [{"world_model": "ra", "cost": "ra", "cost_options": {"never_seen": "inpaint"}}]}},
         r"control.controllers.0.cost_options: .*never_seen: inpaint needs hidden: last_seen"),
        ({"control": {"controllers": [{"world_model": "ra", "cost": "ra", "cost_options": {"kind": "pixel"}}]}},
         r"the cost's kind is the controller's cost field"),
        ({"pick_place": {"controllers": [{"world_model": "ra", "cost": "pixel", "cost_options": {"hidden": "last_seen"}}]}},
         r"pick_place.controllers.0.cost_options.hidden: Extra inputs are not permitted"),
        ({"targets": ["frank"]}, r"targets: unknown robot kind 'frank'; installed robot kinds: .*franka"),
        ({"variants": [{"name": "x", "robot": "so101", "variant": {"colour": [1.0]}}]}, r"variants.0.variant.colour"),
        ({"pick_place": {"ee_weight": math.inf}}, "pick_place.ee_weight"),
    ],
)
def test_bad_fields_fail_at_validation(fields: dict, message: str) -> None:
    with pytest.raises(ValidationError, match=message):
        TransferConfig.model_validate(fields)


def test_the_shipped_and_default_configs_validate() -> None:
    config = load_transfer_config(Path(__file__).parents[2] / "configs" / "transfer.yaml")
    assert config.control is not None and config.control.planner["kind"] == "cem"
    assert TransferConfig(seed=SEED_MAX).seed == SEED_MAX


def test_hostile_experiment_files_are_refused() -> None:
    bomb = Path(__file__).parents[1] / "fixtures" / "hostile" / "alias_bomb.yaml"
    with pytest.raises(ValueError, match="alias_bomb.yaml: more than the limit of") as exc:
        load_transfer_config(bomb)
    assert len(str(exc.value)) < 500
