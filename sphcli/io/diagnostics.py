"""Per-step diagnostics (energies, time step, ...) as a CSV file, flushed row by row so a
crashed or running simulation leaves a readable file."""

from __future__ import annotations

import csv
import pathlib

import numpy as np

from .atomic import output_error
from .read import read_csv


def cut_lines(path, keep: int, header: str | None = None) -> None:
    """Cut a text file back to its first `keep` lines (a header and rows, each ending in a
    newline; a line a killed writer left unfinished goes too). ValueError if it holds fewer
    complete lines, or if `header` is given and the first line is not it."""
    path = pathlib.Path(path)
    with open(path, "rb+") as fh:
        data = fh.read()
        end, lines = 0, 0
        while lines < keep:
            nl = data.find(b"\n", end)
            if nl < 0:
                raise ValueError(f"{path}: holds {lines} complete lines, the checkpoint "
                                 f"needs {keep}")
            end, lines = nl + 1, lines + 1
        if header is not None and data.split(b"\n", 1)[0].rstrip(b"\r").decode() != header:
            raise ValueError(f"{path}: its header is not {header!r}")
        fh.truncate(end)


class DiagnosticsCSV:
    def __init__(self, path, columns: list[str], keep: int | None = None):
        """keep: append after the header and the first `keep` rows of an existing file
        (a resumed run; the later rows go), instead of starting a new one."""
        if not columns or len(set(columns)) != len(columns):
            raise ValueError(f"columns must be non-empty and unique: {columns}")
        self.path = pathlib.Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.columns = list(columns)
        if keep is not None:
            cut_lines(self.path, keep + 1, ",".join(self.columns))
        self._file = open(self.path, "w" if keep is None else "a", newline="",
                          buffering=1)  # line-buffered
        self._csv = csv.writer(self._file, lineterminator="\n")
        if keep is None:
            self._csv.writerow(self.columns)

    def write(self, row: dict) -> None:
        """Append one row; missing columns are left empty, unknown keys are an error."""
        if self._file is None:
            raise ValueError("DiagnosticsCSV is closed")
        unknown = row.keys() - set(self.columns)
        if unknown:
            raise KeyError(f"unknown diagnostics columns: {sorted(unknown)}")
        try:
            self._csv.writerow([_fmt(row.get(c, "")) for c in self.columns])
        except OSError as e:
            raise output_error(e, self.path, "row not written") from e

    def close(self) -> None:
        if self._file is not None:
            f, self._file = self._file, None
            try:
                f.close()
            except OSError as e:
                raise output_error(e, self.path, "last row not written") from e

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _fmt(v) -> str:
    if isinstance(v, (float, np.floating)):
        return repr(float(v))  # shortest string that round-trips
    if isinstance(v, (np.integer, np.bool_)):
        return str(v.item())
    return str(v)


def read_diagnostics(path) -> dict[str, np.ndarray]:
    """diagnostics.csv as columns: sphcli.io.read.read_csv (int64 if every value is an
    integer, else float64, else str; empty cells NaN in numeric columns)."""
    return read_csv(path)
