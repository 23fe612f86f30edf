"""The sweep's progress on stderr: members done / failed / running, elapsed time and ETA.

On a terminal one line is redrawn in place, with a line above it for each member that ends;
elsewhere (a log file, CI) only the per-member lines are written. The ETA weighs members by
their estimated particle-steps (from `sphcli check`), so that one fine member is not taken
for as quick as a coarse one.
"""
from __future__ import annotations

import datetime as _dt
import sys
import time

from sphcli.sweep.summary import OK


def _clock(seconds: float) -> str:
    return str(_dt.timedelta(seconds=int(max(seconds, 0))))


class Progress:
    def __init__(self, costs: dict[str, float], enabled: bool, stream=None):
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = enabled and self.stream.isatty()
        self.costs = dict(costs)  # estimated particle-steps; 0 for an invalid member
        self.total = len(costs)
        self.start = time.perf_counter()
        self.done = self.reused = 0
        self.failed = self.interrupted = 0
        self.running: set[str] = set()
        self.drawn = 0.0  # when the line was last drawn
        self.cost_done = 0.0  # of members run by this sweep (not reused ones)
        self.cost_left = sum(self.costs.values())

    def _eta(self) -> str:
        elapsed = time.perf_counter() - self.start
        if self.cost_done <= 0 or elapsed <= 0:
            return "--"
        return _clock(self.cost_left * elapsed / self.cost_done)

    def _status(self) -> str:
        pending = self.total - self.done - len(self.running)
        stopped = f", {self.interrupted} interrupted" if self.interrupted else ""
        return (f"{self.done}/{self.total} done, {self.failed} failed{stopped}, "
                f"{len(self.running)} running, {pending} pending; "
                f"{_clock(time.perf_counter() - self.start)} elapsed, ETA {self._eta()}")

    def _line(self, text: str) -> None:
        if not self.enabled:
            return
        if self.tty:
            self.stream.write("\r\033[K")
        self.stream.write(text + "\n")
        self._bar()

    def _bar(self) -> None:
        if self.tty:
            self.stream.write(f"\r\033[Ksweep: {self._status()}")
            self.drawn = time.perf_counter()
        self.stream.flush()

    def tick(self) -> None:
        """Redraw the line (elapsed time, ETA) about once a second while members run."""
        if self.tty and time.perf_counter() - self.drawn >= 1.0:
            self._bar()

    def reuse(self, name: str) -> None:
        self.done += 1
        self.reused += 1
        self.cost_left -= self.costs.get(name, 0.0)

    def started(self, name: str) -> None:
        self.running.add(name)
        self._bar()

    def finished(self, name: str, status: str, wall_s: float, error: str | None) -> None:
        self.running.discard(name)
        self.done += 1
        self.failed += status == "failed"
        self.interrupted += status == "interrupted"
        cost = self.costs.get(name, 0.0)
        self.cost_left -= cost
        if status in OK:  # the rate: of work done, not given up
            self.cost_done += cost
        text = f"sweep: [{self.done}/{self.total}] {name}: {status} in {wall_s:.1f} s"
        if error:
            text += f": {error}"
        if not self.tty:
            text += f" ({self._status()})"
        self._line(text)

    def message(self, text: str) -> None:
        self._line(f"sweep: {text}")

    def close(self) -> None:
        if self.tty:
            self.stream.write("\r\033[K")
            self.stream.flush()
