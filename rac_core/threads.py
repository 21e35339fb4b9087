"""How many CPU threads torch uses, chosen for the machine rac finds itself on.

rac's models are small: a training step or a planning rollout is thousands of short parallel regions.
When another process keeps a core busy, every region waits for the worker thread that has no core,
and OpenMP's spinning workers take cycles from the main thread; a ``rac train`` on a 2-core machine
ran 35x slower with torch's default 2 threads than with 1 (11 s against 0.3 s per step). So:

* the OpenMP wait policy is ``PASSIVE`` (idle workers sleep instead of spinning), set when
  ``rac_core`` is imported before torch; ``OMP_WAIT_POLICY`` in the environment takes precedence;
* the thread count is the CPUs this process may use (affinity mask and cgroup quota) less the ones
  other processes keep busy (the 1-minute load average), at least 1.

``RAC_THREADS=N`` (or ``OMP_NUM_THREADS=N``, or ``rac --threads N``) fixes the count instead.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

__all__ = ["ThreadChoice", "available_cpus", "choose_threads", "configure_threads", "set_wait_policy"]

_CGROUP_CPU_MAX = Path("/sys/fs/cgroup/cpu.max")


@dataclass(frozen=True)
class ThreadChoice:
    """A thread count and why it was chosen.

    Attributes:
        threads: torch intra-op threads.
        reason: e.g. ``"2 CPUs, load 1.1: 1 free"`` or ``"RAC_THREADS=3"``.
    """

    threads: int
    reason: str


def set_wait_policy() -> None:
    """Make OpenMP workers sleep when idle, unless the environment says otherwise.

    Takes effect only before torch (and so OpenMP) is loaded: ``rac_core`` calls it on import.
    """
    if "torch" not in sys.modules:
        os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def available_cpus(cgroup_cpu_max: Path = _CGROUP_CPU_MAX) -> int:
    """CPUs this process may run on: its affinity mask, capped by a cgroup v2 CPU quota."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cpus = os.cpu_count() or 1
    try:
        quota, period = cgroup_cpu_max.read_text().split()[:2]
        if quota != "max":
            cpus = min(cpus, max(1, math.floor(int(quota) / int(period))))
    except (OSError, ValueError):
        pass
    return max(1, cpus)


def choose_threads(cpus: int | None = None, load: float | None = None) -> ThreadChoice:
    """The thread count for ``cpus`` usable CPUs of which other processes keep ``load`` busy.

    Args:
        cpus: usable CPUs (default :func:`available_cpus`).
        load: busy CPUs (default the 1-minute load average; 0 where the system does not report it).
            Rounded to the nearest whole CPU: a briefly busy core does not cost a thread.
    """
    explicit = _explicit_threads()
    if explicit is not None:
        return explicit
    cpus = available_cpus() if cpus is None else cpus
    if load is None:
        try:
            load = os.getloadavg()[0]
        except OSError:
            load = 0.0
    free = max(1, min(cpus, cpus - round(load)))
    return ThreadChoice(free, f"{cpus} CPU(s), load {load:.1f}: {free} free")


def configure_threads(threads: int | None = None) -> ThreadChoice:
    """Set torch's intra-op thread count (``threads``, else :func:`choose_threads`); returns the choice."""
    import torch

    choice = ThreadChoice(threads, "--threads") if threads is not None else choose_threads()
    if choice.threads < 1:
        raise ValueError(f"the thread count must be at least 1, got {choice.threads} ({choice.reason})")
    torch.set_num_threads(choice.threads)
    return choice


def _explicit_threads() -> ThreadChoice | None:
    for var in ("RAC_THREADS", "OMP_NUM_THREADS"):
        raw = os.environ.get(var, "").strip()
        if not raw:
            continue
        try:
            value = int(raw)
        except ValueError:
            raise ValueError(f"{var} must be a whole number of threads, got {raw!r}") from None
        if value < 1:
            raise ValueError(f"{var} must be at least 1, got {value}")
        return ThreadChoice(value, f"{var}={value}")
    return None
