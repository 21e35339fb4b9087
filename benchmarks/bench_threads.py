"""Training speed by thread policy, on an idle machine and with one core kept busy (run by hand).

    python benchmarks/bench_threads.py                 # cpu preset, 30 timed steps per setting
    python benchmarks/bench_threads.py --append        # also add a section to benchmarks/RESULTS.md

Each setting runs in a fresh process (OpenMP reads its wait policy when torch loads) and times the
`cpu` preset's training step (batch 16 x 5 frames, forward + backward + Adam, as in
bench_world_model.py), median over the timed steps:

* torch default: one thread per CPU, OpenMP's default wait policy (spin, then sleep);
* passive, all cores: the same with ``OMP_WAIT_POLICY=PASSIVE`` (idle workers sleep at once);
* 1 thread;
* rac's choice: what ``rac_core.threads.configure_threads`` picks at that moment;
* rac's choice, busy later: chosen on the idle machine, then another process starts spinning on
  one core while the steps run, each followed by ``rac_core.threads.tick`` (checking every 2 s);
  only in the idle phase, reported in the busy columns.

"busy" runs the same settings while another process spins on one core.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "RESULTS.md"
CHOICE = "rac's choice"
SETTINGS = ("torch default", "passive, all cores", "1 thread", CHOICE, f"{CHOICE}, busy later")

_CHILD = r"""
import json, os, subprocess, sys
setting, steps = sys.argv[1], int(sys.argv[2])
sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[3])))
import torch
from rac_core import threads
from bench_world_model import preset_network, train_step_seconds
cpus = os.cpu_count() or 1
if setting.startswith("rac's choice"):
    choice = threads.configure_threads(interval=2.0)
    count, reason = choice.threads, choice.reason
else:
    count = 1 if setting == "1 thread" else cpus
    torch.set_num_threads(count)
    reason = setting
spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if setting.endswith("busy later") else None
seconds = train_step_seconds(preset_network("cpu"), torch.device("cpu"), 16, 5, steps, each_step=threads.tick)
if spinner is not None:
    spinner.kill()
    reason += f"; {torch.get_num_threads()} once the core was busy"
print(json.dumps({"seconds": seconds, "threads": count, "reason": reason, "wait": os.environ.get("OMP_WAIT_POLICY", "default")}))
"""


def run_setting(setting: str, steps: int) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "OMP_NUM_THREADS", "RAC_THREADS")}
    if setting == "passive, all cores":
        env["OMP_WAIT_POLICY"] = "PASSIVE"
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, setting, str(steps), __file__], env=env, capture_output=True, text=True, check=True
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def spinner() -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", "while True: pass"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=30, help="timed training steps per setting")
    parser.add_argument("--warmup-seconds", type=float, default=20.0, help="seconds the busy core spins before timing")
    parser.add_argument("--append", action="store_true", help="add the table to benchmarks/RESULTS.md")
    args = parser.parse_args()

    rows: dict[tuple[str, str], dict] = {}
    for load in ("idle", "busy"):
        busy = spinner() if load == "busy" else None
        try:
            if busy is not None:
                time.sleep(args.warmup_seconds)
            for setting in SETTINGS:
                if load == "busy" and setting.endswith("busy later"):
                    continue
                rows[setting, load] = run_setting(setting, args.steps)
                r = rows[setting, load]
                print(f"{load:5s} {setting:20s} {16 / r['seconds']:7.1f} samples/s  ({r['threads']} thread(s), {r['reason']}, wait {r['wait']})", flush=True)
        finally:
            if busy is not None:
                busy.kill()
                busy.wait()

    base = {load: rows["torch default", load]["seconds"] for load in ("idle", "busy")}
    lines = [
        "| setting | idle: samples/s | idle: vs torch default | one core busy: samples/s | busy: vs torch default | busy / idle |",
        "|---|---|---|---|---|---|",
    ]
    for setting in SETTINGS:
        if setting.endswith("busy later"):  # measured with the core busy: the busy columns
            r = rows[setting, "idle"]
            lines.append(
                f"| {setting} ({r['reason']}) | - | - | {16 / r['seconds']:.1f} | {base['busy'] / r['seconds']:.2f}x "
                f"| {rows[CHOICE, 'idle']['seconds'] / r['seconds']:.2f} |"
            )
            continue
        idle, busy = rows[setting, "idle"], rows[setting, "busy"]
        lines.append(
            f"| {setting} ({idle['threads']} / {busy['threads']} threads) | {16 / idle['seconds']:.1f} | {base['idle'] / idle['seconds']:.2f}x "
            f"| {16 / busy['seconds']:.1f} | {base['busy'] / busy['seconds']:.2f}x | {idle['seconds'] / busy['seconds']:.2f} |"
        )
    table = "\n".join(lines)
    print(table)
    if args.append:
        cpu = platform.processor() or platform.machine()
        try:
            model = next(line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines() if line.startswith("model name"))
        except (OSError, StopIteration):
            model = cpu
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
        section = (
            f"\n## Training speed by thread policy\n\n"
            f"Command: `python benchmarks/bench_threads.py --append` ({time.strftime('%Y-%m-%d')}, commit {commit})\n\n"
            f"- machine: {os.cpu_count()}-core {model}; `cpu` preset training step, batch 16 x 5, median of {args.steps} steps;\n"
            f"  busy = another process spinning on one core\n\n{table}\n"
        )
        with RESULTS.open("a") as f:
            f.write(section)


if __name__ == "__main__":
    main()
