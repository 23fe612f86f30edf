"""Where compiled code is kept, and what happens when that place cannot be written.

Two caches: sphcli's generated pass modules ($SPHCLI_CACHE_DIR, else $XDG_CACHE_HOME/sphcli,
else ~/.cache/sphcli; see sphcli.compile) and numba's compiled functions (numba's own
search: $NUMBA_CACHE_DIR, the package's __pycache__ folders, then ~/.cache/numba). When a
home directory or cache folder cannot be written (a read-only or missing HOME in a batch
job or container), numba's search finds no place at import time and raises, and sphcli's
folder fails at the first run. Both fall back here to one folder under the system's
temporary directory, and the first compile of a run logs ONE warning naming the paths
that failed (``warn_if_fallback``), instead of a traceback or an error blamed on the run
directory.
"""
from __future__ import annotations

import logging
import os
import stat
import tempfile
from pathlib import Path

_log = logging.getLogger(__name__)

# The modules of sphcli that hold cache=True functions, one per folder numba would cache
# in-tree (the generated pass modules live in sphcli's own cache folder, checked there).
_JITTED_MODULE_FILES = ("grid.py", "physics/eos.py", "bodies/collide.py",
                        "geometry/polygon.py", "geometry/mesh.py")

_failures: list[tuple[str, str]] = []  # (path, why), in the order found
_resolved: dict[str, Path] = {}  # preferred sphcli cache path -> the one used
_fallback_root: Path | None = None
_warned = False


def preferred_sphcli_cache() -> Path:
    """$SPHCLI_CACHE_DIR, else $XDG_CACHE_HOME/sphcli, else ~/.cache/sphcli."""
    root = os.environ.get("SPHCLI_CACHE_DIR")
    if root:
        return Path(root)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "sphcli"


def _writable(path: Path) -> str | None:
    """None if `path` is (made) a writable folder, else why not (the way numba probes)."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
    except OSError as e:
        return e.strerror or str(e)
    return None


def fallback_root() -> Path:
    """A folder of this user's under the temporary directory: the same one every run (so
    that the fallback cache still serves later runs), unless it is not safely ours, then a
    fresh one."""
    global _fallback_root
    if _fallback_root is None:
        root = Path(tempfile.gettempdir()) / f"sphcli-cache-{os.getuid()}"
        try:
            root.mkdir(mode=0o700, exist_ok=True)
            st = root.lstat()
            # Someone else's folder, or one others may write, could serve planted code.
            safe = (stat.S_ISDIR(st.st_mode) and st.st_uid == os.getuid()
                    and not st.st_mode & (stat.S_IWGRP | stat.S_IWOTH))
        except OSError:
            safe = False
        _fallback_root = root if safe else Path(tempfile.mkdtemp(prefix="sphcli-cache-"))
    return _fallback_root


def sphcli_cache() -> Path:
    """The folder of sphcli's generated pass modules: the preferred one if it can be
    written, else <fallback root>/sphcli (recorded for the warning)."""
    preferred = preferred_sphcli_cache()
    key = str(preferred)
    if key not in _resolved:
        why = _writable(preferred)
        if why is None:
            _resolved[key] = preferred
        else:
            _failures.append((key, why))
            _resolved[key] = fallback_root() / "sphcli"
            _resolved[key].mkdir(parents=True, exist_ok=True)
    return _resolved[key]


def _numba_can_cache(py_file: str) -> bool:
    """Whether numba's own locator search finds a writable place for functions of
    `py_file` (the search numba runs when it decorates a cache=True function, which raises
    when it finds none)."""
    from numba.core import caching

    def probe():  # a function "of" py_file: the locators read only its line number
        pass

    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
    if impl is None:  # a numba whose internals moved: let it search as it does
        return True
    return any(cls.from_function(probe, py_file) is not None
               for cls in impl._locator_classes)


def configure_numba() -> None:
    """Point numba at <fallback root>/numba when it could not cache sphcli's functions
    anywhere. Runs at `import sphcli`, before any jitted module is imported. A locator
    list of the user's own ($NUMBA_CACHE_LOCATOR_CLASSES) is left alone."""
    import numba
    from numba.misc.appdirs import AppDirs

    if os.environ.get("NUMBA_CACHE_LOCATOR_CLASSES") or numba.config.DISABLE_JIT:
        return
    package = Path(__file__).resolve().parent
    files = [str(package / f) for f in _JITTED_MODULE_FILES]
    if all(_numba_can_cache(f) for f in files):
        return
    tried = [p for p in (os.environ.get("NUMBA_CACHE_DIR"),) if p]
    tried += [str(Path(f).parent / "__pycache__") for f in files if not _numba_can_cache(f)]
    tried.append(AppDirs(appname="numba", appauthor=False).user_cache_dir)
    target = fallback_root() / "numba"
    target.mkdir(parents=True, exist_ok=True)
    _failures.append((", ".join(dict.fromkeys(tried)), "not writable"))
    # numba reads config.CACHE_DIR when it decorates each function; the environment
    # variable carries it to worker processes (numba re-reads it on reload_config).
    numba.config.CACHE_DIR = str(target)
    os.environ["NUMBA_CACHE_DIR"] = str(target)


def warn_if_fallback() -> bool:
    """Log one warning (once per process) naming the cache paths that could not be
    written and the temporary folder used instead. Returns whether there was one."""
    global _warned
    sphcli_cache()
    if not _failures or _warned:
        return bool(_failures)
    _warned = True
    failed = "; ".join(f"{path} ({why})" for path, why in _failures)
    _log.warning("cannot write the compile cache %s: using %s instead (compiled code kept "
                 "there may be cleared with the temporary files; set SPHCLI_CACHE_DIR and "
                 "NUMBA_CACHE_DIR to a writable folder to keep it)", failed, fallback_root())
    return True
