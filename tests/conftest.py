from __future__ import annotations

from pathlib import Path
from typing import Iterator

import pytest
import torch

# Tiny models run fastest on one thread, and stay fast when other jobs share the cores.
_ONE_THREAD_DIRS = ("training", "world_models", "experiments")


@pytest.fixture()
def one_thread() -> Iterator[None]:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(autouse=True)
def fixed_threads() -> Iterator[None]:
    """No test leaves an automatic thread count behind for the next one to retune mid-run."""
    from rac_core import threads

    yield
    threads.reset()


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    here = Path(__file__).parent
    for item in items:
        path = Path(str(item.path))
        if path.is_relative_to(here) and path.relative_to(here).parts[0] in _ONE_THREAD_DIRS:
            item.fixturenames.insert(0, "one_thread")
