"""Writing files so that a failure (a full disk, a quota, a dead NFS server) never leaves a
half-written file behind, and reporting the failure as one OSError that names the file.

`write_atomic` writes under a temporary name, fsyncs and renames: readers see the old file
or the new one, never part of one; on failure the temporary file is removed. `output_error`
turns whatever a writer raised (h5py gives RuntimeError or OSError with HDF5's text) into an
`OutputWriteError`: an OSError with errno, strerror and filename set, so `sphcli run` prints
one line "FILE: No space left on device (...)" and exits 1.
"""
from __future__ import annotations

import errno as _errno
import os
import pathlib
import re


class OutputWriteError(OSError):
    """An output file could not be written (ENOSPC, EIO, EFBIG, ...); the file is left as it
    was before the failed write (its earlier frames or rows are intact)."""


_ERRNO_IN_TEXT = re.compile(r"errno\s*=\s*(\d+)")


def output_error(exc: BaseException, path, what: str) -> OutputWriteError:
    """exc (from open/write/flush, h5py included) as an OutputWriteError naming path.

    what: what was not written, e.g. "frame 17 not written". HDF5 reports a failed write()
    as text ("... errno = 28, error message = 'No space left on device' ..."); its errno is
    taken from there when the exception carries none."""
    if isinstance(exc, OutputWriteError):
        return exc
    code = getattr(exc, "errno", None)
    if not isinstance(code, int):
        m = _ERRNO_IN_TEXT.search(str(exc))
        code = int(m.group(1)) if m else _errno.EIO
    text = os.strerror(code)
    err = OutputWriteError(code, f"{text} ({what})", str(path))
    err.__cause__ = exc
    return err


def write_atomic(path, data: bytes | str, *, fsync: bool = True) -> None:
    """Replace path by data: write path.tmp, fsync, rename. On any failure the temporary
    file is removed, path is left as it was and an OutputWriteError naming path is raised."""
    path = pathlib.Path(path)
    tmp = path.with_name(path.name + ".tmp")
    if isinstance(data, str):
        data = data.encode()
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            if fsync:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as e:
        remove_quietly(tmp)
        raise output_error(e, path, "not replaced; the previous version is kept") from e


def remove_quietly(path) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass
