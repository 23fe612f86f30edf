"""Reading the small text files a user hands sphcli (case and study files, motion
schedules): regular files only, with a size cap, as UTF-8, every problem one message that
names the file.

A case file given by mistake as a binary file, a file in another encoding (Latin-1), a
device (``/dev/zero``, ``/dev/stdin``) or a huge file must not give a traceback or an
unbounded read: ``read_text`` refuses each with a ``TextFileError`` whose message says what
the file is and what is wanted; the loaders turn it into their own error (exit code 2).
"""
from __future__ import annotations

import os
import stat
from pathlib import Path

# Case and study files are a few kB; a motion schedule of a million rows is about 40 MB.
CASE_LIMIT = 4 * 2**20
SCHEDULE_LIMIT = 64 * 2**20

_BOM = b"\xef\xbb\xbf"


class TextFileError(ValueError):
    """A file that cannot be read as the text it should be. ``str()`` is the reason, without
    the file's name (the caller's error names it); ``line`` the line it is on, if any."""

    def __init__(self, message: str, line: int | None = None):
        super().__init__(message)
        self.line = line


def _size_text(n: int) -> str:
    return f"{n / 2**20:g} MiB" if n >= 2**20 else f"{n} bytes"


def read_text(path, what: str = "file", limit: int = CASE_LIMIT) -> str:
    """The UTF-8 text of a regular file of at most ``limit`` bytes (a leading UTF-8 byte
    order mark is dropped). Raises OSError when it cannot be opened or read, TextFileError
    when it is not a regular file, is too big, is binary (holds NUL bytes) or is not UTF-8.
    ``what`` names the kind of file in the messages ("case file")."""
    path = Path(path)
    # O_NONBLOCK: opening a FIFO with no writer must not hang before fstat says what it is.
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fh.fileno())
        if not stat.S_ISREG(st.st_mode):
            kind = ("a directory" if stat.S_ISDIR(st.st_mode)
                    else "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)
                    else "a pipe" if stat.S_ISFIFO(st.st_mode)
                    else "a socket" if stat.S_ISSOCK(st.st_mode) else "not a plain file")
            raise TextFileError(f"not a regular file ({kind}): a {what} must be a text file")
        if st.st_size > limit:
            raise TextFileError(f"too large for a {what} ({_size_text(st.st_size)}; at most "
                                f"{_size_text(limit)})")
        data = fh.read(limit + 1)  # a file that grows meanwhile is still read boundedly
    if len(data) > limit:
        raise TextFileError(f"too large for a {what} (more than {_size_text(limit)})")
    if data.startswith(_BOM):
        data = data[len(_BOM):]
    if b"\0" in data:
        line = data.count(b"\n", 0, data.index(b"\0")) + 1
        raise TextFileError(f"a binary file, not a text {what} (it holds NUL bytes)", line)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        col = e.start - (data.rfind(b"\n", 0, e.start) + 1) + 1
        raise TextFileError(f"not UTF-8 text: byte 0x{data[e.start]:02x} in column {col} "
                            f"(save the {what} as UTF-8)", line) from None
