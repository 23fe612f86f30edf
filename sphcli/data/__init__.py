"""Files that ship inside the package: the example cases and studies (``cases/``; the
repository's top-level ``cases`` is a link to this folder) and the validation reference data
(``reference/``, with its sources in ``reference/README.md``).

Installs are unpacked wheels, so these are plain files next to this module; the functions
below name them and fail loudly when one is missing (a broken install, never a skip)."""
from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parent


class MissingDataError(FileNotFoundError):
    """A file that should ship with sphcli is not there (a broken install or checkout)."""


def cases_dir() -> Path:
    """The shipped example cases; studies are in its ``studies/`` subfolder."""
    return _existing(ROOT / "cases")


def reference_dir() -> Path:
    """The validation reference data (Martin & Moyce 1952 tables, analytic.md)."""
    return _existing(ROOT / "reference")


def reference_file(name: str) -> Path:
    """One reference file by name, e.g. ``martin_moyce_1952_n2_2_front.csv``."""
    return _existing(reference_dir() / name)


def _existing(path: Path) -> Path:
    if not path.exists():
        raise MissingDataError(f"{path}: missing from the sphcli installation (it ships with "
                               f"the package; reinstall sphcli)")
    return path
