"""The transfer experiment's control section runs any registered task with 2-D actions, such as
push_other_agent (configs/other_agent_goals.yaml), and refuses the others by name."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rac_core.experiments import TransferConfig, load_transfer_config
from rac_core.experiments.transfer_report import paired_rows

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def test_the_config_loads() -> None:
    control = load_transfer_config(CONFIGS / "other_agent_goals.yaml").control
    assert control is not None and control.task_name == "push_other_agent" and control.episodes == 20
    assert [c.label for c in control.controllers] == ["RA/RA", "RA/Pixel", "Simulator/RA", "Simulator/Pixel"]
    assert control.paper["RA/RA"].startswith("5/5") and control.paper["RA/Pixel"] == "0/5"
    ablation = load_transfer_config(CONFIGS / "other_agent_goals_ablations.yaml").control
    assert ablation.task_fields == {"kind": "push_other_agent", "exclusion_mask": False, "steps": 10}
    assert load_transfer_config(CONFIGS / "other_agent_goals_clean.yaml").control.task_name == "push"


@pytest.mark.parametrize("name", ["other_agent_goals.yaml", "other_agent_goals_ablations.yaml", "other_agent_goals_clean.yaml"])
def test_the_configs_reuse_the_demos_data_and_models(name: str) -> None:
    config, demo = load_transfer_config(CONFIGS / name), TransferConfig()
    # the stage keys of data, models and the prediction table come from these settings only: the demo's
    for field in ("seed", "source", "targets", "models", "collect", "train", "samples", "variants", "mixes", "finetune"):
        assert getattr(config, field) == getattr(demo, field), field
    assert config.control.steps == demo.control.steps and config.control.planner == demo.control.planner


def test_control_runs_registered_2d_tasks() -> None:
    assert load_transfer_config(None, control={"task": "push_other_agent"}).control.task_fields == {"kind": "push_other_agent", "steps": 10}
    ablation = load_transfer_config(None, control={"task": {"kind": "push_other_agent", "exclusion_mask": False}, "steps": 8})
    assert ablation.control.task_name == "push_other_agent"
    assert ablation.control.task_fields == {"kind": "push_other_agent", "exclusion_mask": False, "steps": 8}


@pytest.mark.parametrize(
    ("task", "message"),
    [
        ("pick_place", (r"control.task: task 'pick_place' takes 5-D actions, but the control section plans 2-D \(dx, dy\) actions: "
                        r"give a task with 2-D actions \(push, push_other_agent\); pick-and-place runs in the pick_place section")),
        ("pushh", r"control.task.kind: unknown task kind 'pushh'; installed task kinds: .*push_other_agent"),
        ({"kind": "push_other_agent", "standoff": 0.01}, r"control.task.standoff"),
        ({"kind": "push_other_agent", "colour": "red"}, r"control.task.colour"),
        ({"kind": "push", "steps": 4}, r"give the task's actions per episode as control.steps"),
    ],
)
def test_control_refuses_other_tasks_by_name(task, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        load_transfer_config(None, control={"task": task})


def test_paper_figures_name_controllers() -> None:
    with pytest.raises(ValueError, match=r"paper gives figures for \['RA/Pixel'\], which are not among the controllers"):
        load_transfer_config(None, control={"paper": {"RA/Pixel": "0/5"}})


def test_paired_rows_name_the_task(tmp_path: Path) -> None:
    def row(name: str, controller: str, successes: list[bool]) -> dict:
        folder = tmp_path / name
        folder.mkdir()
        for seed, ok in enumerate(successes):
            episode = {"task": "push_other_agent", "seed": seed, "robot": "franka", "success": ok, "start_distance": 0.06,
                       "final_distance": 0.01 if ok else 0.05}
            (folder / f"episode-{seed:05d}.json").write_text(json.dumps(episode))
        return {"controller": controller, "robot": "franka", "task": "push_other_agent", "folder": str(folder)}

    rows = [row("a", "RA/RA", [True, True, False]), row("b", "RA/Pixel", [False, True, False])]
    assert paired_rows(rows) == [["franka", "push_other_agent", "RA/Pixel", "3", "1", "1", "0", "1", "1"]]
