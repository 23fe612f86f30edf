"""The run directory's lock: one writer at a time, and a way to tell a live run from a dead one.

`RunLock(run_dir)` holds RUN_DIR/.lock with fcntl.flock (an advisory lock the kernel
releases when the process ends, however it ends, kill -9 included) and writes who holds it
into the file: pid, host, start time and command, as JSON. A second writer gets `RunLocked`
naming the first. `lock_state(run_dir)` says, without taking the lock for longer than a
probe, whether a writer is alive: a lock file that can be flocked belongs to a dead one.

    with RunLock(run_dir):          # raises RunLocked if another process writes there
        ...                         # run, resume, clean the directory

flock works between the processes of one machine and, on Linux, over NFS (emulated with
byte-range locks); a run directory on a file system without locks is not protected.
"""
from __future__ import annotations

import datetime as _dt
import errno
import fcntl
import json
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

LOCK_FILE = ".lock"
# A reader (`sphcli info`) may hold the lock for a moment to probe it: a writer retries
# for this long before it gives up.
ACQUIRE_WAIT_S = 0.5


class RunLocked(Exception):
    """The run directory is being written by another live process (holder says which)."""

    def __init__(self, run_dir: Path, holder: dict):
        self.run_dir = Path(run_dir)
        self.holder = holder
        super().__init__(f"{run_dir}: another sphcli is writing this run directory "
                         f"({describe_holder(holder)}); wait for it to end, stop it, or "
                         f"choose another directory with -o")


def describe_holder(holder: dict) -> str:
    """'process 1234 on host, started 2026-12-17T09:10:00+00:00: sphcli run case.toml'."""
    if not holder:
        return "a process that has not said who it is yet"
    text = f"process {holder.get('pid', '?')} on {holder.get('host', '?')}"
    if holder.get("started"):
        text += f", started {holder['started']}"
    cmd = holder.get("command")
    if cmd:
        text += ": " + (" ".join(map(str, cmd)) if isinstance(cmd, list) else str(cmd))
    return text


def read_holder(path: Path) -> dict:
    """The JSON a lock file holds ({} if empty or unreadable: a writer between open and
    write, or an older file)."""
    try:
        data = json.loads(Path(path).read_text() or "{}")
    except (OSError, ValueError, UnicodeDecodeError):
        return {}
    return data if isinstance(data, dict) else {}


class RunLock:
    """An exclusive flock on RUN_DIR/.lock for as long as it is held (a context manager).

    The directory is created if missing. acquire() raises RunLocked if a live process holds
    the lock. release() removes the file (while still holding the lock: a process that
    opened the old file sees it unlinked and tries again), so a clean end leaves no .lock;
    a killed writer leaves its .lock, unlocked, for `sphcli info` to report."""

    def __init__(self, run_dir, command: list[str] | None = None):
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / LOCK_FILE
        self.command = list(sys.argv if command is None else command)
        self._fd: int | None = None
        self.holder: dict = {}

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> RunLock:
        if self._fd is not None:
            return self
        self.run_dir.mkdir(parents=True, exist_ok=True)
        deadline = time.monotonic() + ACQUIRE_WAIT_S
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as e:
                os.close(fd)
                if e.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise
                if time.monotonic() < deadline:
                    time.sleep(0.05)
                    continue
                raise RunLocked(self.run_dir, read_holder(self.path)) from None
            if _same_file(fd, self.path):
                break
            os.close(fd)  # the holder removed it as we opened it: lock the new one
        self._fd = fd
        self.holder = {"pid": os.getpid(), "host": platform.node(),
                       "started": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                       "command": self.command}
        data = (json.dumps(self.holder) + "\n").encode()
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, data, 0)
        except OSError:
            pass  # a full disk: the lock holds all the same, only the message is poorer
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            os.unlink(self.path)
        except OSError:
            pass
        fcntl.flock(self._fd, fcntl.LOCK_UN)
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _same_file(fd: int, path: Path) -> bool:
    try:
        a, b = os.fstat(fd), os.stat(path)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


@dataclass(frozen=True)
class LockState:
    """What the lock file says about the run directory's writer.

    state: "alive" (a process holds the lock), "dead" (a lock file nobody holds: its
    writer was killed or crashed), "none" (no lock file: no writer since the run ended
    cleanly, or a run of an sphcli before locks)."""

    state: str
    holder: dict

    @property
    def alive(self) -> bool:
        return self.state == "alive"


def lock_state(run_dir) -> LockState:
    """Probe RUN_DIR/.lock: a shared flock taken and let go at once (a writer starting
    meanwhile waits for it, ACQUIRE_WAIT_S). Never removes or changes the file."""
    path = Path(run_dir) / LOCK_FILE
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        return LockState("none", {})
    try:
        holder = read_holder(path)
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError as e:
            if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                return LockState("alive", holder)
            raise
        fcntl.flock(fd, fcntl.LOCK_UN)
        return LockState("dead", holder)
    finally:
        os.close(fd)
