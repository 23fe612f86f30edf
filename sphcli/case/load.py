"""Load, validate and write case files (TOML) against the schema in ``schema.py``.

Every problem is reported as one ``CaseError`` of the form
``FILE:LINE: key.path: what is wrong (allowed: ...)``.

Overrides (``--set KEY=VALUE``) use a dotted key path; VALUE is a TOML value, or a bare
string when it does not parse as TOML. Arrays are indexed with a number:
``blocks.0.lower=[0,0]`` sets the first ``[[blocks]]`` table's ``lower``, and the index
one past the end appends a new table (``blocks.1.lower=... blocks.1.upper=...``).
Errors name keys in the same syntax (``blocks.0.upper``), so a key an error names can be
passed to ``--set`` as it stands.
"""
from __future__ import annotations

import dataclasses
import itertools
import math
import tomllib
import types
import typing
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import tomli_w

from sphcli.case.schema import Case, is_table_array, unwrap_optional
from sphcli.case.tomltext import locate_keys, parse_value, syntax_error_at
from sphcli.case.tomltext import toml_repr as _show  # in every error message below
from sphcli.textfile import TextFileError, read_text


class CaseError(Exception):
    """A problem in a case file or an override, located by file, line and key path."""

    def __init__(self, file: str, line: int | None, key: str, message: str,
                 allowed: str | None = None):
        self.file = file
        self.line = line
        self.key = key
        self.message = message
        self.allowed = allowed
        super().__init__(str(self))

    def __str__(self) -> str:
        where = self.file if self.line is None else f"{self.file}:{self.line}"
        text = f"{where}: {self.key}: {self.message}" if self.key else f"{where}: {self.message}"
        if self.allowed:
            text += f" (allowed: {self.allowed})"
        return text


OVERRIDE_FILE = "--set"


# --- public API -------------------------------------------------------------------------

def load_case(path, overrides: Sequence[str] = ()) -> Case:
    """Read and validate a case file; ``overrides`` are ``KEY=VALUE`` strings."""
    path = Path(path)
    try:
        text = read_text(path, "case file")
    except OSError as exc:
        raise CaseError(str(path), None, "", f"cannot read case file: {exc.strerror}") from exc
    except TextFileError as exc:
        raise CaseError(str(path), exc.line, "", str(exc)) from None
    return load_case_text(text, file=str(path), overrides=overrides)


def load_case_text(text: str, file: str = "<string>", overrides: Sequence[str] = ()) -> Case:
    """Like ``load_case`` for TOML text; ``file`` names it in errors and gives meta.name."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        line, message = syntax_error_at(exc, text)
        raise CaseError(file, line, "", message) from None
    overridden: list[str] = []
    for item in overrides:
        overridden.extend(_apply_override(data, item))
    ctx = _Context(file, locate_keys(text), overridden)
    case = _convert_table(Case, data, "", ctx)
    base = Path(file).parent if not file.startswith("<") else Path.cwd()
    case = _check_regions(case, ctx, base)
    _check_geometry(case, ctx)
    _check_scheme(case, ctx)  # before the checks of keys the scheme refuses outright
    _check_block_pressure(case, ctx)
    case = _check_bodies(case, ctx, base)
    _check_probes(case, ctx)
    _check_density_diffusion(case, ctx)
    _check_expression_values(case, ctx)
    if not case.meta.name and not file.startswith("<"):
        case = dataclasses.replace(case, meta=dataclasses.replace(case.meta, name=Path(file).stem))
    return case


def case_to_dict(case: Case) -> dict:
    """Plain dict (lists for tuples) of a case, None values omitted."""
    return _to_plain(case)


# The first line of the case.toml a run writes (sphcli.simulation): says whose file it is, so
# that `run --overwrite` replaces it and no user's case.toml (sphcli.io.runfiles).
CASE_HEADER = "# The resolved case of this run, written by sphcli run (--overwrite replaces it).\n"


def case_to_toml(case: Case) -> str:
    """The resolved case as TOML; ``load_case_text`` gives back an equal Case."""
    return tomli_w.dumps(case_to_dict(case))


def _to_plain(obj):
    if dataclasses.is_dataclass(obj):
        out = {}
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if value is not None:
                out[f.name] = _to_plain(value)
        return out
    if isinstance(obj, tuple):
        return [_to_plain(v) for v in obj]
    return obj


# --- errors and context -----------------------------------------------------------------

def _join(path: str, name) -> str:
    """The key ``name`` (a table key, or an array index) inside ``path``: ``blocks.0.upper``,
    the syntax of --set."""
    return f"{path}.{name}" if path else str(name)


def item_key(path: str, index: int) -> str:
    """The key of an array's entry: ``item_key("blocks", 0)`` is ``blocks.0``."""
    return _join(path, index)


def _parent(path: str) -> str:
    """``a.b.2`` -> ``a.b``, ``a.b`` -> ``a``, ``a`` -> ``""``."""
    cut = path.rfind(".")
    return path[:cut] if cut > 0 else ""


