"""How many CPU threads torch uses, chosen for the machine rac finds itself on, and kept right.

rac's models are small: a training step or a planning rollout is thousands of short parallel
regions, and each region waits for its slowest thread. When another process keeps a core busy, the
thread that has no core stalls every region: on a 2-core machine with one core busy, a `cpu`-preset
training step ran 13x slower with torch's 2 threads than on the idle machine, while 1 thread ran as
fast as on the idle machine (benchmarks/RESULTS.md, "Training speed by thread policy"). On an idle
machine 2 threads are 1.4x faster than 1. So the count follows the free cores:

* at start, the CPUs this process may use (affinity mask, cgroup quota) less those other processes
  keep busy, sampled from ``/proc/stat`` over 0.2 s (the load average would count rac's own recent
  work, e.g. the stage that just finished), at least 1;
* during long runs (training steps, planning steps) :func:`tick` measures the other processes' use
  since the last check, every 20 s, and changes the count when it changes.

``RAC_THREADS=N`` (or ``OMP_NUM_THREADS=N``, or ``rac --threads N``) fixes the count instead. The
OpenMP wait policy is left as it is: ``OMP_WAIT_POLICY=PASSIVE`` rescued 2 threads on the busy
machine (6x) but halved their speed on the idle one, and with the count following the free cores
the busy case does not arise.
"""

from __future__ import annotations

import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

__all__ = ["ThreadChoice", "available_cpus", "other_load", "choose_threads", "configure_threads", "tick", "reset"]

_CGROUP_CPU_MAX = Path("/sys/fs/cgroup/cpu.max")
_PROC_STAT = Path("/proc/stat")
TICK_SECONDS = 20.0
"""How often :func:`tick` re-measures the other processes' load."""
_SAMPLE_SECONDS = 0.2

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ThreadChoice:
    """A thread count and why it was chosen.

    Attributes:
        threads: torch intra-op threads.
        reason: e.g. ``"2 CPU(s), 1.0 busy with other work: 1 free"`` or ``"RAC_THREADS=3"``.
        adaptive: whether :func:`tick` may change it (not for an explicit count).
    """

    threads: int
    reason: str
    adaptive: bool = False


def available_cpus(cgroup_cpu_max: Path = _CGROUP_CPU_MAX) -> int:
    """CPUs this process may run on: its affinity mask, capped by a cgroup v2 CPU quota."""
    cpus = len(_affinity())
    try:
        quota, period = cgroup_cpu_max.read_text().split()[:2]
        if quota != "max":
            cpus = min(cpus, max(1, math.floor(int(quota) / int(period))))
    except (OSError, ValueError):
        pass
    return max(1, cpus)


def _affinity() -> set[int]:
    try:
        return os.sched_getaffinity(0)
    except AttributeError:  # not Linux
        return set(range(os.cpu_count() or 1))


class _LoadMeter:
    """CPU time spent on this process's CPUs by other processes, from ``/proc/stat`` deltas.

    Only the affinity CPUs' lines are read, so a process pinned to some cores of a big machine sees
    those cores. Where ``/proc/stat`` is missing (not Linux) the others' load reads as 0.
    """

    def __init__(self, stat_file: Path = _PROC_STAT) -> None:
        self.stat_file = stat_file
        self.cpus = {f"cpu{i}" for i in _affinity()}
        self._last = self._sample()

    def _sample(self) -> tuple[float, float, float] | None:
        """(wall seconds, busy CPU-seconds of our CPUs, this process's CPU seconds)."""
        try:
            lines = self.stat_file.read_text().splitlines()
        except OSError:
            return None
        busy = 0
        for line in lines:
            fields = line.split()
            if fields and fields[0] in self.cpus:
                values = [int(v) for v in fields[1:9]]  # user nice system idle iowait irq softirq steal
                busy += sum(values) - values[3] - values[4]
        own = os.times()
        return time.monotonic(), busy / os.sysconf("SC_CLK_TCK"), own.user + own.system

    def others(self) -> float:
        """Cores other processes kept busy since the previous call (or construction), >= 0."""
        now = self._sample()
        last, self._last = self._last, now
        if now is None or last is None or now[0] <= last[0]:
            return 0.0
        wall = now[0] - last[0]
        return max(0.0, ((now[1] - last[1]) - (now[2] - last[2])) / wall)


def other_load(seconds: float = _SAMPLE_SECONDS, stat_file: Path = _PROC_STAT) -> float:
    """Cores other processes keep busy, sampled over ``seconds`` (this process sleeps meanwhile)."""
    meter = _LoadMeter(stat_file)
    time.sleep(seconds)
    return meter.others()


def _free(cpus: int, busy: float) -> int:
    """Free cores: a core at least half busy with other work counts as taken, at least 1 is left."""
    return max(1, min(cpus, cpus - math.floor(busy + 0.5)))


def choose_threads(cpus: int | None = None, load: float | None = None) -> ThreadChoice:
    """The thread count for ``cpus`` usable CPUs of which other processes keep ``load`` busy.

    Args:
        cpus: usable CPUs (default :func:`available_cpus`).
        load: cores busy with other work (default :func:`other_load`).
    """
    explicit = _explicit_threads()
    if explicit is not None:
        return explicit
    cpus = available_cpus() if cpus is None else cpus
    load = other_load() if load is None else load
    free = _free(cpus, load)
    return ThreadChoice(free, f"{cpus} CPU(s), {load:.1f} busy with other work: {free} free", adaptive=True)


class _Governor:
    """Keeps an adaptive thread count in line with the free cores (see :func:`tick`)."""

    def __init__(self, cpus: int, threads: int, interval: float) -> None:
        self.cpus, self.threads, self.interval = cpus, threads, interval
        self.meter = _LoadMeter()
        self.checked = time.monotonic()

    def tick(self) -> int | None:
        """The new thread count if it changed, else None; measures at most every ``interval`` s."""
        if time.monotonic() - self.checked < self.interval:
            return None
        self.checked = time.monotonic()
        free = _free(self.cpus, self.meter.others())
        if free == self.threads:
            return None
        import torch

        torch.set_num_threads(free)
        self.threads = free
        return free


_governor: _Governor | None = None


def configure_threads(threads: int | None = None, interval: float = TICK_SECONDS) -> ThreadChoice:
    """Set torch's intra-op thread count (``threads``, else :func:`choose_threads`); returns the choice.

    An automatic choice is kept up to date by :func:`tick` from then on; an explicit one is fixed.
    """
    import torch

    global _governor
    choice = ThreadChoice(threads, "--threads") if threads is not None else choose_threads()
    if choice.threads < 1:
        raise ValueError(f"the thread count must be at least 1, got {choice.threads} ({choice.reason})")
    torch.set_num_threads(choice.threads)
    _governor = _Governor(available_cpus(), choice.threads, interval) if choice.adaptive else None
    return choice


def tick() -> None:
    """Call between steps of long work: follows the free cores if the count was chosen automatically.

    Cheap (a clock read) between checks; a check reads ``/proc/stat`` once. Does nothing unless
    :func:`configure_threads` made an automatic choice.
    """
    if _governor is None:
        return
    changed = _governor.tick()
    if changed is not None:
        log.info("torch threads: %d (other work on this machine changed)", changed)


def reset() -> None:
    """Stop following the free cores: :func:`tick` does nothing until the next automatic choice."""
    global _governor
    _governor = None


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
