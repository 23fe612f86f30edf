"""Study files: TOML that names a base case and the parameters to vary.

    case = "../dam_break_2d.toml"     # base case, relative to the study file
    threads = 1                       # numba threads of each member's run
    repeats = 1                       # runs of each combination
    metrics = ["max_speed", "max:max_compression"]   # extra diagnostics columns

    [set]                             # fixed overrides for every member
    "time.end" = 0.5

    [parameters]                      # a full grid: every combination of these lists
    "particles.dx" = [0.04, 0.02]
    "particles.kernel" = ["wendland_c2", "cubic_spline"]

    [[points]]                        # explicit points (keys varied together), each
    "particles.dx" = 0.01             # combined with every grid combination
    "output.every" = 0.01

    [cluster]                         # dask-jobqueue SLURMCluster options (--slurm)
    queue = "normal"

Keys are the dotted case keys `sphcli run --set` takes; written bare (`particles.dx = ...`)
they are TOML sub-tables, which is the same. Every problem is one ``StudyError``,
``FILE:LINE: key: message (allowed: ...)``. A parameter key the case schema does not know
is a study error; a bad *value* is not: that member fails alone when it runs.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

from sphcli.case import CaseError, load_case
from sphcli.case.load import item_key
from sphcli.case.tomltext import locate_keys, syntax_error_at
from sphcli.diagnostics import diagnostics_columns
from sphcli.textfile import TextFileError, read_text

# reduction name -> summary column suffix; a metric "max:col" gives the column col_max.
REDUCTIONS = ("end", "max", "min", "mean")
TOP_KEYS = ("case", "name", "description", "threads", "repeats", "metrics", "set",
            "parameters", "points", "cluster")


class StudyError(CaseError):
    """A problem in a study file, located by file, line and key."""


@dataclass(frozen=True)
class Metric:
    """One extra summary column: a diagnostics.csv column reduced over the frames."""

    column: str
    reduce: str = "end"

    @property
    def name(self) -> str:
        return f"{self.column}_{self.reduce}"


@dataclass(frozen=True)
class Study:
    file: str  # as given, for messages
    path: Path  # absolute
    name: str
    description: str
    case: Path  # absolute
    threads: int
    repeats: int
    metrics: tuple[Metric, ...]
    fixed: tuple[tuple[str, object], ...]  # [set]: (dotted key, value)
    grid: tuple[tuple[str, tuple], ...]  # [parameters]: (dotted key, values)
    points: tuple[tuple[tuple[str, object], ...], ...]  # [[points]]
    cluster: tuple[tuple[str, object], ...]  # [cluster], as written

    @property
    def parameter_keys(self) -> tuple[str, ...]:
        """The varied keys: grid keys in file order, then the points' keys."""
        keys = [k for k, _ in self.grid]
        for point in self.points:
            keys += [k for k, _ in point if k not in keys]
        return tuple(keys)


def frozen(value):
    """Lists as tuples and tables as read-only mappings (recursively), so that a Study is
    immutable all the way down."""
    if isinstance(value, list):
        return tuple(frozen(v) for v in value)
    if isinstance(value, dict):
        return MappingProxyType({k: frozen(v) for k, v in value.items()})
    return value


def flatten(table: dict, prefix: str = "") -> list[tuple[str, object]]:
    """{"particles": {"dx": 1}} and {"particles.dx": 1} alike -> [("particles.dx", 1)]."""
    out = []
    for key, value in table.items():
        path = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict):
            out += flatten(value, path)
        else:
            out.append((path, value))
    return out


class _Reader:
    def __init__(self, path: Path, text: str):
        self.file = str(path)
        self.lines = locate_keys(text)

    def error(self, key: str, message: str, allowed: str | None = None) -> StudyError:
        line, k = None, key
        while k and line is None:  # the key's line, else its table's
            line = self.lines.get(k)
            k = k.rpartition(".")[0]
        return StudyError(self.file, line, key, message, allowed)

    def integer(self, data: dict, key: str, default: int) -> int:
        value = data.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise self.error(key, f"expected an integer >= 1, got {value!r}", ">= 1")
        return value

    def string(self, data: dict, key: str, default: str | None) -> str:
        if key not in data and default is None:
            raise self.error(key, "missing required key")
        value = data.get(key, default)
        if not isinstance(value, str):
            raise self.error(key, f"expected a string, got {type(value).__name__}")
        return value

    def table(self, data: dict, key: str) -> dict:
        value = data.get(key, {})
        if not isinstance(value, dict):
            raise self.error(key, f"expected a table [{key}]")
        return value


