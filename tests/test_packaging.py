"""Each plugin is its own distribution: installing one pulls in rac-core and registers its kinds."""

from __future__ import annotations

import json
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def build_wheels(out: Path, *projects: Path) -> dict[str, Path]:
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(out), *map(str, projects)],
        check=True,
        capture_output=True,
    )
    return {p.name.split("-")[0]: p for p in out.glob("*.whl")}


def test_installing_a_robot_plugin_pulls_in_rac_core(tmp_path: Path) -> None:
    wheels = build_wheels(tmp_path / "wheels", REPO, REPO / "plugins" / "robots" / "franka")
    with zipfile.ZipFile(wheels["rac_robot_franka"]) as whl:
        dist_info = next(n for n in whl.namelist() if n.endswith(".dist-info/entry_points.txt"))
        assert "[rac]" in whl.read(dist_info).decode() and "franka = rac_robot_franka" in whl.read(dist_info).decode()

    env = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True).create(env)
    report = tmp_path / "report.json"
    subprocess.run(
        [str(env / "bin" / "pip"), "install", "-q", "--dry-run", "--report", str(report),
         "--find-links", str(tmp_path / "wheels"), "rac-robot-franka"],
        check=True,
        capture_output=True,
    )
    resolved = {item["metadata"]["name"]: item["download_info"]["url"] for item in json.loads(report.read_text())["install"]}
    assert resolved["rac-core"].startswith("file://") and resolved["rac-core"].endswith(wheels["rac_core"].name)
    assert {"torch", "mujoco", "pluggy", "pydantic"} <= resolved.keys()