def _overlaps(a: str, b: str) -> bool:
    """True when one path equals or lies inside the other."""
    def inside(x, y):
        return x == y or x.startswith(y + ".")
    return inside(a, b) or inside(b, a)


class _Context:
    def __init__(self, file: str, lines: dict[str, int], overridden: list[str]):
        self.file = file
        self.lines = lines
        self.overridden = overridden
        self.dim: int | None = None

    def line_of(self, key: str) -> int | None:
        while key:
            if key in self.lines:
                return self.lines[key]
            key = _parent(key)
        return None

    def error(self, key: str, message: str, allowed: str | None = None,
              related: Sequence[str] = ()) -> CaseError:
        for k in (key, *related):
            if any(_overlaps(k, o) for o in self.overridden):
                return CaseError(OVERRIDE_FILE, None, key, message, allowed)
        return CaseError(self.file, self.line_of(key), key, message, allowed)


# --- overrides --------------------------------------------------------------------------

def _apply_override(data: dict, item: str) -> list[str]:
    """Apply one KEY=VALUE to the parsed dict; return the paths it set or created."""
    if "=" not in item:
        raise CaseError(OVERRIDE_FILE, None, item.strip(), "expected KEY=VALUE")
    raw_key, raw_value = item.split("=", 1)
    parts = [p.strip() for p in raw_key.strip().split(".")]
    if not all(parts):
        raise CaseError(OVERRIDE_FILE, None, raw_key.strip(), "empty key component")
    value = parse_value(raw_value.strip())
    touched = []
    node, path = data, ""
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        if isinstance(node, list):
            if not part.isdigit():
                raise CaseError(OVERRIDE_FILE, None, path,
                                f"is an array; index it with a number, e.g. {path}.0")
            index = int(part)
            if index > len(node):
                raise CaseError(OVERRIDE_FILE, None, item_key(path, index), "index out of range",
                                f"0 <= index <= {len(node)}")
            path = item_key(path, index)
            if index == len(node):
                node.append(value if last else {})
                touched.append(path)
            elif last:
                node[index] = value
        elif isinstance(node, dict):
            path = _join(path, part)
            if last:
                node[part] = value
            elif part not in node:
                node[part] = [] if parts[i + 1].isdigit() else {}
                touched.append(path)
        else:
            raise CaseError(OVERRIDE_FILE, None, path, "is a value, not a table")
        if not last:
            node = node[index] if isinstance(node, list) else node[part]
    touched.append(path)
    return touched


# --- conversion and validation ----------------------------------------------------------

_TOML_TYPES = [(bool, "boolean"), (int, "integer"), (float, "float"), (str, "string"),
               (list, "array"), (dict, "table")]


def _toml_type(value) -> str:
    for py, name in _TOML_TYPES:
        if isinstance(value, py):
            return name
    return "date/time"


def _bound(x) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def range_text(meta) -> str | None:
    """The allowed range of a numeric field, e.g. ``> 0`` or ``1 <= value <= 4``."""
    lo, lo_op = meta.get("gt"), "<"
    if lo is None:
        lo, lo_op = meta.get("min"), "<="
    hi = meta.get("max")
    if lo is None and hi is None:
        return None
    if hi is None:
        return (">" if lo_op == "<" else ">=") + f" {_bound(lo)}"
    if lo is None:
        return f"<= {_bound(hi)}"
    return f"{_bound(lo)} {lo_op} value <= {_bound(hi)}"


def choices_of(meta) -> list | None:
    """The allowed values of a field (from its registry), or None when it has none. The
    registries import nothing from sphcli.case, so a failing import here is a bug and
    propagates: never a silently unchecked value."""
    choices = meta.get("choices")
    return None if choices is None else list(choices())


def _convert_table(cls, data, path: str, ctx: _Context):
    if not isinstance(data, dict):
        raise ctx.error(path, f"expected a table, got {_toml_type(data)}")
    fields = dataclasses.fields(cls)
    names = [f.name for f in fields]
    for key in data:
        if key not in names:
            raise ctx.error(_join(path, key), "unknown key", ", ".join(names))
    hints = typing.get_type_hints(cls)
    values = {}
    for f in fields:
        key = _join(path, f.name)
        tp = unwrap_optional(hints[f.name])
        if f.name not in data:
            if f.metadata.get("required"):
                kind = "table" if dataclasses.is_dataclass(tp) else "key"
                if is_table_array(tp):
                    kind = f"array of tables [[{f.name}]]"
                raise ctx.error(key, f"missing required {kind}")
            continue
        values[f.name] = _convert(tp, f.metadata, data[f.name], key, ctx)
        if path == "domain" and f.name == "dimension":
            ctx.dim = values[f.name]  # vector lengths below depend on it
    return cls(**values)


def _number_or_expression(tp) -> bool:
    """``float | str``: a number, or an expression (sphcli.expressions) in a string."""
    return (typing.get_origin(tp) in (typing.Union, types.UnionType)
            and set(typing.get_args(tp)) - {type(None)} == {float, str})


