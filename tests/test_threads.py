"""rac's choice of torch threads and OpenMP wait policy."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from rac_core.cli import app
from rac_core import threads
from rac_core.threads import available_cpus, choose_threads, configure_threads, other_load


@pytest.fixture(autouse=True)
def _no_thread_env(monkeypatch: pytest.MonkeyPatch):
    monkeypatch.delenv("RAC_THREADS", raising=False)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


@pytest.mark.parametrize(("cpus", "load", "expected"), [(2, 0.0, 2), (2, 1.0, 1), (2, 0.4, 2), (2, 0.6, 1), (2, 3.5, 1), (16, 6.2, 10), (1, 0.0, 1)])
def test_free_cpus_become_threads(cpus: int, load: float, expected: int) -> None:
    choice = choose_threads(cpus=cpus, load=load)
    assert choice.threads == expected and choice.adaptive
    assert f"{cpus} CPU(s)" in choice.reason


def test_explicit_counts_win(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    assert choose_threads(cpus=2, load=2.0).threads == 3
    monkeypatch.setenv("RAC_THREADS", "1")
    assert choose_threads(cpus=16, load=0.0) == choose_threads(cpus=16, load=0.0)
    assert choose_threads(cpus=16, load=0.0).reason == "RAC_THREADS=1"
    assert configure_threads(2).threads == 2 and torch.get_num_threads() == 2


@pytest.mark.parametrize("value", ["two", "0", "-1"])
def test_bad_env_values_are_named(monkeypatch: pytest.MonkeyPatch, value: str) -> None:
    monkeypatch.setenv("RAC_THREADS", value)
    with pytest.raises(ValueError, match=rf"RAC_THREADS must be .*{value}"):
        choose_threads()


def test_cgroup_quota_caps_the_cpus(tmp_path: Path) -> None:
    quota = tmp_path / "cpu.max"
    quota.write_text("100000 100000\n")
    assert available_cpus(quota) == 1
    quota.write_text("max 100000\n")
    assert available_cpus(quota) == len(os.sched_getaffinity(0))
    assert available_cpus(tmp_path / "missing") == len(os.sched_getaffinity(0))


@contextmanager
def spinning_core():
    """Another process keeping one core busy."""
    spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.3)  # started
        yield
    finally:
        spinner.kill()
        spinner.wait()


def test_the_others_load_is_measured_without_our_own(tmp_path: Path) -> None:
    with spinning_core():
        assert other_load(0.5) >= 0.6
        # Our own work is not the others': a busy loop here counts for nothing.
        meter = threads._LoadMeter()
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            pass
        assert meter.others() < 1.6  # the spinner's core, not ours too
    stat = tmp_path / "stat"
    stat.write_text("cpu  1 2 3 4\n")  # no per-CPU lines of ours: nothing measured
    assert other_load(0.01, stat) == 0.0
    assert other_load(0.01, tmp_path / "missing") == 0.0


@pytest.mark.skipif(available_cpus() < 2, reason="needs 2 CPUs to give one up")
def test_an_automatic_count_follows_other_work() -> None:
    cpus = available_cpus()
    choice = configure_threads(interval=0.0)
    assert choice.adaptive
    with spinning_core():
        time.sleep(0.5)
        threads.tick()
        assert torch.get_num_threads() <= cpus - 1
    configure_threads(1)  # explicit: fixed
    with spinning_core():
        threads.tick()
    assert torch.get_num_threads() == 1


def test_compute_commands_report_their_threads(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["--threads", "1", "train", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "run")])
    assert "torch threads: 1 (--threads)" in result.output
    assert torch.get_num_threads() == 1
    result = CliRunner().invoke(app, ["train", "--data", str(tmp_path), "--out", str(tmp_path / "run")], env={"RAC_THREADS": "x"})
    assert result.exit_code == 1 and "RAC_THREADS must be a whole number" in result.output
