"""The example cases and studies that ship with sphcli (``sphcli cases list / copy``).

They live in the package (sphcli/data/cases/); an example is named by its path there without
``.toml``: ``dam_break_2d``, ``studies/dam_break_resolution``. Copying one writes it and the
files it refers to (a study's case, a schedule motion's CSV) with the same relative layout,
so the relative paths inside the files keep working."""
from __future__ import annotations

import shutil
import tomllib
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from sphcli import data


class CatalogError(Exception):
    """An unknown example name, or a copy that would overwrite a file."""


@dataclass(frozen=True)
class Example:
    name: str  # path below the cases folder, without .toml
    path: Path
    description: str
    study: bool


def _read(path: Path) -> dict:
    with path.open("rb") as f:
        return tomllib.load(f)


def examples() -> list[Example]:
    """Every shipped case, then every study, by name."""
    root = data.cases_dir()
    out = []
    for path in sorted(root.glob("*.toml")) + sorted(root.glob("studies/*.toml")):
        name = path.relative_to(root).with_suffix("").as_posix()
        doc = _read(path)
        study = name.startswith("studies/")
        # A case keeps its description in [meta]; a study at the top level.
        description = doc.get("description", "") if study else doc.get("meta", {}).get(
            "description", "")
        out.append(Example(name, path, description, study))
    return out


def find(name: str) -> Example:
    """The example called ``name`` (``.toml`` optional)."""
    name = name.removesuffix(".toml")
    found = {e.name: e for e in examples()}
    if name not in found:
        raise CatalogError(f"{name}: no such example case (allowed: {', '.join(found)})")
    return found[name]


def referenced_files(path: Path) -> list[Path]:
    """The files a case or study refers to, resolved against its folder, recursively:
    a study's ``case`` (and what that case refers to), each body's ``motion.file``, each
    block's (and subtracted region's) mesh ``file``."""
    doc = _read(path)
    refs = []
    if isinstance(doc.get("case"), str):
        refs.append(doc["case"])
    for body in doc.get("bodies", []):
        motion = body.get("motion", {}) if isinstance(body, dict) else {}
        if isinstance(motion.get("file"), str):
            refs.append(motion["file"])
    for block in doc.get("blocks", []):
        if not isinstance(block, dict):
            continue
        subtract = block.get("subtract", [])
        for region in [block] + (subtract if isinstance(subtract, list) else []):
            if isinstance(region, dict) and isinstance(region.get("file"), str):
                refs.append(region["file"])
    out = []
    for ref in refs:
        target = (path.parent / ref).resolve()
        out.append(target)
        if target.suffix == ".toml":
            out.extend(referenced_files(target))
    return out


def copy(name: str, dest: Path) -> list[Path]:
    """Copy the example and the files it refers to into ``dest`` (created if missing),
    keeping their layout below the cases folder; return the written paths. Refuses, having
    written nothing, when any of them exists already."""
    example = find(name)
    root = data.cases_dir().resolve()
    sources = [example.path.resolve()]
    for f in referenced_files(example.path):
        if f not in sources:
            sources.append(f)
    pairs = []
    for src in sources:
        if not src.is_relative_to(root):  # a packaging mistake, not a user error
            raise CatalogError(f"{example.name}: refers to {src}, outside {root}")
        pairs.append((src, dest / PurePosixPath(src.relative_to(root).as_posix())))
    existing = [str(d) for _, d in pairs if d.exists()]
    if existing:
        raise CatalogError(f"{', '.join(existing)}: exists already (refusing to overwrite; "
                           f"choose another folder or remove it)")
    for src, dst in pairs:
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, dst)
    return [d for _, d in pairs]