def load_study(path) -> Study:
    """Read and check a study file. The base case must load (its own CaseError otherwise)."""
    path = Path(path)
    try:
        text = read_text(path, "study file")
    except OSError as exc:
        raise StudyError(str(path), None, "", f"cannot read study file: {exc.strerror}") from exc
    except TextFileError as exc:
        raise StudyError(str(path), exc.line, "", str(exc)) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        line, message = syntax_error_at(exc, text)
        raise StudyError(str(path), line, "", message) from None
    r = _Reader(path, text)
    for key in data:
        if key not in TOP_KEYS:
            raise r.error(key, "unknown key", ", ".join(TOP_KEYS))

    case_path = (path.parent / r.string(data, "case", None)).resolve()
    if not case_path.is_file():
        raise r.error("case", f"no such case file: {case_path}")
    load_case(case_path)  # a bad base case is its own CaseError

    fixed = flatten(r.table(data, "set"))
    grid = []
    for key, values in flatten(r.table(data, "parameters")):
        where = f"parameters.{key}"
        if not isinstance(values, list) or not values:
            raise r.error(where, "expected a non-empty array of values (a fixed value goes "
                          "in [set])")
        grid.append((key, frozen(values)))
    raw_points = data.get("points", [])
    if not isinstance(raw_points, list) or not all(isinstance(p, dict) for p in raw_points):
        raise r.error("points", "expected an array of tables [[points]]")
    points = []
    for i, point in enumerate(raw_points):
        items = flatten(point)
        if not items:
            raise r.error(item_key("points", i), "empty point")
        points.append(tuple((k, frozen(v)) for k, v in items))

    grid_keys = [k for k, _ in grid]
    point_keys = {k for p in points for k, _ in p}
    for i, point in enumerate(points):
        for key, _ in point:
            if key in grid_keys:
                raise r.error(f"{item_key('points', i)}.{key}",
                              "is also a grid parameter in [parameters]")
    for key, _ in fixed:
        if key in grid_keys or key in point_keys:
            raise r.error(f"set.{key}", "is also varied ([parameters] or [[points]])")
    _check_case_keys(r, case_path, fixed, grid, points)

    metrics = []
    names = diagnostics_columns(3)
    raw_metrics = data.get("metrics", [])
    if not isinstance(raw_metrics, list):
        raise r.error("metrics", "expected an array of diagnostics column names")
    for item in raw_metrics:
        reduce, _, column = item.rpartition(":") if isinstance(item, str) else ("", "", item)
        reduce = reduce or "end"
        if not isinstance(column, str) or column not in names:
            raise r.error("metrics", f"unknown diagnostics column {column!r}", ", ".join(names))
        if reduce not in REDUCTIONS:
            raise r.error("metrics", f"unknown reduction {reduce!r} in {item!r}",
                          ", ".join(f"{x}:COLUMN" for x in REDUCTIONS))
        metrics.append(Metric(column, reduce))

    cluster = r.table(data, "cluster")
    return Study(
        file=str(path), path=path.resolve(), name=r.string(data, "name", path.stem),
        description=r.string(data, "description", ""), case=case_path,
        threads=r.integer(data, "threads", 1), repeats=r.integer(data, "repeats", 1),
        metrics=tuple(dict.fromkeys(metrics)),
        fixed=tuple((k, frozen(v)) for k, v in fixed), grid=tuple(grid), points=tuple(points),
        cluster=tuple((k, frozen(v)) for k, v in cluster.items()),
    )


def _check_case_keys(r: _Reader, case_path: Path, fixed, grid, points) -> None:
    """[set] must give a valid case (it is in every member). Of the varied keys only the key
    is checked: one the case schema does not know would fail every member, while a bad
    value fails just the members that use it, when they run."""
    from sphcli.sweep.members import override

    try:
        load_case(case_path, [override(k, v) for k, v in fixed])
    except CaseError as e:
        raise r.error(f"set.{e.key}" if e.key else "set", e.message, e.allowed) from None
    trials = [(f"parameters.{k}", k, values[0]) for k, values in grid]
    trials += [(f"{item_key('points', i)}.{k}", k, v) for i, p in enumerate(points) for k, v in p]
    for where, key, value in trials:
        try:
            load_case(case_path, [override(key, value)])
        except CaseError as e:
            if e.message in KEY_ERRORS or e.message.startswith(KEY_ERRORS):
                raise r.error(where, f"{e.message} ({e.key} in {case_path.name})",
                              e.allowed) from None


# CaseError messages that depend on the key alone, not on the value.
KEY_ERRORS = ("unknown key", "is an array; index it", "is a value, not a table",
              "empty key component", "index out of range")
