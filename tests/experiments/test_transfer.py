"""The transfer experiment end to end at toy size, through the ``rac demo`` command."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from rac_core.cli import app
from rac_core.experiments import load_transfer_config
from rac_core.world_models.checkpoints import load_checkpoint
from rac_core.world_models.svg import PRESETS

TINY = {
    "collect": {"episodes": 3, "eval_episodes": 1, "length": 8, "workers": 1},
    "train": {"steps": 2, "batch_size": 2},
    "samples": 1,
    "control": {"episodes": 1, "steps": 2, "planner": {"kind": "cem", "samples": 6, "elites": 2, "iterations": 1, "horizon": 2}},
}


def rerun_demo(config: Path, runs: Path) -> tuple[Path, dict, dict[str, bool]]:
    """Run ``rac demo`` again: the newest report's folder, its results and whether each stage was reused."""
    result = CliRunner().invoke(app, ["demo", "--config", str(config), "--runs", str(runs)])
    assert result.exit_code == 0, result.output
    latest = max((p for p in runs.iterdir() if p.is_dir() and p.name != "stages"), key=lambda p: p.name)
    results = json.loads((latest / "results.json").read_text())
    return latest, results, {stage["stage"]: stage["reused"] for stage in results["stages"]}


def test_demo_runs_end_to_end_and_a_rerun_reuses_every_stage(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(TINY))
    runs = tmp_path / "runs"
    first = CliRunner().invoke(app, ["demo", "--config", str(config), "--runs", str(runs)])
    assert first.exit_code == 0, first.output
    (report,) = [p for p in runs.iterdir() if p.is_dir() and p.name != "stages"]
    assert "RA/RA on franka push" in (runs / "RESULTS.md").read_text()
    results = json.loads((report / "results.json").read_text())
    assert [row["controller"] for row in results["control"]] == ["RA/RA", "VF+State/Pixel"]
    assert all(row["episodes"] == 1 and row["robot"] == "franka" for row in results["control"])
    assert set(results["prediction"]["sequences"]) == {"so101", "franka"}
    assert set(results["models"]) == {"RA", "VF+State"} and all(Path(p).is_file() for p in results["models"].values())
    html = (report / "report.html").read_text()
    assert "data:image/gif;base64," in html and "data:image/png;base64," in html
    assert not re.search(r'src="(?!data:)', html), "the HTML page must embed every image"
    md = (report / "report.md").read_text()
    assert "RA/RA" in md and "VF+State/Pixel" in md and "world PSNR" in md
    for link in re.findall(r"\]\((assets/[^)]+)\)", md):
        assert (report / link).is_file(), link

    newest, _, reused = rerun_demo(config, runs)
    assert newest != report
    assert reused and all(reused.values())

    # A controller that differs from RA/RA in its cost options alone gets its own row and episodes,
    # with those options in its controller; every other stage is reused.
    inpaint = {"world_model": "ra", "cost": "ra", "cost_options": {"hidden": "last_seen", "never_seen": "inpaint"}}
    controllers = [{"world_model": "ra", "cost": "ra"}, inpaint, {"world_model": "vf_state", "cost": "pixel"}]
    config.write_text(yaml.safe_dump({**TINY, "control": {**TINY["control"], "controllers": controllers}}))
    _, options, reused = rerun_demo(config, runs)
    labels = [row["controller"] for row in options["control"]]
    assert labels == ["RA/RA", "RA/RA (hidden: last_seen, never_seen: inpaint)", "VF+State/Pixel"]
    assert [name for name, was in reused.items() if not was] == ["control-franka-ra-ra+hidden=last_seen+never_seen=inpaint"]
    stage = json.loads((Path(options["control"][1]["folder"]) / "stage.json").read_text())
    assert stage["settings"]["controller"]["cost"] == {"kind": "ra", "hidden": "last_seen", "never_seen": "inpaint"}

    # The stop rule applies to every controller; without it (the paper's protocol) their episodes
    # run again, every other stage is reused.
    controller = json.loads((Path(results["control"][0]["folder"]) / "stage.json").read_text())["settings"]["controller"]
    assert controller["stop"] == {"ratio": 0.65}
    assert "stops once its observed world error is 0.65 of its largest" in md
    config.write_text(yaml.safe_dump({**TINY, "control": {**TINY["control"], "stop": None}}))
    latest, every_action, reused = rerun_demo(config, runs)
    assert sorted(name for name, was in reused.items() if not was) == ["control-franka-ra-ra", "control-franka-vf_state-pixel"]
    for row in every_action["control"]:
        assert "stop" not in json.loads((Path(row["folder"]) / "stage.json").read_text())["settings"]["controller"]
    assert "stops once" not in (latest / "report.md").read_text()
    config.write_text(yaml.safe_dump(TINY))

    # The paper's RA model, without the world memory: only the prediction table and the RA episodes change.
    config.write_text(yaml.safe_dump({**TINY, "world_memory": False}))
    _, plain, reused = rerun_demo(config, runs)
    assert set(plain["prediction"]["scores"]["world_psnr"]) == {"RA", "VF+State"} and "RA+memory" in results["prediction"]["scores"]["world_psnr"]
    assert [name for name, was in reused.items() if not was] == ["predict", "control-franka-ra-ra"]

    # Fresh instances and a robot-aware training option: the data and the VF+State model are
    # reused, the RA model is trained again, and the episodes start at the new instance seed.
    config.write_text(yaml.safe_dump({**TINY, "train": {**TINY["train"], "extra": {"inpaint_hidden": True}},
                                      "control": {**TINY["control"], "instance_seed": 7}}))
    latest, results, reused = rerun_demo(config, runs)
    assert reused["train-vf_state@so101"] and not reused["train-ra@so101"]
    assert all(reused[name] for name in reused if name.startswith("collect-"))
    assert not reused["control-franka-ra-ra"] and not reused["control-franka-vf_state-pixel"]
    for row in results["control"]:
        assert [p.name for p in Path(row["folder"]).glob("episode-*.json")] == ["episode-00007.json"]
    assert "seeds 7-7" in (latest / "report.md").read_text()
    assert load_checkpoint(results["models"]["RA"]).spec.inpaint_hidden

    # A preset whose sizes change (a new release of `cpu`) trains every model anew on the same data.
    monkeypatch.setitem(PRESETS, "cpu", {**PRESETS["cpu"], "g_dim": PRESETS["cpu"]["g_dim"] + 8})
    _, results, reused = rerun_demo(config, runs)
    assert not reused["train-vf_state@so101"] and not reused["train-ra@so101"]
    assert all(reused[name] for name in reused if name.startswith("collect-"))
    assert load_checkpoint(results["models"]["RA"]).spec.g_dim == PRESETS["cpu"]["g_dim"]


