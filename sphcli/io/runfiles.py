"""Which files in a run directory sphcli wrote: what `sphcli run --overwrite` removes.

Files are recognised by name: the top-level names a run writes (TOP_FILES, and their
".tmp" staging names), and inside the folders a run or `sphcli export` writes into, the
names their writers produce (FOLDERS: vtu/particles_NNNNNN.vtu, bodies/NAME_NNNNNN.vtu, a
body's .pvd carrying sphcli's comment, geometry/block_N.vtu, export/'s formats). Anything
else, a user's notes in vtu/ or a folder of their own, is never removed; a folder goes only
once it is empty.
"""
from __future__ import annotations

import re
import shutil
from pathlib import Path

from sphcli.case.load import CASE_HEADER  # noqa: F401 - re-exported
from sphcli.geometry.fill import GEOMETRY_DIR

from .bodies import BODY_DIR
from .export import EXPORT_DIR, STAGING_PREFIX
from .formats import FORMATS
from .lock import LOCK_FILE
from .vtu import VTU_DIR

PVD_SIGNATURE = b"<!-- sphcli run:"  # the comment write_pvd puts in every .pvd it writes
_FRAME_VTU = r"particles_\d{6}\.vtu(\.tmp)?"


def _glob_regex(pattern: str) -> str:
    return re.escape(pattern).replace(r"\*", r"[^/]*")


# folder (relative to the run directory) -> regular expressions of the names sphcli writes
# there (matched against the whole name); "pvd" marks .pvd files that must carry
# PVD_SIGNATURE to count as sphcli's.
FOLDERS: dict[str, tuple[str, ...]] = {
    VTU_DIR: (_FRAME_VTU,),
    GEOMETRY_DIR: (r"block_\d+\.vtu(\.tmp)?",),
    BODY_DIR: (r".+_\d{6}\.vtu(\.tmp)?", "pvd"),
    f"{EXPORT_DIR}/{VTU_DIR}": (_FRAME_VTU,),
    "surface": (r"surface_\d{6}\.vtu(\.tmp)?",),  # sphcli.surface.writer's VTU_DIR, frames
    EXPORT_DIR: tuple(_glob_regex(p) + r"(\.tmp)?" for f in FORMATS.values() if f.derived
                      for p in f.files if "/" not in p),
}


def _ours_in(folder: Path, patterns: tuple[str, ...]) -> list[Path]:
    found = []
    for p in sorted(folder.iterdir()):
        if not p.is_file() or p.is_symlink():
            continue
        if any(pat != "pvd" and re.fullmatch(pat, p.name) for pat in patterns):
            found.append(p)
        elif "pvd" in patterns and re.fullmatch(r".+\.pvd(\.tmp)?", p.name) and _signed(p):
            found.append(p)
    return found


def _signed(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return PVD_SIGNATURE in f.read(512)
    except OSError:
        return False


def sphcli_files(run_dir: Path, top_files: tuple[str, ...]) -> list[Path]:
    """Every file (and export staging folder) in run_dir that sphcli wrote: top_files by
    name (case.toml only with CASE_HEADER or next to a run.json), then FOLDERS' names."""
    run_dir = Path(run_dir)
    found = []
    for name in top_files:
        for p in (run_dir / name, run_dir / (name + ".tmp")):
            if p.is_file() and not p.is_symlink():
                found.append(p)
    case = run_dir / "case.toml"
    if case in found and not (run_dir / "run.json").is_file() and not _case_header(case):
        found.remove(case)
    for rel, patterns in FOLDERS.items():
        folder = run_dir / rel
        if folder.is_dir() and not folder.is_symlink():
            found += _ours_in(folder, patterns)
    export = run_dir / EXPORT_DIR
    if export.is_dir():
        found += sorted(p for p in export.glob(STAGING_PREFIX + "*") if p.is_dir())
    return [p for p in found if p.name != LOCK_FILE]


def _case_header(path: Path) -> bool:
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            return f.readline() == CASE_HEADER
    except OSError:
        return False


def remove_sphcli_files(run_dir: Path, files: list[Path]) -> None:
    """Remove files (from sphcli_files), then each of FOLDERS that is left empty (deepest
    first)."""
    for p in files:
        if p.is_dir():
            shutil.rmtree(p)
        else:
            p.unlink(missing_ok=True)
    for rel in sorted(FOLDERS, key=lambda r: -r.count("/")):
        folder = Path(run_dir) / rel
        if folder.is_dir() and not folder.is_symlink() and not any(folder.iterdir()):
            folder.rmdir()
