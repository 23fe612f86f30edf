"""Compile the pair passes for one model combination (see sphcli/physics/fused.py).

The template's bindings block is replaced by the combination's and the result is written
to a cache folder as its own module, so numba's on-disk cache (keyed on the file's
content and the function) serves it to every later run.

numba's cache key covers the generated file only, not the modules whose jitted functions
it inlines (kernels, equation of state, grid spans): an edit to sphcli/kernels.py alone
would leave the file, and so numba's key, unchanged, and the old compiled passes would be
served. The generated text therefore carries a digest of the source of every sphcli
module it imports, transitively (``dependency_digest``), and its name is a hash of that
text: any edit to any of them makes a new module, compiled afresh.
"""
from __future__ import annotations

import ast
import hashlib
import importlib.util
import logging
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from sphcli import __version__, cachedirs
from sphcli.kernels import KERNELS
from sphcli.physics import fused
from sphcli.physics.pressure import GRADIENT_FORMS

_BEGIN = "# --- bindings ---\n"
_END = "# --- end bindings ---\n"


@dataclass(frozen=True)
class Combination:
    """What the passes are compiled for: chosen once, at setup, from registry names."""

    dim: int
    density_kernel: str
    gradient_kernel: str
    eos_func: str  # a function name in sphcli.physics.eos
    gradient: str = "symmetric"  # a name in sphcli.physics.pressure.GRADIENT_FORMS
    monaghan: bool = True
    laminar: bool = False
    pse: bool = False
    near: bool = False
    buoyancy: bool = False
    continuity: bool = False
    periodic: tuple[bool, bool, bool] = (False, False, False)

    def bindings(self) -> str:
        for k in (self.density_kernel, self.gradient_kernel):
            if k not in KERNELS:
                raise KeyError(f"unknown kernel {k!r}")
        if self.gradient not in GRADIENT_FORMS:
            raise KeyError(f"unknown gradient form {self.gradient!r}")
        px, py, pz = (bool(p) for p in self.periodic)
        return (
            f"from sphcli.kernels import {self.density_kernel}_f as W_F, "
            f"{self.gradient_kernel}_dfq as G_F  # noqa: E402\n"
            f"from sphcli.physics.eos import {self.eos_func} as EOS, "
            f"{self.eos_func}_inv as EOS_INV  # noqa: E402\n"
            f"DIM = {int(self.dim)}\n"
            f"GRADIENT = {GRADIENT_FORMS[self.gradient].constant}\n"
            f"MONAGHAN = {bool(self.monaghan)}\n"
            f"LAMINAR = {bool(self.laminar)}\n"
            f"PSE = {bool(self.pse)}\n"
            f"NEAR = {bool(self.near)}\n"
            f"BUOYANCY = {bool(self.buoyancy)}\n"
            f"CONTINUITY = {bool(self.continuity)}\n"
            f"PX = {px}\nPY = {py}\nPZ = {pz}\n"
        )


def cache_dir() -> Path:
    """Where compiled combinations live: $SPHCLI_CACHE_DIR, else ~/.cache/sphcli, else (when
    that cannot be written) a temporary folder (see sphcli.cachedirs)."""
    return cachedirs.sphcli_cache()


def _imported_sphcli_modules(source: str, package: str = "sphcli") -> set[str]:
    """The sphcli modules a source text imports (absolute imports, at any depth of the
    text: function-level imports count too)."""
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names
                         if a.name == package or a.name.startswith(package + "."))
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module != package and not node.module.startswith(package + "."):
                continue
            found.add(node.module)
            # `from sphcli.physics import eos` names a module, not a function
            found.update(f"{node.module}.{a.name}" for a in node.names
                         if _is_module(f"{node.module}.{a.name}"))
    return found


def _is_module(name: str) -> bool:
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):
        return False


def dependency_sources(source: str) -> dict[str, str]:
    """Module name -> source text of every sphcli module that `source` imports, directly
    or through the modules it imports."""
    seen: dict[str, str] = {}
    todo = sorted(_imported_sphcli_modules(source))
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        spec = importlib.util.find_spec(name)
        if spec is None or not spec.origin or not spec.origin.endswith(".py"):
            raise ImportError(f"cannot find the source of {name}, which the passes import")
        text = Path(spec.origin).read_text()
        seen[name] = text
        todo.extend(sorted(_imported_sphcli_modules(text) - seen.keys()))
    return dict(sorted(seen.items()))


def dependency_digest(source: str) -> str:
    """A hash of the sources `source` depends on within sphcli (names and texts)."""
    h = hashlib.sha256()
    for name, text in dependency_sources(source).items():
        h.update(name.encode() + b"\0" + text.encode() + b"\0")
    return h.hexdigest()[:20]


def _specialised_source(combo: Combination) -> str:
    text = Path(fused.__file__).read_text()
    a = text.index(_BEGIN) + len(_BEGIN)
    b = text.index(_END)
    body = text[:a] + combo.bindings() + text[b:]
    header = (f"# Generated by sphcli {__version__} from sphcli/physics/fused.py: do not edit.\n"
              f"# Sources of the sphcli modules it imports: {dependency_digest(body)}\n")
    return header + body


_loaded: dict[Combination, object] = {}


def load(combo: Combination):
    """The compiled module for a combination (functions compile lazily, cached on disk)."""
    if combo in _loaded:
        return _loaded[combo]
    cachedirs.warn_if_fallback()
    src = _specialised_source(combo)
    digest = hashlib.sha1(src.encode()).hexdigest()[:16]
    name = f"sphcli_fused_{digest}"
    folder = cache_dir() / "compiled"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.py"
    if not path.exists() or path.read_text() != src:
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(src)
        os.replace(tmp, path)  # atomic: concurrent runs of a sweep may race here
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    _loaded[combo] = mod
    return mod


_log = logging.getLogger(__name__)


def is_cached(dispatcher) -> bool:
    """Whether numba's on-disk cache holds a fresh compilation of a jitted function (its
    index file exists, is of this numba version and matches the source)."""
    cache = getattr(dispatcher, "_cache", None)
    cache_file = getattr(cache, "_cache_file", None)  # absent: caching is off
    if cache_file is None:
        return False
    return bool(cache_file._load_index())


def notice_if_cold(mod, names) -> bool:
    """Say (through logging, before the long silence) that the passes a run uses will be
    compiled; nothing when numba's cache serves them all. Returns whether it said so."""
    cold = [n for n in names if not is_cached(getattr(mod, n))]
    if cold:
        _log.info("compiling the SPH passes for this model combination (first run of it; "
                  "about 20-60 s) ...")
    return bool(cold)
