"""Where a run's messages go: stderr at the level the CLI chose, RUN_DIR/run.log, and the
progress display (a bar on a terminal, a plain line every N seconds elsewhere).

Every sphcli module logs through `logging.getLogger(__name__)` (loggers under "sphcli");
only this module adds handlers, and each one only for the duration of a command or a run,
so that a process running many (a validation suite, tests) keeps no handler behind:

- `stderr_logging(level)`: the CLI's handler on stderr (-q WARNING, default INFO, -v DEBUG).
  Messages print bare, as `click.echo` did; warnings and errors get a "sphcli: warning:"
  prefix.
- `run_logging(run_dir, level)`: RUN_DIR/run.log for one run, timestamped, at INFO (DEBUG
  with -v) whatever stderr's level, so a quiet batch run still leaves its log.
- `Progress`: the terminal bar (redrawn in place) and the periodic progress lines. The
  lines are log records of "sphcli.progress" at INFO, so they reach run.log too; while the
  bar is on, stderr leaves them out (the bar shows the same).
"""
from __future__ import annotations

import contextlib
import datetime as _dt
import logging
import math
import os
import sys
import time
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path

ROOT = "sphcli"
LOG_FILE = "run.log"
PROGRESS_EVERY_ENV = "SPHCLI_PROGRESS_EVERY"
DEFAULT_PROGRESS_EVERY = 30.0  # s of wall time between progress lines off a terminal
FILE_FORMAT = "%(asctime)s %(levelname)-7s %(message)s"

log = logging.getLogger(__name__)
progress_log = logging.getLogger(f"{ROOT}.progress")


def level_of(quiet: bool, verbose: bool) -> int:
    """The stderr level of the CLI's -q / -v flags."""
    return logging.WARNING if quiet else logging.DEBUG if verbose else logging.INFO


class _Bar:
    """The terminal progress bar's state that the stderr handler needs: whether a bar line
    is drawn (a message then starts on a fresh line)."""

    drawn = False

    @classmethod
    def end_line(cls, stream) -> None:
        if cls.drawn:
            stream.write("\n")
            cls.drawn = False


class StderrHandler(logging.Handler):
    """Writes to whatever sys.stderr is at the time (click's test runner swaps it)."""

    def __init__(self, level: int):
        super().__init__(level)
        self.setFormatter(_StderrFormatter())
        self.addFilter(lambda r: not getattr(r, "bar_shown", False))

    def emit(self, record: logging.LogRecord) -> None:
        try:
            msg = self.format(record)
            stream = sys.stderr
            _Bar.end_line(stream)
            stream.write(msg + "\n")
            stream.flush()
        except Exception:  # noqa: BLE001 - logging must never break the run
            self.handleError(record)


class _StderrFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        msg = super().format(record)
        if record.levelno >= logging.WARNING:
            return f"sphcli: {record.levelname.lower()}: {msg}"
        return msg


class _CallbackHandler(logging.Handler):
    """Hands each message to a function (run_case's `log=` argument)."""

    def __init__(self, fn: Callable[[str], None], level: int = logging.INFO):
        super().__init__(level)
        self.fn = fn
        self.addFilter(lambda r: not getattr(r, "bar_shown", False))

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.fn(self.format(record))
        except Exception:  # noqa: BLE001
            self.handleError(record)


@contextlib.contextmanager
def _handler(handler: logging.Handler) -> Iterator[logging.Handler]:
    """The handler on the "sphcli" logger, and the logger's level low enough for it, until
    the block ends (then both as they were)."""
    root = logging.getLogger(ROOT)
    old_level = root.level
    if root.level == logging.NOTSET or root.level > handler.level:
        root.setLevel(handler.level)
    root.addHandler(handler)
    try:
        yield handler
    finally:
        root.removeHandler(handler)
        handler.close()
        root.setLevel(old_level)


def stderr_logging(level: int):
    """Context: sphcli's messages at `level` and above on stderr (the CLI's)."""
    return _handler(StderrHandler(level))


def callback_logging(fn: Callable[[str], None] | None, level: int = logging.INFO):
    """Context: each message at `level` and above also handed to fn (nothing if None)."""
    if fn is None:
        return contextlib.nullcontext()
    return _handler(_CallbackHandler(fn, level))


class _RunLogHandler(logging.FileHandler):
    """RUN_DIR/run.log. A write that fails (a full disk) is said once on stderr and the file
    given up, instead of logging's traceback per message; the run's own error says more."""

    def handleError(self, record):
        if self.stream is not None:
            exc = sys.exc_info()[1]
            why = getattr(exc, "strerror", None) or exc
            sys.stderr.write(f"sphcli: warning: {self.baseFilename}: {why}; the rest of the "
                             f"run's messages are not in it\n")
            try:
                self.stream.close()
            except OSError:
                pass
            self.stream = None
            self.setLevel(logging.CRITICAL + 1)  # nothing more to this file

    def flush(self):
        try:
            super().flush()
        except OSError:
            pass

    def close(self):
        try:
            super().close()
        except OSError:
            self.stream = None


