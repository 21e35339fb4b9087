"""Progress bars write few lines into logs: a bar whose stderr is a file redraws at most every 30 s."""

from __future__ import annotations

import io
import sys

import pytest

from rac_core.progress import step_bar


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.mark.parametrize(("stream", "interval"), [(io.StringIO(), 30.0), (_Terminal(), 0.1)])
def test_a_step_bar_redraws_rarely_into_a_log(monkeypatch: pytest.MonkeyPatch, stream: io.StringIO, interval: float) -> None:
    monkeypatch.setattr(sys, "stderr", stream)
    with step_bar(200, True, desc="fit") as bar:
        for _ in range(200):
            bar.update()
    assert bar.mininterval == interval
    written = stream.getvalue()
    assert "fit" in written and "200/200" in written  # the final state is always drawn
    if interval == 30.0:
        assert written.count("\r") <= 3, written  # opening, closing: no redraw per step


def test_a_hidden_step_bar_writes_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    stream = io.StringIO()
    monkeypatch.setattr(sys, "stderr", stream)
    with step_bar(10, False) as bar:
        bar.update(10)
    assert stream.getvalue() == ""


def test_a_step_bar_in_a_log_is_not_redrawn_by_the_monitor(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    with step_bar(10, True) as bar:
        assert bar.maxinterval >= bar.mininterval == 30.0