def _convert(tp, meta, value, key: str, ctx: _Context):
    if dataclasses.is_dataclass(tp):
        return _convert_table(tp, value, key, ctx)
    if _number_or_expression(tp):
        if isinstance(value, str):
            return _convert_expression(meta, value, key, ctx)
        return _convert_scalar(float, meta, value, key, ctx)
    if typing.get_origin(tp) is tuple:
        item = typing.get_args(tp)[0]
        if dataclasses.is_dataclass(item):
            return _convert_table_array(item, meta, value, key, ctx)
        if item is float or _number_or_expression(item):
            return _convert_vector(meta, value, key, ctx, _number_or_expression(item))
        if typing.get_origin(item) is tuple:  # an array of vectors
            if not isinstance(value, list) or not value:
                raise ctx.error(key, f"expected an array of arrays of numbers, got "
                                f"{_toml_type(value)}")
            return tuple(_convert_vector(meta, v, item_key(key, i), ctx)
                         for i, v in enumerate(value))
        if item is str:
            return _convert_strings(meta, value, key, ctx)
        if item is bool:
            return _convert_bools(meta, value, key, ctx)
        raise TypeError(f"unsupported schema type {tp} at {key}")
    return _convert_scalar(tp, meta, value, key, ctx)


def _convert_table_array(item, meta, value, key, ctx):
    if not isinstance(value, list):
        raise ctx.error(key, f"expected an array of tables, got {_toml_type(value)}")
    if not value and meta.get("required"):
        raise ctx.error(key, "must have at least one entry")
    return tuple(_convert_table(item, v, item_key(key, i), ctx) for i, v in enumerate(value))


def _convert_vector(meta, value, key, ctx, expressions: bool = False):
    what = "numbers or expressions (strings)" if expressions else "numbers"
    if not isinstance(value, list):
        raise ctx.error(key, f"expected an array of {what}, got {_toml_type(value)}")
    if meta.get("length") == "dim" and ctx.dim is not None and len(value) != ctx.dim:
        raise ctx.error(key, f"expected {ctx.dim} components (domain.dimension = {ctx.dim}), "
                        f"got {len(value)}", related=["domain.dimension"])
    out = []
    for i, v in enumerate(value):
        if expressions and isinstance(v, str):
            out.append(_convert_expression(meta, v, key, ctx, f"component {i}: "))
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            one = "a number or an expression (a string)" if expressions else "a number"
            raise ctx.error(key, f"component {i} must be {one}, got {_toml_type(v)}")
        if not math.isfinite(v):
            raise ctx.error(key, f"component {i} must be finite, got {v}")
        out.append(float(v))
    return tuple(out)


def _convert_bools(meta, value, key, ctx):
    if not isinstance(value, list):
        raise ctx.error(key, f"expected an array of true/false, got {_toml_type(value)}")
    if meta.get("length") == "dim" and ctx.dim is not None and len(value) != ctx.dim:
        raise ctx.error(key, f"expected {ctx.dim} components (domain.dimension = {ctx.dim}), "
                        f"got {len(value)}", related=["domain.dimension"])
    for i, v in enumerate(value):
        if not isinstance(v, bool):
            raise ctx.error(key, f"component {i} must be true or false, got {_toml_type(v)}")
    return tuple(value)


def _convert_strings(meta, value, key, ctx):
    if isinstance(value, str):
        value = [value]  # friendly for --set output.formats=vtu
    if not isinstance(value, list):
        raise ctx.error(key, f"expected an array of strings, got {_toml_type(value)}")
    allowed = choices_of(meta)
    for v in value:
        if not isinstance(v, str):
            raise ctx.error(key, f"expected an array of strings, found {_toml_type(v)}")
        _check_text(v, key, ctx)
        if allowed is not None and v not in allowed:
            raise ctx.error(key, f"invalid value {_show(v)}", ", ".join(map(str, allowed)))
    return tuple(value)


def _expression_variables(meta, dim: int | None) -> tuple[str, ...]:
    """The variables of a field's expressions: its metadata's ``expression``, "xyz" (the
    coordinates, as many as the dimension) or "t"."""
    from sphcli.expressions import TIME, coordinates

    return TIME if meta["expression"] == "t" else coordinates(dim or 3)


def _convert_expression(meta, value: str, key: str, ctx, prefix: str = "",
                        named: list | None = None) -> str:
    """Check an expression (sphcli.expressions: syntax, names, allowed constructs); the
    case keeps its text. ``named``: the field's named values, which it is not one of."""
    from sphcli.expressions import ExpressionError, compile_expression

    _check_text(value, key, ctx)
    variables = _expression_variables(meta, ctx.dim)
    try:
        compile_expression(value, variables)
    except ExpressionError as e:
        if named is not None:
            raise ctx.error(key, f"invalid value {_show(value)}: neither one of the named "
                            f"values nor an expression in {', '.join(variables)}: {e}",
                            f"{', '.join(map(str, named))}, or an expression in "
                            f"{', '.join(variables)}") from None
        raise ctx.error(key, f"{prefix}{e}", e.allowed) from None
    return value


