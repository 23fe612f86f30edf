"""One member: a plain `sphcli run` in a subprocess of its own, so that a member that fails,
crashes or is killed (even by SIGKILL or a segfault) never takes the others down.

Its stdout and stderr go to ``sweep.log`` in its run directory (a name `sphcli run
--overwrite` leaves alone); the log's last lines are the error message of a failed member.
The sweep's own record of the member (exit code, wall time, error) is ``member.json`` there.
On Linux each member is asked to get SIGTERM when the process that started it dies, so that
killing a sweep (or a Dask worker) with SIGKILL leaves no orphan runs behind: they stop
cleanly, run.json saying "interrupted".
"""
from __future__ import annotations

import ctypes
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from sphcli.sweep.metrics import collect
from sphcli.sweep.study import Metric
from sphcli.sweep.summary import write_atomic

LOG = "sweep.log"
RECORD = "member.json"
ERROR_LINES = 5  # lines of the log's tail kept as a failed member's error
EXIT_INVALID = 2
EXIT_INTERRUPTED = 130


@dataclass(frozen=True)
class Task:
    """Everything a worker needs to run one member (picklable, for Dask)."""

    name: str
    case: str  # absolute path of the base case
    run_dir: str  # absolute
    overrides: tuple[str, ...]
    threads: int
    overwrite: bool
    metrics: tuple[Metric, ...] = ()
    threading_layer: str | None = None  # the member's --threading-layer (None: its default)
    resume: bool = False  # carry the member's run on from its checkpoint (run --resume)

    def command(self) -> list[str]:
        layer = ([] if self.threading_layer is None
                 else ["--threading-layer", self.threading_layer])
        if self.resume:
            return [sys.executable, "-m", "sphcli", "run", "--resume", self.run_dir,
                    "--threads", str(self.threads), "--quiet", *layer]
        cmd = [sys.executable, "-m", "sphcli", "run", self.case, "--out", self.run_dir,
               "--threads", str(self.threads), "--quiet"]
        for item in self.overrides:
            cmd += ["--set", item]
        return cmd + layer + (["--overwrite"] if self.overwrite else [])

    def env(self) -> dict[str, str]:
        """numba's pool and any OpenMP sized to the member's threads: a member never starts
        more threads than the study gives it."""
        env = dict(os.environ)
        env.update(NUMBA_NUM_THREADS=str(self.threads), OMP_NUM_THREADS=str(self.threads))
        return env


def _parent_death_signal():
    """A preexec function: SIGTERM to the child when its parent dies (Linux prctl), and
    exit at once if the parent is already gone. None elsewhere."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl  # looked up before fork
    except (OSError, AttributeError):
        return None
    parent = os.getpid()

    def preexec():
        prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG
        if os.getppid() != parent:
            os._exit(EXIT_INTERRUPTED)

    return preexec


def start(task: Task) -> subprocess.Popen:
    run_dir = Path(task.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / RECORD).unlink(missing_ok=True)
    with open(run_dir / LOG, "wb") as log:
        return subprocess.Popen(task.command(), env=task.env(), stdin=subprocess.DEVNULL,
                                stdout=log, stderr=subprocess.STDOUT,
                                preexec_fn=_parent_death_signal())


def _error(task: Task, code: int) -> str | None:
    if code == 0:
        return None
    try:
        lines = (Path(task.run_dir) / LOG).read_text(errors="replace").strip().splitlines()
    except OSError:
        lines = []
    tail = " | ".join(line.strip() for line in lines[-ERROR_LINES:] if line.strip())
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return f"killed by {name}" + (f": {tail}" if tail else "")
    return tail or f"exit code {code}"


def status_of(code: int, run_status: str | None) -> str:
    """The summary's status: completed or stopped (both fine), interrupted, or failed."""
    if code == 0:
        return "stopped" if run_status and run_status.startswith("stopped") else "completed"
    if code == EXIT_INTERRUPTED or (code < 0 and -code in (signal.SIGINT, signal.SIGTERM)):
        return "interrupted"
    return "failed"


def finish(task: Task, code: int, wall_s: float) -> dict:
    """The member's result row (without its parameters), also kept as member.json."""
    metrics = collect(Path(task.run_dir), task.metrics)
    row = {"status": status_of(code, metrics["run_status"]), "exit_code": code,
           "wall_time_s": wall_s, **metrics, "error": _error(task, code)}
    record = {"task": asdict(task), "result": row, "command": task.command()}
    write_atomic(Path(task.run_dir) / RECORD, json.dumps(record, indent=2, default=str) + "\n")
    return row


def run_member(task: Task) -> dict:
    """Run one member to its end and return its result row (what a Dask worker executes)."""
    t0 = time.perf_counter()
    proc = start(task)
    try:
        code = proc.wait()
    except BaseException:
        proc.terminate()
        code = proc.wait()
        raise
    return finish(task, code, time.perf_counter() - t0)


def read_record(run_dir: Path) -> dict | None:
    try:
        return json.loads((Path(run_dir) / RECORD).read_text())
    except (OSError, ValueError):
        return None
