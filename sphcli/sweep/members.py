"""A study's members: the grid times the points times the repeats, each with a stable,
readable directory name made of its parameters, e.g. ``dx=0.02_kernel=wendland_c2_r0``."""
from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass

from sphcli.sweep.study import Study, StudyError

NAME_MAX = 120  # longer names are cut and get a hash of the whole name
_UNSAFE = re.compile(r"[^A-Za-z0-9._,+=-]+")


@dataclass(frozen=True)
class Member:
    name: str
    params: tuple[tuple[str, object], ...]  # the varied keys and this member's values
    repeat: int
    overrides: tuple[str, ...]  # KEY=VALUE for `sphcli run --set`: [set], then params

    @property
    def param_dict(self) -> dict:
        return {k: plain(v) for k, v in self.params}


def plain(value):
    """A frozen study's values (tuples, read-only mappings) back to lists and dicts."""
    if isinstance(value, tuple):
        return [plain(v) for v in value]
    if isinstance(value, Mapping):
        return {k: plain(v) for k, v in value.items()}
    return value


def toml_value(value) -> str:
    """A value as one line of TOML, for --set (tomli_w would break arrays over lines)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"cannot write {value!r} as TOML")


def override(key: str, value) -> str:
    return f"{key}={toml_value(value)}"


def _label(value) -> str:
    if isinstance(value, Mapping):
        return ",".join(f"{k}={_label(v)}" for k, v in value.items())
    if isinstance(value, (list, tuple)):
        return ",".join(_label(v) for v in value)
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else str(value)


def _short_keys(keys) -> dict[str, str]:
    """The last component of each dotted key, or the whole key where two would clash."""
    last = [k.rsplit(".", 1)[-1] for k in keys]
    return {k: (s if last.count(s) == 1 else k) for k, s in zip(keys, last)}


def member_name(params, repeat: int, short: dict[str, str]) -> str:
    parts = [f"{short[k]}={_label(v)}" for k, v in params] + [f"r{repeat}"]
    name = _UNSAFE.sub("-", "_".join(parts)).strip(".-") or "member"
    if len(name) > NAME_MAX:
        digest = hashlib.sha1(name.encode()).hexdigest()[:10]
        name = f"{name[:NAME_MAX - 11]}-{digest}"
    return name


def expand(study: Study) -> list[Member]:
    """Every member, in a stable order: grid (last key fastest) x points x repeats."""
    grid_keys = [k for k, _ in study.grid]
    combos = [tuple(zip(grid_keys, values))
              for values in itertools.product(*(v for _, v in study.grid))]
    if study.points:
        combos = [c + p for c in combos for p in study.points]
    short = _short_keys(study.parameter_keys)
    fixed = tuple(override(k, v) for k, v in study.fixed)
    members, seen = [], {}
    for params in combos:
        for r in range(study.repeats):
            name = member_name(params, r, short)
            if name in seen:
                raise StudyError(study.file, None, "points",
                                 f"members {seen[name]} and {len(members)} would both be "
                                 f"{name!r}: a point repeats another")
            seen[name] = len(members)
            members.append(Member(name, params, r,
                                  fixed + tuple(override(k, v) for k, v in params)))
    return members