@contextlib.contextmanager
def run_logging(run_dir: Path, level: int = logging.INFO,
                append: bool = False) -> Iterator[logging.Handler]:
    """Context: RUN_DIR/run.log receives sphcli's messages at `level` and above, and the
    Python warnings (numpy's, say) shown meanwhile. The warnings are shown as before too:
    they reach only this file's handler, not the other handlers of the "sphcli" logger.
    append: add to an existing run.log (a resumed run) instead of starting it anew."""
    h = _RunLogHandler(Path(run_dir) / LOG_FILE, mode="a" if append else "w",
                       encoding="utf-8")
    h.setLevel(level)
    h.setFormatter(logging.Formatter(FILE_FORMAT, datefmt="%Y-%m-%d %H:%M:%S"))
    shown = warnings.showwarning

    def showwarning(message, category, filename, lineno, file=None, line=None):
        shown(message, category, filename, lineno, file, line)
        text = warnings.formatwarning(message, category, filename, lineno, line).rstrip()
        h.handle(logging.makeLogRecord({"name": "py.warnings", "levelno": logging.WARNING,
                                        "levelname": "WARNING", "msg": text}))

    with _handler(h):
        warnings.showwarning = showwarning
        try:
            yield h
        finally:
            if warnings.showwarning is showwarning:
                warnings.showwarning = shown


def progress_every_default() -> float:
    """SPHCLI_PROGRESS_EVERY (seconds) if set, else 30 s; a bad value is a ValueError
    naming the variable."""
    text = os.environ.get(PROGRESS_EVERY_ENV, "").strip()
    if not text:
        return DEFAULT_PROGRESS_EVERY
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{PROGRESS_EVERY_ENV}={text!r}: expected a number of seconds > 0")
    return v


def _hms(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "--:--:--"
    return str(_dt.timedelta(seconds=int(seconds)))


class Progress:
    """Simulated time, share done, steps/s and ETA: a bar on stderr redrawn at most 4 times
    a second when `bar` is on (stderr a terminal), and a log line every `every` seconds of
    wall time either way (on stderr only without the bar; in run.log always)."""

    def __init__(self, t_end: float, bar: bool, every: float = DEFAULT_PROGRESS_EVERY):
        self.t_end = t_end
        self.bar = bar
        self.every = every
        self.restart(0.0, 0)

    def restart(self, t: float, steps: int) -> None:
        """Measure rates and the ETA from here (after setup and compilation)."""
        self.start = time.perf_counter()
        self.t0 = t
        self.steps0 = steps
        self.last_bar = 0.0
        self.last_line = self.start

    def _numbers(self, t: float, steps: int, now: float):
        el = now - self.start
        frac = min(t / self.t_end, 1.0) if self.t_end > 0 else 1.0
        done = (t - self.t0) / (self.t_end - self.t0) if self.t_end > self.t0 else 1.0
        eta = el * (1.0 - done) / done if done > 0 else math.inf
        rate = (steps - self.steps0) / el if el > 0 else 0.0
        return frac, rate, eta

    def update(self, t: float, steps: int, force: bool = False) -> None:
        now = time.perf_counter()
        if self.bar and (force or now - self.last_bar >= 0.25):
            self.last_bar = now
            frac, rate, eta = self._numbers(t, steps, now)
            bar = "#" * int(24 * frac)
            sys.stderr.write(f"\r t {t:9.4f}/{self.t_end:g} s [{bar:<24}] {100 * frac:5.1f}%  "
                             f"{rate:7.1f} steps/s  ETA {_hms(eta)} ")
            sys.stderr.flush()
            _Bar.drawn = True
        if now - self.last_line >= self.every:
            self.last_line = now
            self.line(t, steps, now)

    def line(self, t: float, steps: int, now: float | None = None) -> None:
        """One plain progress line (for a batch log: no carriage returns)."""
        now = time.perf_counter() if now is None else now
        frac, rate, eta = self._numbers(t, steps, now)
        progress_log.info("progress: t = %.6g / %g s (%.1f %%), step %d, %.1f steps/s, "
                          "ETA %s", t, self.t_end, 100 * frac, steps, rate, _hms(eta),
                          extra={"bar_shown": self.bar})

    def close(self) -> None:
        if self.bar:
            _Bar.end_line(sys.stderr)
            sys.stderr.flush()
