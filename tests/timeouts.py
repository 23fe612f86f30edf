"""Time limits for the tests' subprocesses and polling loops.

They only guard against a hang: a test never asserts on how long something took. A loaded
machine (CI on 2 shared cores, a cold numba cache compiling every model combination) can be
several times slower than a quiet one, so every limit is the quiet-machine figure times
SPHCLI_TEST_TIMEOUT_SCALE (default 3); raise it further on a very slow machine.
"""
import os


def _scale() -> float:
    raw = os.environ.get("SPHCLI_TEST_TIMEOUT_SCALE", "3")
    try:
        value = float(raw)
    except ValueError:
        raise ValueError(f"SPHCLI_TEST_TIMEOUT_SCALE={raw!r}: expected a positive number") \
            from None
    if not value > 0:
        raise ValueError(f"SPHCLI_TEST_TIMEOUT_SCALE={raw!r}: expected a positive number")
    return value


SCALE = _scale()


def scaled(seconds: float) -> float:
    """A limit of `seconds` on a quiet machine, scaled for this one."""
    return seconds * SCALE