def _check_text(value: str, key: str, ctx) -> None:
    """Strings end up in HDF5 attributes, CSV headers, file paths and C libraries, none of
    which can hold a NUL character: refuse it here rather than fail the run after writing."""
    if "\0" in value:
        raise ctx.error(key, f"a string may not contain a NUL character (\\u0000), found "
                        f"at position {value.index(chr(0))}")


def _convert_scalar(tp, meta, value, key, ctx):
    if tp is bool:
        if not isinstance(value, bool):
            raise ctx.error(key, f"expected true or false, got {_toml_type(value)}")
    elif tp is str:
        if not isinstance(value, str):
            raise ctx.error(key, f"expected a string, got {_toml_type(value)}")
        _check_text(value, key, ctx)
    elif tp is int:
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ctx.error(key, f"expected an integer, got {_toml_type(value)} {_show(value)}")
    elif tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ctx.error(key, f"expected a number, got {_toml_type(value)}")
        if not math.isfinite(value):
            raise ctx.error(key, f"must be finite, got {value}")
        value = float(value)
    else:
        raise TypeError(f"unsupported schema type {tp} at {key}")

    if tp in (int, float):
        allowed = range_text(meta)
        lo, hi, gt = meta.get("min"), meta.get("max"), meta.get("gt")
        if ((gt is not None and not value > gt) or (lo is not None and value < lo)
                or (hi is not None and value > hi)):
            bounded = [b for b in (gt, lo, hi) if b is not None]
            message = (f"must be {allowed}" if len(bounded) == 1
                       else f"{_show(value)} is out of range")
            raise ctx.error(key, message, allowed)
    allowed = choices_of(meta)
    if allowed is not None and value not in allowed:
        if meta.get("expression") and isinstance(value, str):  # a name, or an expression
            return _convert_expression(meta, value, key, ctx, named=allowed)
        raise ctx.error(key, f"invalid value {_show(value)}", ", ".join(map(str, allowed)))
    return value


