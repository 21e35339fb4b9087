"""``python slow_collect.py OUT [--seconds S] [--hang-after N] [--shard i/n] [--file-size-limit B]``: a real,
slow collection.

24 tiny episodes, 3 per shard (8 shards), 2 workers; every episode sleeps ``S`` seconds, and with
``--hang-after N`` every episode after the first ``N`` hangs (as a stuck simulator would). The tests
interrupt, lock out and kill it. On Ctrl-C it prints the interruption and exits with status 130.
``--file-size-limit B`` instead writes one shard of larger episodes with files limited to B bytes,
prints the ``CollectError`` and exits with status 1.
"""

from __future__ import annotations

import argparse
import resource
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from rac_core.data import (
    CollectError,
    Episode,
    SyntheticEpisodes,
    collect,
    episode_seed,
)
from rac_core.data.collect import CollectionInterrupted

MAKE = SyntheticEpisodes(length=4, image_size=(8, 6), objects=1)
BIG = SyntheticEpisodes(length=8, image_size=(64, 48), objects=1)
EPISODES, PER_SHARD = 24, 3


@dataclass(frozen=True)
class Slow:
    """Module level, so the workers can unpickle it: ``MAKE``, slowly, hanging for seeds not in ``fast``."""

    seconds: float
    fast: frozenset[int] | None = None

    def __call__(self, seed: int) -> Episode:
        time.sleep(self.seconds if self.fast is None or seed in self.fast else 3600)
        return MAKE(seed)


@dataclass(frozen=True)
class LimitsFileSize:
    """Makes its worker process unable to write files beyond ``limit`` bytes (RLIMIT_FSIZE), then makes ``BIG`` episodes."""

    limit: int

    def __call__(self, seed: int) -> Episode:
        soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
        if soft != self.limit:
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit then fails with EFBIG
            resource.setrlimit(resource.RLIMIT_FSIZE, (self.limit, hard))
        return BIG(seed)


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("out", type=Path)
    parser.add_argument("--seconds", type=float, default=0.3)
    parser.add_argument("--hang-after", type=int, default=None)
    parser.add_argument("--shard", default="0/1")
    parser.add_argument("--file-size-limit", type=int, default=None)
    args = parser.parse_args()
    # As `rac collect` in a terminal: Ctrl-C interrupts even when the tests run as a background job,
    # which starts its children with SIGINT ignored.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    if args.file_size_limit is not None:
        try:
            collect(LimitsFileSize(args.file_size_limit), 6, args.out, episodes_per_shard=6, workers=1, progress=False)
        except CollectError as exc:
            print(f"CollectError: {exc}", flush=True)
            return 1
        return 0
    fast = None if args.hang_after is None else frozenset(episode_seed(0, i) for i in range(args.hang_after))
    index, count = (int(v) for v in args.shard.split("/"))
    try:
        result = collect(Slow(args.seconds, fast), EPISODES, args.out, episodes_per_shard=PER_SHARD, workers=2,
                         shard=(index, count), progress=False)
    except CollectionInterrupted as exc:
        print(f"{exc} [finished={exc.finished} total={exc.total}]", flush=True)
        return 130
    print(f"wrote {len(result.written)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
