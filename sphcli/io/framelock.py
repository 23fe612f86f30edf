"""Readers never see a frame half-written: the writer holds an exclusive flock on the HDF5
file while it appends a frame; sphcli's readers hold a shared one while they read (reading()),
and so does HDF5's own file locking, which any other reader takes by default (h5py, ParaView:
they fail to open the file during the milliseconds a frame takes, instead of reading it torn).

Without it a reader that opens the file while a frame is being appended can read the new
B-tree nodes against the old superblock and fail ("addr overflow", seen in `sphcli export` of
a live run) or read garbage. HDF5's SWMR mode would serve too, but it fixes the file format
to one no ParaView before 5.12 reads and forbids new datasets after the start.

The writer waits for a reader only briefly: a viewer may keep the file open (and its shared
lock held) for as long as it shows it, and a run must never stall for a viewer. After one
wait that timed out it stops waiting, until it gets the lock again.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import logging
import os
import time

WAIT_S = 2.0  # how long a frame waits for readers to finish before it is written anyway
READ_WAIT_S = 60.0  # how long a reader waits for a frame to be written (ms, normally)
POLL_S = 0.002
_BUSY = (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK)
_NO_FLOCK = (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL)


class FrameBeingWritten(OSError):
    """A writer held its frame lock longer than a reader waits (stopped or stuck)."""


@contextlib.contextmanager
def reading(path, wait_s: float | None = None):
    """Hold a shared lock on path while the caller reads it (open it with locking=False:
    this lock is the one that counts, whatever HDF5_USE_FILE_LOCKING says)."""
    wait_s = READ_WAIT_S if wait_s is None else wait_s
    fd = os.open(path, os.O_RDONLY)
    try:
        deadline = time.monotonic() + wait_s
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
                break
            except OSError as e:
                if e.errno in _NO_FLOCK:
                    break
                if e.errno not in _BUSY:
                    raise
            if time.monotonic() >= deadline:
                raise FrameBeingWritten(
                    errno.EAGAIN, f"a frame has been in writing for over {wait_s:g} s "
                    f"(is the writing run stopped, or its file system stuck?)", str(path))
            time.sleep(POLL_S)
        yield
    finally:
        os.close(fd)


class FrameLock:
    """The exclusive lock one writer takes on its file around each frame."""

    def __init__(self, path, wait_s: float | None = None):
        self.path = path
        self.wait_s = WAIT_S if wait_s is None else wait_s
        self._patient = True  # False after a wait timed out: try once per frame
        self.unlocked_frames = 0  # frames written while a reader held the file (for tests)

    @contextlib.contextmanager
    def writing(self):
        fd = os.open(self.path, os.O_RDONLY)
        try:
            held = self._acquire(fd)
            if not held:
                self.unlocked_frames += 1
            yield held
        finally:
            os.close(fd)  # releases the flock

    def _acquire(self, fd: int) -> bool:
        deadline = time.monotonic() + (self.wait_s if self._patient else 0.0)
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as e:
                if e.errno in _NO_FLOCK:
                    return True  # a file system without flock: nothing to exclude with
                if e.errno not in _BUSY:
                    raise
            else:
                self._patient = True
                return True
            if time.monotonic() >= deadline:
                if self._patient:
                    logging.getLogger(__name__).warning(
                        f"{self.path}: another program holds the file open (a viewer?); "
                        f"frames are written while it has it open, and it may read one "
                        f"half-written (reload it to see them whole)")
                self._patient = False
                return False
            time.sleep(POLL_S)
