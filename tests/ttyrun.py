"""Run an sphcli command with stderr on a pseudo-terminal (for the progress displays that
only draw on a terminal) and return what it wrote there."""
from __future__ import annotations

import os
import pty
import subprocess
import sys

from timeouts import scaled


def run_on_tty(args, timeout: float = 120) -> str:
    """stderr of `python -m sphcli.cli ARGS` on a terminal; asserts exit 0."""
    master, slave = pty.openpty()
    try:
        p = subprocess.Popen([sys.executable, "-m", "sphcli.cli", *map(str, args)],
                             stdout=subprocess.DEVNULL, stderr=slave, stdin=subprocess.DEVNULL)
        os.close(slave)
        chunks = []
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # EIO: the child closed the terminal
                break
            if not data:
                break
            chunks.append(data)
        assert p.wait(timeout=scaled(timeout)) == 0
    finally:
        os.close(master)
    return b"".join(chunks).decode(errors="replace")