def test_controllers_must_use_trained_models() -> None:
    with pytest.raises(ValueError, match=r"world models \['vf'\] that are not in models"):
        load_transfer_config(None, control={"controllers": [{"world_model": "vf", "cost": "pixel"}]})


def test_bad_experiment_configs_name_the_field(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"models": ["ra", "svg"], "collect": {"episods": 3}}))
    result = CliRunner().invoke(app, ["experiment", "transfer", "--config", str(bad), "--runs", str(tmp_path)])
    assert result.exit_code == 1
    assert "svg" in result.output and "episods" in result.output
    missing = CliRunner().invoke(app, ["experiment", "transfer", "--config", str(tmp_path / "nope.yaml")])
    assert missing.exit_code == 1 and "nope.yaml" in missing.output


def test_variants_mixes_and_finetuning_add_rows_columns_and_controllers(tmp_path: Path) -> None:
    from rac_core.experiments import TransferConfig, run_transfer

    config = TransferConfig.model_validate(
        {
            **TINY,
            "models": ["ra"],
            "variants": [{"name": "so101-blue", "robot": "so101", "variant": {"name": "blue", "colour": [0.1, 0.2, 0.9, 1.0]}}],
            "mixes": [["so101", "ur5"]],
            "finetune": {"episodes": 5, "steps": 1},
            "control": {
                **TINY["control"],
                "controllers": [
                    {"world_model": "ra", "cost": "ra", "pretraining": ["so101", "ur5"]},
                    {"world_model": "ra", "cost": "ra", "finetuned": True},
                ],
            },
        }
    )
    results = run_transfer(config, tmp_path)
    assert set(results.models) == {"RA", "RA (so101+ur5)", "RA (+5 franka)"}
    assert list(results.prediction["sequences"]) == ["so101", "franka", "so101-blue"]
    # every robot-aware model is scored a second time filling uncovered pixels from the world memory
    assert set(results.prediction["scores"]["world_psnr"]) == set(results.models) | {f"{name}+memory" for name in results.models}
    assert [row["controller"] for row in results.control] == ["RA (so101+ur5)/RA", "RA (fine-tuned)/RA"]
    stages = {stage["stage"]: stage["folder"] for stage in results.stages}
    assert "collect-ur5-train" in stages and "collect-franka-train5" in stages and "finetune-ra@so101-franka" in stages
    for stage, model in [("control-franka-ra@so101+ur5-ra", "RA (so101+ur5)"), ("control-franka-ra+ft-ra", "RA (+5 franka)")]:
        settings = json.loads((Path(stages[stage]) / "stage.json").read_text())["settings"]
        assert settings["controller"]["world_model"]["checkpoint"] == results.models[model]
        assert settings["controller"]["world_model"]["world_memory"] is True


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"control": {"controllers": [{"world_model": "ra", "cost": "ra", "pretraining": ["ur5"]}]}}, r"not among the mixes"),
        ({"control": {"controllers": [{"world_model": "ra", "cost": "ra", "finetuned": True}]}}, r"no finetune section"),
        ({"targets": ["franka", "ur5"], "finetune": {"robots": ["franka"]}, "control": {"controllers": [{"world_model": "ra", "cost": "ra", "finetuned": True}]}},
         r"runs on \['ur5'\], which finetune.robots does not fine-tune on"),
        ({"pick_place": {"controllers": [{"world_model": "ra", "cost": "ra", "finetuned": True}]}, "finetune": {}}, r"source robots only"),
    ],
)
def test_pretrained_and_finetuned_controllers_must_have_their_models(fields: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        load_transfer_config(None, **fields)


def test_pick_place_trains_5d_models_and_runs_one_and_two_views(tmp_path: Path) -> None:
    from rac_core.experiments import TransferConfig, run_transfer
    from rac_core.experiments.transfer_report import success_rows, summary_lines, write_transfer_report

    planner = {"kind": "cem", "samples": 6, "elites": 2, "iterations": 1, "horizon": 2}
    config = TransferConfig.model_validate(
        {**TINY, "control": None, "pick_place": {"episodes": 2, "length": 8, "control_episodes": 1, "planner": planner, "gifs": False,
                                                 "robots": ["franka", "so101"],
                                                 "controllers": [{"world_model": "ra", "cost": "ra"}, {"world_model": "vf_state", "cost": "pixel", "robots": ["franka"]},
                                                                 {"world_model": "simulator", "cost": "ra", "robots": ["franka"]}]}}
    )
    results = run_transfer(config, tmp_path / "stages")
    assert {"RA (pick-and-place)", "VF+State (pick-and-place)"} <= set(results.models)
    assert [(row["robot"], row["controller"], row["views"]) for row in results.pick_place] == [
        ("franka", "RA/RA", 1), ("franka", "VF+State/Pixel", 1), ("franka", "Simulator/RA", 1),
        ("franka", "RA/RA", 2), ("franka", "VF+State/Pixel", 2), ("franka", "Simulator/RA", 2),
        ("so101", "RA/RA", 1), ("so101", "RA/RA", 2),  # the source-robot sanity rows: only the controller that asks for them
    ]
    assert all(row["episodes"] == 1 and row["lifted"] in (0, 1) for row in results.pick_place)
    stages = {stage["stage"]: stage["folder"] for stage in results.stages}
    trained = json.loads((Path(stages["train-ra@so101-pick_place"]) / "stage.json").read_text())
    assert trained["settings"]["action_dim"] == 5 and trained["settings"]["views"] == 2
    two_views = json.loads((Path(stages["control-franka-ra-ra-pick_place-2view"]) / "stage.json").read_text())["settings"]
    assert len(two_views["controller"]["cameras"]) == 2 and two_views["steps"] == 15
    assert two_views["controller"]["action"]["binary_gripper"] is True
    assert two_views["controller"]["action"]["gripper_at_deadline"] is True
    robot_term = {"ee_weight": 0.05, "yaw_weight": 0.05, "gripper_weight": 0.1}
    assert two_views["controller"]["cost"] == {"kind": "multiview", "inner": {"kind": "ra", **robot_term}}
    episode = json.loads(next(Path(stages["control-franka-ra-ra-pick_place-1view"]).glob("episode-*.json")).read_text())
    assert episode["task"] == "pick_place" and len(episode["actions"][0]) == 5

    assert success_rows(results, "pick_place")[4][0] == "VF+State/Pixel, 2 views"
    simulator = json.loads((Path(stages["control-franka-simulator-ra-pick_place-1view"]) / "stage.json").read_text())["settings"]
    assert simulator["controller"]["world_model"] == {"kind": "simulator", "action_dim": 5, "task": "pick_place"}
    assert any("pick_place, 2 view(s)" in line for line in summary_lines(results, "t"))
    md, _ = write_transfer_report(results, tmp_path / "report", "t", 1.0)
    assert "Zero-shot pick-and-place" in md.read_text() and "Paired comparisons" in md.read_text()
    assert {"success_pick_place.png", "world_psnr.png"} <= {p.name for p in (md.parent / "assets").iterdir()}


def test_paired_rows_count_the_same_instances(tmp_path: Path) -> None:
    from rac_core.experiments.transfer_report import paired_rows

    def row(name: str, controller: str, views: int, successes: list[bool]) -> dict:
        folder = tmp_path / name
        folder.mkdir()
        for seed, ok in enumerate(successes):
            episode = {"task": "pick_place", "seed": seed, "robot": "franka", "success": ok, "start_distance": 0.1, "final_distance": 0.0 if ok else 0.1}
            (folder / f"episode-{seed:05d}.json").write_text(json.dumps(episode))
        return {"controller": controller, "robot": "franka", "views": views, "folder": str(folder)}

    rows = [row("a", "RA/RA", 1, [True, True, False, True]), row("b", "VF+State/Pixel", 1, [False, True, False, False, True]),
            row("c", "VF+State/Pixel", 2, [False] * 4)]
    # instances 0-3 in both; RA/RA alone solved 0 and 3; the 2-view row is another task and is not paired
    assert paired_rows(rows) == [["franka", "pick-and-place, 1 view(s)", "VF+State/Pixel", "4", "1", "2", "0", "1", "0.5"]]


def test_bad_pick_place_sections_are_named() -> None:
    with pytest.raises(ValueError, match="views are 1"):
        load_transfer_config(None, pick_place={"views": [3]})
    with pytest.raises(ValueError, match=r"pick_place uses world models \['vf'\]"):
        load_transfer_config(None, pick_place={"controllers": [{"world_model": "vf", "cost": "pixel"}]})
    with pytest.raises(ValueError, match=r"pick_place.robots \['ur5'\] are not among the targets \['franka'\] or the source \['so101'\]"):
        load_transfer_config(None, pick_place={"robots": ["ur5"]})
    assert load_transfer_config(None, pick_place={"robots": ["franka", "so101"]}).pick_place.robots == ["franka", "so101"]  # the source row
    with pytest.raises(ValueError, match=r"pick_place.controllers.1.robots \['ur5'\] are not among pick_place.robots \['franka'\]"):
        load_transfer_config(None, pick_place={"controllers": [{"world_model": "ra", "cost": "ra"}, {"world_model": "ra", "cost": "pixel", "robots": ["ur5"]}]})
    with pytest.raises(ValueError, match=r"pick_place.view_cost.kind: cost 'ra' takes no inner cost"):
        load_transfer_config(None, pick_place={"view_cost": {"kind": "ra"}})
    with pytest.raises(ValueError, match=r"view_cost takes no inner cost"):
        load_transfer_config(None, pick_place={"view_cost": {"kind": "multiview", "inner": {"kind": "ra"}}})
    with pytest.raises(ValueError, match=r"pick_place.view_cost.kind: .*'multi_view'"):
        load_transfer_config(None, pick_place={"view_cost": {"kind": "multi_view"}})
    with pytest.raises(ValueError, match=r"pick_place.view_cost.reduce"):
        load_transfer_config(None, pick_place={"view_cost": {"kind": "multiview", "reduce": "median"}})
    assert load_transfer_config(None, pick_place={"view_cost": {"kind": "multiview", "reduce": "sum"}}).pick_place.view_cost["reduce"] == "sum"
    with pytest.raises(ValueError, match=r"control.controllers.0.robots"):
        load_transfer_config(None, control={"robots": ["franka"], "controllers": [{"world_model": "ra", "cost": "ra", "robots": ["so101"]}]})


def test_the_cyclegan_baseline_trains_a_translator_and_plans_through_it(tmp_path: Path) -> None:
    from rac_core.experiments import TransferConfig, run_transfer
    from rac_core.experiments.transfer_report import write_transfer_report

    config = TransferConfig.model_validate(
        {
            **TINY,
            "models": ["vf_state"],
            "cyclegan": {"episodes": 2, "train": {"steps": 2, "ngf": 4, "ndf": 4, "blocks": 1, "val_fraction": 0.5}},
            "control": {**TINY["control"], "controllers": [{"world_model": "cyclegan", "cost": "pixel"}]},
        }
    )
    results = run_transfer(config, tmp_path)
    (row,) = results.control
    assert row["controller"] == "CycleGAN/Pixel" and row["episodes"] == 1
    assert row["translator"]["target_episodes"] == 2 and row["translator"]["target_frames"] == 16
    stages = {stage["stage"]: stage["folder"] for stage in results.stages}
    assert "collect-franka-train2" in stages and "train-cyclegan-franka" in stages
    world_model = json.loads((Path(stages["control-franka-cyclegan-pixel"]) / "stage.json").read_text())["settings"]["controller"]["world_model"]
    assert world_model["kind"] == "cyclegan" and world_model["translator"] == row["translator"]["checkpoint"]
    assert world_model["world_model"] == {"kind": "vf_state", "action_dim": 2, "checkpoint": results.models["VF+State"]}
    folder = tmp_path / "report"
    write_transfer_report(results, folder, "tiny", minutes=1.0)
    assert "CycleGAN/Pixel on franka (push): its translator saw 16 franka frames (2 episodes)" in (folder / "report.md").read_text()


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({}, r"a cyclegan controller needs the cyclegan section"),
        ({"cyclegan": {}, "models": ["ra"]}, r"plans with the source VF\+State model; add vf_state to models"),
        ({"cyclegan": {}, "source": ["so101", "ur5"]}, r"translates into one source robot's look"),
        ({"cyclegan": {"train": {"seed": 3}}}, r"come from the experiment's seed"),
        ({"cyclegan": {"train": {"ngf": 0}}}, r"cyclegan.train.*ngf"),
    ],
)
def test_bad_cyclegan_sections_are_named(fields: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        load_transfer_config(None, control={"controllers": [{"world_model": "cyclegan", "cost": "pixel"}]}, **fields)


def test_the_cyclegan_baseline_picks_and_places_through_a_grasping_scene_translator(tmp_path: Path) -> None:
    from rac_core.experiments import TransferConfig, run_transfer
    from rac_core.experiments.transfer_report import write_transfer_report

    planner = {"kind": "cem", "samples": 6, "elites": 2, "iterations": 1, "horizon": 2}
    config = TransferConfig.model_validate(
        {**TINY, "control": None, "cyclegan": {"episodes": 2, "train": {"steps": 1, "ngf": 4, "ndf": 4, "blocks": 1, "val_fraction": 0.5}},
         "pick_place": {"episodes": 2, "length": 8, "control_episodes": 1, "planner": planner, "gifs": False,
                        "controllers": [{"world_model": "cyclegan", "cost": "pixel"}]}}
    )
    results = run_transfer(config, tmp_path / "stages")
    assert [(row["controller"], row["views"]) for row in results.pick_place] == [("CycleGAN/Pixel", 1), ("CycleGAN/Pixel", 2)]
    assert "VF+State (pick-and-place)" in results.models and "CycleGAN (pick-and-place)" not in results.models
    stages = {stage["stage"]: stage["folder"] for stage in results.stages}
    assert {"collect-franka-pick_place2", "train-cyclegan-franka-pick_place", "train-vf_state@so101-pick_place"} <= set(stages)
    two_views = json.loads((Path(stages["control-franka-cyclegan-pixel-pick_place-2view"]) / "stage.json").read_text())["settings"]["controller"]
    assert two_views["world_model"]["kind"] == "cyclegan" and two_views["world_model"]["action_dim"] == 5
    assert two_views["world_model"]["world_model"] == {"kind": "vf_state", "action_dim": 5, "checkpoint": results.models["VF+State (pick-and-place)"]}
    md, _ = write_transfer_report(results, tmp_path / "report", "t", 1.0)
    assert md.read_text().count("its translator saw") == 1  # one translator for both view counts