def _check_geometry(case: Case, ctx: _Context) -> None:
    lo, hi = case.domain.lower, case.domain.upper
    if not all(a < b for a, b in zip(lo, hi)):
        raise ctx.error("domain.upper", f"must exceed domain.lower in every component "
                        f"(lower = {_show(lo)}, upper = {_show(hi)})", related=["domain.lower"])
    boxes = [(i, b) for i, b in enumerate(case.blocks) if b.shape == "box"]
    for i, block in boxes:
        key = item_key("blocks", i)
        if not all(a < b for a, b in zip(block.lower, block.upper)):
            raise ctx.error(f"{key}.upper", f"must exceed {key}.lower in every component "
                            f"(lower = {_show(block.lower)}, upper = {_show(block.upper)})",
                            related=[f"{key}.lower"])
        domain_keys = ["domain.lower", "domain.upper"]
        if not all(a >= b for a, b in zip(block.lower, lo)):
            raise ctx.error(f"{key}.lower", f"block lies outside the domain "
                            f"(domain.lower = {_show(lo)})", related=domain_keys)
        if not all(a <= b for a, b in zip(block.upper, hi)):
            raise ctx.error(f"{key}.upper", f"block lies outside the domain "
                            f"(domain.upper = {_show(hi)})", related=domain_keys)
    dx = case.particles.dx
    for i, block in boxes:
        key = item_key("blocks", i)
        for k, (a, b) in enumerate(zip(block.lower, block.upper)):
            if round((b - a) / dx) < 1:
                raise ctx.error(f"{key}.upper", f"the block fills no particle: it is "
                                f"{b - a:g} m thick along {'xyz'[k]}, less than dx/2 (dx = "
                                f"{dx:g} m; a block holds round(thickness / dx) sites along "
                                f"each axis)", related=[f"{key}.lower", "particles.dx"])
        for j, earlier in enumerate(case.blocks[:i]):
            if earlier.shape == "box" and earlier.subtract:
                continue  # it may leave holes this block fills
            if earlier.shape == "box" and (all(a >= b for a, b in zip(block.lower, earlier.lower))
                    and all(a <= b for a, b in zip(block.upper, earlier.upper))):
                raise ctx.error(key, f"the block fills no particle: it lies wholly inside "
                                f"{item_key('blocks', j)}, and where blocks overlap the "
                                f"earlier block fills the overlap",
                                related=[item_key("blocks", j)])
    from sphcli.containers import box_planes, container_box

    c_lo, c_hi = container_box(case)
    if not all(a < b for a, b in zip(c_lo, c_hi)):
        key = "container.upper" if case.container.upper is not None else "container.lower"
        raise ctx.error(key, f"container.upper must exceed container.lower in every component "
                        f"(lower = {_show(c_lo)}, upper = {_show(c_hi)})",
                        related=["container.lower", "container.upper"])
    cl = case.container
    if cl.slip == "free" and (cl.boundary_layers == 0 or not cl.enabled):
        raise ctx.error("container.slip", "free slip is a condition of the boundary "
                        "particles' viscous sums, and the container has none: set "
                        "container.boundary_layers > 0 (collisions alone never brake the "
                        "tangential motion)", allowed="\"no\" with boundary_layers = 0",
                        related=["container.boundary_layers", "container.enabled"])
    if cl.boundary_layers and not cl.enabled:
        raise ctx.error("container.boundary_layers", "the container is off "
                        "(container.enabled = false): it has no walls to line",
                        allowed="0 with container.enabled = false",
                        related=["container.enabled"])
    if cl.boundary_layers and any(case.domain.periodic or ()):
        raise ctx.error("container.boundary_layers", "boundary layers line every wall of "
                        "the box, and a periodic axis has none: use boundary blocks "
                        "([[blocks]] kind = \"boundary\") or a [[bodies]] container for "
                        "the walls of a periodic case", allowed="0 with domain.periodic",
                        related=["domain.periodic"])
    if case.container.enabled:
        planes = box_planes(c_lo, c_hi)
        periodic = case.domain.periodic or (False,) * len(lo)
        planes = planes[[p for p in range(planes.shape[0]) if not periodic[p // 2]]]
        for i, block in enumerate(case.blocks):
            if block.kind == "fluid" and _block_in_solid(block, dx, planes, True):
                key = item_key("blocks", i)
                raise ctx.error(key, f"the block fills no particle: it lies wholly outside "
                                f"the [container] box (lower = {_show(c_lo)}, upper = "
                                f"{_show(c_hi)}), where fluid is left out",
                                related=["container.lower", "container.upper"])


def _check_regions(case: Case, ctx: _Context, base: Path) -> Case:
    """Each block's shape and the regions it subtracts must be well formed for the
    domain's dimension (sphcli.geometry.REGION_SHAPES: keys, lengths, a simple polygon, a
    closed mesh; mesh files resolved against the case file's folder and read here, so that
    a bad one fails before any run); a shaped region must lie in the domain and fill at
    least one particle. A box without `subtract` is checked by _check_geometry."""
    from sphcli.geometry import RegionError, region_box, site_count, solid_of

    dim, dx = case.domain.dimension, case.particles.dx
    d_lo, d_hi = (np.asarray(v, dtype=np.float64) for v in (case.domain.lower,
                                                            case.domain.upper))
    blocks = []
    for i, block in enumerate(case.blocks):
        key = item_key("blocks", i)
        if block.shape == "box":
            for k in ("lower", "upper"):
                if getattr(block, k) is None:
                    raise ctx.error(f"{key}.{k}", "missing required key")
        regions = [(key, block)] + [(item_key(f"{key}.subtract", j), r)
                                    for j, r in enumerate(block.subtract)]
        resolved = []
        for rkey, r in regions:
            if r.file is not None and not Path(r.file).is_absolute():
                r = dataclasses.replace(r, file=str((base / r.file).resolve()))
            try:
                solid_of(r, dim)
            except RegionError as e:
                raise ctx.error(f"{rkey}.{e.key}", str(e), e.allowed,
                                related=[f"{rkey}.shape"]) from None
            resolved.append(r)
        block = dataclasses.replace(resolved[0], subtract=tuple(resolved[1:]))
        blocks.append(block)
        if block.kind == "boundary" and block.fill == "volume":
            raise ctx.error(f"{key}.fill", "a boundary block is filled on the lattice of its "
                            "bounding box's corner (sites lower + (k + 1/2) dx), never "
                            "shifted to fit its volume: walls stay where they are drawn, "
                            "next to the fluid", allowed='"corner" (or leave it out) for a '
                            'boundary block', related=[f"{key}.kind"])
        if block.shape == "box" and not block.subtract:
            continue
        fields = [f for f in ("lower", "centre", "axis", "vertices", "file")
                  if getattr(block, f) is not None]
        where = f"{key}.{fields[0]}"
        if block.shape != "box" and block.velocity_field == "standing_wave":
            raise ctx.error(f"{key}.velocity_field", "standing_wave is the sloshing mode of "
                            "a rectangular tank, the block's box: it needs shape = \"box\"",
                            allowed="\"none\" or \"taylor_green\" for a shaped block",
                            related=[f"{key}.shape"])
        lo, hi = region_box(block, dim)
        if block.shape != "box" and np.all(d_lo < d_hi) and (
                np.any(lo < d_lo - 1e-9 * dx) or np.any(hi > d_hi + 1e-9 * dx)):
            raise ctx.error(where, f"the {block.shape} lies outside the domain: its bounding "
                            f"box is lower = {_show(lo.tolist())}, upper = "
                            f"{_show(hi.tolist())} and the domain's lower = "
                            f"{_show(case.domain.lower)}, upper = {_show(case.domain.upper)}",
                            related=["domain.lower", "domain.upper", f"{key}.shape"])
        if site_count(block, dim, dx) == 0:
            why = ("its regions in subtract cover all of its sites" if block.subtract
                   and site_count(dataclasses.replace(block, subtract=()), dim, dx)
                   else f"no lattice site (spacing dx = {dx:g} m, from its bounding box's "
                   f"lower corner, at any offset tried) lies inside it: make it larger or "
                   f"dx smaller")
            raise ctx.error(where, f"the {block.shape} fills no particle: {why}",
                            related=[f"{key}.shape", "particles.dx"])
    return dataclasses.replace(case, blocks=tuple(blocks))


def _check_block_pressure(case: Case, ctx: _Context) -> None:
    """An initial pressure field is the fluid's (boundary particles take the pressure the
    wall pass extrapolates), and a hydrostatic one needs gravity."""
    g = case.forces.gravity
    for i, block in enumerate(case.blocks):
        if block.pressure == "none":
            continue
        key = f"{item_key('blocks', i)}.pressure"
        if block.kind != "fluid":
            raise ctx.error(key, f"an initial pressure field is for fluid blocks; this block "
                            f"is kind = {_show(block.kind)}, whose particles take the "
                            f"pressure of the fluid next to them", allowed='"none" for a '
                            'boundary block', related=[f"{item_key('blocks', i)}.kind"])
        if block.pressure == "hydrostatic" and g is not None and not any(g):
            raise ctx.error(key, "a hydrostatic start needs gravity, and forces.gravity is "
                            f"{_show(g)}: the fluid would be at rho0 throughout (set "
                            'pressure = "none")', allowed='"none" without gravity',
                            related=["forces.gravity"])


def _site_corners(block, dx: float, dim: int) -> np.ndarray:
    """The corners (2^dim, dim) of the box spanned by a block's lattice sites (of another
    shape than a box: its bounding box, which holds its sites)."""
    if block.shape != "box":
        from sphcli.geometry import region_box

        lo, hi = region_box(block, dim)
        return np.array(list(itertools.product(*zip(lo, hi))), dtype=np.float64)
    lo = np.asarray(block.lower, dtype=np.float64)
    counts = np.maximum(np.round((np.asarray(block.upper) - lo) / dx), 1)
    first, last = lo + 0.5 * dx, lo + (counts - 0.5) * dx
    return np.array(list(itertools.product(*zip(first, last))), dtype=np.float64)


def _block_in_solid(block, dx: float, planes: np.ndarray, container: bool) -> bool:
    """Whether every site of a block lies in a body's solid or within dx/2 of it (where
    sphcli.state leaves fluid out): exact for an obstacle (its solid, widened by dx/2, is
    convex, so its holding the corners of the sites' box is enough); for a container, a
    sufficient test (the sites' box outside one of its faces, moved inwards by dx/2).
    planes: rows (n, d), inside n . x >= d."""
    if planes.shape[0] == 0:
        return False
    dim = planes.shape[1] - 1
    signed = _site_corners(block, dx, dim) @ planes[:, :dim].T - planes[:, dim]  # (corners, P)
    margin = 0.499 * dx  # the same margin as sphcli.state.initial_state
    if container:
        return bool(np.any(np.all(signed < margin, axis=0)))
    return bool(np.all(signed.min(axis=1) > -margin))


def _outside_box(poly, lower, upper) -> bool:
    """Whether a convex polytope and a box share no volume: separated along an axis or by
    one of the polytope's faces (exact in 2D; in 3D, a sufficient test)."""
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    if np.any(poly.vertices.max(axis=0) <= lo) or np.any(poly.vertices.min(axis=0) >= hi):
        return True
    dim = lo.size
    corners = np.array(list(itertools.product(*zip(lo, hi))), dtype=np.float64)
    signed = corners @ poly.planes[:, :dim].T - poly.planes[:, dim]
    return bool(np.any(np.all(signed <= 0.0, axis=0)))


def _check_probes(case: Case, ctx: _Context) -> None:
    from sphcli.probes import ProbeKeyError, check_probe

    seen: dict[str, int] = {}
    lo, hi = case.domain.lower, case.domain.upper
    for i, p in enumerate(case.probes):
        key = item_key("probes", i)
        if p.name in seen:
            raise ctx.error(f"{key}.name", f"duplicate probe name {_show(p.name)} (also "
                            f"{item_key('probes', seen[p.name])})")
        seen[p.name] = i
        if not p.name or any(c in p.name for c in ",. \t\"'"):
            raise ctx.error(f"{key}.name", "must be non-empty, without spaces, commas, dots "
                            "or quotes (it names CSV columns)")
        if not all(a <= x <= b for a, x, b in zip(lo, p.position, hi)):
            raise ctx.error(f"{key}.position", f"outside the domain (lower = {_show(lo)}, "
                            f"upper = {_show(hi)})", related=["domain.lower", "domain.upper"])
        try:
            check_probe(case, p)  # the kind's own keys (sphcli.probes.PROBE_KINDS)
        except ProbeKeyError as e:
            raise ctx.error(f"{key}.{e.key}", str(e), e.allowed) from None


def _check_density_diffusion(case: Case, ctx: _Context) -> None:
    """Density diffusion is a term of continuity's d rho/dt: a summed density has none."""
    from sphcli.physics.density import DENSITY_FORMS

    dd, density = case.density_diffusion, case.particles.density
    if dd.enabled and not DENSITY_FORMS[density].continuity:
        rate = sorted(n for n, f in DENSITY_FORMS.items() if f.continuity)
        raise ctx.error("density_diffusion.enabled", f"density diffusion is a term of the "
                        f"continuity equation d rho/dt, and particles.density = "
                        f"{_show(density)} sums the density instead: set particles.density "
                        f"to {' or '.join(_show(n) for n in rate)}, or enabled = false",
                        allowed="true only with particles.density = "
                        + " or ".join(_show(n) for n in rate),
                        related=["particles.density"])


def _check_scheme(case: Case, ctx: _Context) -> None:
    """The keys the case's [solver] scheme refuses (sphcli.schemes: each scheme's rules)."""
    from sphcli.schemes import check

    check(case, ctx.error)


def _check_bodies(case: Case, ctx: _Context, base: Path) -> Case:
    """Each body's shape must be a proper convex polytope or wall (sphcli.bodies.walls)
    with the keys its shape needs, names unique, motion keys consistent; mesh and schedule
    files are resolved against the case file's folder and read here, so a bad one fails
    before any run."""
    from sphcli.bodies import SHAPE_KEYS, SHAPES, body_shape
    from sphcli.bodies.geometry import GeometryError
    from sphcli.bodies.motion import MOTIONS, MotionError
    from sphcli.bodies.walls import WallError
    from sphcli.geometry import RegionError

    dim = case.domain.dimension
    seen: dict[str, int] = {}
    bodies = []
    for i, b in enumerate(case.bodies):
        key = item_key("bodies", i)
        if b.name == "container":
            raise ctx.error(f"{key}.name", "the name \"container\" is the [container] "
                            "table's box: choose another")
        if b.name in seen:
            raise ctx.error(f"{key}.name", f"duplicate body name {_show(b.name)} (also "
                            f"{item_key('bodies', seen[b.name])})")
        seen[b.name] = i
        needs = SHAPES[b.shape].keys
        takes = needs + SHAPES[b.shape].optional
        for k in needs:
            if getattr(b, k) is None:
                raise ctx.error(f"{key}.{k}", f"missing: shape {_show(b.shape)} needs "
                                f"{' and '.join(needs)}", related=[f"{key}.shape"])
        for k in SHAPE_KEYS:
            if k not in takes and getattr(b, k) is not None:
                raise ctx.error(f"{key}.{k}", f"not used by shape {_show(b.shape)} (it "
                                f"takes {' and '.join(takes)})", related=[f"{key}.shape"])
        if b.file is not None and not Path(b.file).is_absolute():
            b = dataclasses.replace(b, file=str((base / b.file).resolve()))
        try:
            poly, wall = body_shape(b, dim)
        except GeometryError as e:
            raise ctx.error(f"{key}.{needs[0]}", str(e)) from None
        except (WallError, RegionError) as e:
            raise ctx.error(f"{key}.{e.key}", str(e), e.allowed,
                            related=[f"{key}.shape"]) from None
        if wall is not None and b.boundary_layers < 1:
            what = "a non-convex polygon" if b.shape == "polygon" else f"a {b.shape}"
            raise ctx.error(f"{key}.boundary_layers", f"{what} has no collision planes: its "
                            f"wall is made of boundary particles alone, and "
                            f"boundary_layers = 0 gives none: set boundary_layers to at "
                            f"least particles.h_over_dx (the kernel's reach)",
                            allowed=">= 1 (at least h_over_dx)", related=[f"{key}.shape"])
        if wall is not None and not wall.closed and b.motion.kind == "free":
            raise ctx.error(f"{key}.motion.kind", f"an open {b.shape} encloses no volume: it "
                            f"has no mass or inertia of its own to move freely",
                            allowed="a prescribed motion (fixed, rotation, oscillation, "
                            "translation, schedule, expression)", related=[f"{key}.shape"])
        if _outside_box(poly, case.domain.lower, case.domain.upper):
            raise ctx.error(f"{key}.{needs[0]}", f"the body lies wholly outside the domain "
                            f"(lower = {_show(case.domain.lower)}, upper = "
                            f"{_show(case.domain.upper)}); a body must start inside it or "
                            f"across its boundary", related=["domain.lower", "domain.upper"])
        for j, block in enumerate(case.blocks):
            if block.kind == "fluid" and _block_in_solid(block, case.particles.dx,
                                                         poly.planes, b.role == "container"):
                where = "inside the obstacle" if b.role == "obstacle" else "outside the container"
                raise ctx.error(item_key("blocks", j), f"the block fills no particle: it lies "
                                f"wholly {where} {key} ({_show(b.name)}), where fluid is "
                                f"left out", related=[key])
        if b.slip == "free" and b.boundary_layers == 0:
            raise ctx.error(f"{key}.slip", "free slip is a condition of the boundary "
                            "particles' viscous sums, and the body has none: set "
                            "boundary_layers > 0 (collisions alone never brake the "
                            "tangential motion)", allowed="\"no\" with boundary_layers = 0",
                            related=[f"{key}.boundary_layers"])
        m = b.motion
        mk = f"{key}.motion"
        if dim == 3 and m.axis is not None and (len(m.axis) != 3 or not any(m.axis)):
            raise ctx.error(f"{mk}.axis", "expected a non-zero vector of 3 components")
        try:
            m = MOTIONS[m.kind].check(m, dim, base)
        except MotionError as e:
            raise ctx.error(f"{mk}.{e.key}", str(e),
                            related=[f"{mk}.kind"] if e.about_kind else []) from None
        if m is not b.motion:
            b = dataclasses.replace(b, motion=m)
        del poly, wall
        bodies.append(b)
    return dataclasses.replace(case, bodies=tuple(bodies))


# Times at which a motion's expressions are checked over [0, time.end] (sampled evenly).
MOTION_SAMPLES = 10001


def _check_expression_values(case: Case, ctx: _Context) -> None:
    """The expressions are finite where they are used: a block's at its lattice sites (the
    whole box its lattice fills, before earlier blocks and bodies take their share and
    before the jitter), its pressure's density too (the inverse equation of state: it needs
    the model, and is checked when the model can be derived: else the run fails on that);
    a motion's angle, displacement and their derivatives at MOTION_SAMPLES times over
    [0, time.end]."""
    from sphcli.expressions import coordinates, field_at, first_bad, is_expression

    dx = case.particles.dx
    names = coordinates(case.domain.dimension)
    for i, b in enumerate(case.blocks):
        key = item_key("blocks", i)
        comps = [(f"{key}.velocity", f"component {k} ", v) for k, v in
                 enumerate(b.velocity or ()) if is_expression(v)]
        if b.pressure not in _pressure_names():
            comps.append((f"{key}.pressure", "", b.pressure))
        if not comps:
            continue
        p_range = [math.inf, -math.inf]
        for x in _block_chunks(b, case.domain.dimension, dx):
            for k, what, text in comps:
                values = field_at(text, x)
                j = first_bad(values)
                if j is not None:
                    at = ", ".join(f"{c} = {x[n, j]:.6g}" for n, c in enumerate(names))
                    raise ctx.error(k, f"{what}{_show(text)} is {values[j]:g} at the lattice "
                                    f"site {at}", "an expression finite over the block")
                if k.endswith("pressure") and values.size:
                    p_range = [min(p_range[0], float(values.min())),
                               max(p_range[1], float(values.max()))]
        if b.pressure not in _pressure_names() and p_range[0] <= p_range[1]:
            _check_pressure_density(case, ctx, f"{key}.pressure", b.pressure, p_range)
    for i, body in enumerate(case.bodies):
        m, key = body.motion, f"{item_key('bodies', i)}.motion"
        if m.kind != "expression":
            for name in ("angle", "displacement"):
                if getattr(m, name) is not None:
                    raise ctx.error(f"{key}.{name}", f"used by kind = \"expression\" only, "
                                    f"not by {_show(m.kind)} (it would be ignored)",
                                    related=[f"{key}.kind"])
            continue
        _check_motion_samples(m, case, ctx, key)


def _pressure_names():
    from sphcli.initial_pressure import PRESSURE_FIELDS

    return PRESSURE_FIELDS


def _block_chunks(block, dim: int, dx: float):
    from sphcli.expressions import block_chunks

    return block_chunks(block, dim, dx)


def _check_pressure_density(case: Case, ctx: _Context, key: str, text: str, p_range) -> None:
    """The density rho(p) of the inverse equation of state is finite and > 0 over the
    expression's range (it increases with p: the ends suffice)."""
    from sphcli.model import derive

    try:
        hs = derive(case).hydrostatics
    except ValueError:  # no model (e.g. c0 not derivable): `run` and `check` say why
        return
    rho = hs.density_of(np.asarray(p_range, dtype=np.float64))
    for p, r in zip(p_range, rho):
        if not (math.isfinite(r) and r > 0.0):
            raise ctx.error(key, f"{_show(text)} reaches p = {p:g} Pa, where the inverse "
                            f"equation of state ({case.fluid.eos}) gives the density {r:g}",
                            "pressures whose density is finite and > 0 (with tait, p > "
                            "-rho0 c0^2 / gamma)")


def _check_motion_samples(m, case: Case, ctx: _Context, key: str) -> None:
    from sphcli.expressions import TimeMotion, first_bad

    end = case.time.end
    t = np.linspace(0.0, end, MOTION_SAMPLES)
    tm = TimeMotion.build(m.angle, m.displacement, case.domain.dimension)
    angle, shift, rate, vel = tm.sample(t)
    checks = [("angle", "", m.angle, angle, ""), ("angle", "", m.angle, rate, "its rate d/dt ")]
    for k in range(shift.shape[0]):
        text = m.displacement[k] if m.displacement is not None else 0.0
        checks += [("displacement", f"component {k} ", text, shift[k], ""),
                   ("displacement", f"component {k} ", text, vel[k], "its rate d/dt ")]
    for name, comp, text, values, what in checks:
        j = first_bad(values)
        if j is not None:
            raise ctx.error(f"{key}.{name}", f"{comp}{_show(text)}: {what}is {values[j]:g} at "
                            f"t = {t[j]:.6g} s (checked at {MOTION_SAMPLES} times over "
                            f"[0, time.end = {end:g} s])", "an expression finite, with a "
                            "finite derivative, over the run")
