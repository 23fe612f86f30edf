"""The compiled passes follow their sources, and the caches survive unwritable homes.

Each run is a subprocess on a copy of the package (first on sys.path) with its own cache
folders, so that editing the copy's kernels cannot touch the checkout or its caches.
"""
from __future__ import annotations

import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import sphcli
from sphcli import compile as compiler

PACKAGE = Path(sphcli.__file__).resolve().parent
ROOT = PACKAGE.parent

# A square of still water, no walls. sphcli.model calibrates the particle mass on the
# lattice sum of the density kernel (computed in Python), so the density pass gives the
# centre particle rho0 exactly at t = 0 only if it was compiled from the same kernel.
CASE = """
[domain]
dimension = 2
lower = [0.0, 0.0]
upper = [0.4, 0.4]
[particles]
dx = 0.02
[time]
end = 0.01
[[blocks]]
lower = [0.0, 0.0]
upper = [0.4, 0.4]
"""

PROBE = textwrap.dedent("""
    import json, logging, sys
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    import numpy as np
    import sphcli
    from sphcli.case import load_case_text
    from sphcli.model import derive
    from sphcli.solver import Solver
    from sphcli.state import initial_state
    case = load_case_text(sys.argv[1])
    model = derive(case)
    init = initial_state(case, model.bodies)
    s = Solver(model, init.pos, init.vel, init.kind, threads=1)
    s.compute()
    pos, fields = s.frame()
    centre = np.argmin(((pos - pos.mean(axis=0)) ** 2).sum(axis=1))
    d = s.mod.density_half
    print(json.dumps({"rho": float(fields["density"][centre]), "package": sphcli.__file__,
                      "mass": model.mass,
                      "hits": sum(d.stats.cache_hits.values()),
                      "misses": sum(d.stats.cache_misses.values())}))
""")

NOTICE = "compiling the SPH passes for this model combination"


@pytest.fixture
def copy(tmp_path):
    """A copy of the package and fresh cache folders for it."""
    shutil.copytree(PACKAGE, tmp_path / "pkg" / "sphcli",
                    ignore=shutil.ignore_patterns("__pycache__"))
    env = dict(os.environ, PYTHONPATH=str(tmp_path / "pkg"),
               SPHCLI_CACHE_DIR=str(tmp_path / "cache"),
               NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    return tmp_path / "pkg" / "sphcli", env


def _probe(env) -> tuple[dict, str]:
    # Not from the checkout's folder: `python -c` puts the working directory first.
    r = subprocess.run([sys.executable, "-c", PROBE, CASE], env=env, capture_output=True,
                       text=True, timeout=900, cwd=env["PYTHONPATH"])
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1]), r.stderr


def test_kernel_edit_recompiles_and_unchanged_source_loads_from_cache(copy):
    pkg, env = copy
    first, err = _probe(env)
    assert Path(first["package"]).resolve().parent == pkg.resolve()  # the copy ran
    assert first["misses"] > 0 and NOTICE in err  # cold: compiled, and said so
    assert first["rho"] == pytest.approx(1000.0, rel=1e-12)

    again, err = _probe(env)
    assert again["misses"] == 0 and again["hits"] > 0  # served by numba's cache
    assert NOTICE not in err
    assert again["rho"] == first["rho"]

    # Scale the density kernel's shape by 1.01: the mass calibrated on it drops by that
    # factor, and a density pass compiled from the edited kernel still gives rho0 (a stale
    # one, from the old kernel, would give rho0 / 1.01 = 990.1: the bug this guards).
    kernels = pkg / "kernels.py"
    text = kernels.read_text()
    old = "    return u2 * u2 * (1.0 + 4.0 * q)\n"
    assert text.count(old) == 1
    kernels.write_text(text.replace(old, "    return 1.01 * u2 * u2 * (1.0 + 4.0 * q)\n"))
    edited, err = _probe(env)
    assert edited["misses"] > 0 and NOTICE in err
    assert edited["mass"] == pytest.approx(first["mass"] / 1.01, rel=1e-12)
    assert edited["rho"] == pytest.approx(1000.0, rel=1e-12)


def test_dependency_sources_follow_imports_transitively():
    src = compiler._specialised_source(compiler.Combination(2, "wendland_c2", "wendland_c2",
                                                            "tait7"))
    deps = compiler.dependency_sources(src)
    assert {"sphcli.kernels", "sphcli.physics.eos", "sphcli.grid"} <= deps.keys()
    assert "sphcli.case" not in deps  # only what the passes import
    # the generated text names the digest of its dependencies
    assert compiler.dependency_digest(src.split("\n", 2)[2]) in src


def test_every_pair_pass_has_both_drivers_in_the_generated_module():
    """The drivers are generated from sphcli.physics.drivers' table: each pass the solver
    calls exists in both search modes, defined once, after the bodies it calls."""
    from sphcli.passes import PAIR_PASSES
    from sphcli.physics.drivers import PAIR_PASSES as GENERATED

    src = compiler._specialised_source(compiler.DEFAULT)
    assert {p.name for p in GENERATED} | {"density"} == set(PAIR_PASSES)
    for name in PAIR_PASSES:
        for mode in ("half", "full"):
            assert src.count(f"\ndef {name}_{mode}(") == 1, f"{name}_{mode}"
    for p in GENERATED:
        body = p.body.split("(")[0]
        assert src.index(f"def {body}(") < src.index(f"def {p.name}_half(")


def test_every_term_file_is_compiled_and_reads_on_its_own():
    """A term file left out of TERMS would be silently missing from the passes; each one
    imports what it uses (from base for the bindings), so it imports as it is."""
    from sphcli.physics.terms import TERMS

    folder = PACKAGE / "physics" / "terms"
    on_disk = {p.stem for p in folder.glob("*.py")} - {"__init__", "base"}
    assert on_disk == set(TERMS)
    src = compiler._specialised_source(compiler.DEFAULT)
    for name in TERMS:
        importlib.import_module(f"sphcli.physics.terms.{name}")
        code = (folder / f"{name}.py").read_text().partition("# --- term ---\n")[2]
        assert code.strip() and code.strip() in src, name
    assert "sphcli.physics.terms.base import" not in src  # base is the module itself


def test_a_term_without_its_marker_is_refused(monkeypatch, tmp_path):
    (tmp_path / "base.py").write_text((PACKAGE / "physics" / "terms" / "base.py").read_text())
    (tmp_path / "density.py").write_text("import numpy as np\n")
    monkeypatch.setattr(compiler, "_TERMS_DIR", tmp_path)
    with pytest.raises(ValueError, match=r"density\.py: no '# --- term ---' line"):
        compiler._specialised_source(compiler.DEFAULT)


def test_fused_gives_the_layout_without_compiling_and_the_default_passes_on_use(tmp_path):
    """Importing sphcli.physics.fused for the array layout writes nothing; a pass named on it
    loads the default combination's generated module."""
    code = textwrap.dedent("""
        import os, pathlib, sys
        from sphcli.physics import fused, layout
        folder = pathlib.Path(os.environ["SPHCLI_CACHE_DIR"])
        assert fused.PassParams is layout.PassParams and fused.N_AUX == layout.N_AUX
        assert not folder.exists() or not any(folder.rglob("*.py")), "import compiled"
        assert fused.radial_full.__module__.startswith("sphcli_fused_")
        assert any((folder / "compiled").glob("sphcli_fused_*.py"))
        try:
            fused.no_such_pass
        except AttributeError as e:
            assert "no_such_pass" in str(e)
        else:
            sys.exit("no AttributeError")
    """)
    env = dict(os.environ, SPHCLI_CACHE_DIR=str(tmp_path / "cache"),
               NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr


def test_other_cached_functions_call_only_their_own_module():
    """numba's cache of a cache=True function tracks its own file only. Outside the
    generated passes (keyed on their imports by sphcli.compile), a jitted module must not
    call jitted functions of another sphcli module, or an edit there would be missed."""
    template = set((PACKAGE / "physics" / "terms").glob("*.py"))
    cached_jit = re.compile(r"njit\([^)]*cache=True")
    for path in sorted(PACKAGE.rglob("*.py")):
        text = path.read_text()
        if not cached_jit.search(text) or path in template:
            continue
        imported = compiler._imported_sphcli_modules(text)
        jitted = {m for m in imported if cached_jit.search(
            Path(importlib.util.find_spec(m).origin).read_text())}
        assert not jitted, f"{path.relative_to(ROOT)} imports jitted modules {jitted}"


def test_cold_and_cached_detection(tmp_path, monkeypatch):
    """is_cached is false before a function's first compile and true after, in a fresh
    process (the index numba wrote is what a later run reads)."""
    code = textwrap.dedent("""
        import sys, numba
        sys.path.insert(0, sys.argv[1])
        import jitmod
        from sphcli.compile import is_cached
        before = is_cached(jitmod.f)
        jitmod.f(1.0)
        print(before, is_cached(jitmod.f))
    """)
    (tmp_path / "jitmod.py").write_text("import numba\n@numba.njit(cache=True)\n"
                                        "def f(x):\n    return x + 1\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    outs = [subprocess.run([sys.executable, "-c", code, str(tmp_path)], env=env, text=True,
                           capture_output=True, timeout=300).stdout.split() for _ in range(2)]
    assert outs == [["False", "True"], ["True", "True"]]


def _read_only_install(pkg: Path) -> None:
    """Make numba's in-tree cache impossible, as in a read-only site-packages (a regular
    file where each __pycache__ folder would go stops root too, unlike chmod)."""
    for d in [pkg, *[p for p in pkg.rglob("*") if p.is_dir()]]:
        if d.name == "__pycache__":
            continue
        if any(d.glob("*.py")):
            (d / "__pycache__").write_text("not a folder\n")


def test_unwritable_home_falls_back_to_a_temporary_cache(copy, tmp_path):
    """HOME and XDG_CACHE_HOME under a regular file (unwritable even for root), a package
    numba cannot cache in: `sphcli run` succeeds, with one warning naming the cache path
    that failed, instead of an import-time traceback or an error blamed on the run dir."""
    pkg, env = copy
    _read_only_install(pkg)
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("")
    (tmp_path / "tmp").mkdir()
    env = {k: v for k, v in env.items() if k not in ("SPHCLI_CACHE_DIR", "NUMBA_CACHE_DIR")}
    env.update(HOME=str(blocker / "home"), XDG_CACHE_HOME=str(blocker / "cache"),
               TMPDIR=str(tmp_path / "tmp"))
    case = tmp_path / "still.toml"
    case.write_text(CASE + "[output]\nevery = 0.01\n")
    run_dir = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "sphcli", "run", str(case), "-o", str(run_dir),
                        "--threads", "1", "-q"], env=env, cwd=tmp_path, capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("cannot write the compile cache") == 1, r.stderr
    assert str(blocker / "cache" / "sphcli") in r.stderr  # the real path, named
    assert "Traceback" not in r.stderr
    assert (run_dir / "particles.vtkhdf").exists()
    fallback = tmp_path / "tmp" / f"sphcli-cache-{os.getuid()}"
    assert any((fallback / "sphcli" / "compiled").glob("sphcli_fused_*.py"))
    assert any((fallback / "numba").rglob("*.nbi"))  # numba cached there too


def test_sphcli_cache_fallback_names_the_path(tmp_path, monkeypatch, caplog):
    from sphcli import cachedirs

    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("SPHCLI_CACHE_DIR", str(blocker / "cache"))
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    monkeypatch.setattr(cachedirs, "_failures", [])
    monkeypatch.setattr(cachedirs, "_resolved", {})
    monkeypatch.setattr(cachedirs, "_warned", False)
    monkeypatch.setattr(cachedirs, "_fallback_root", None)
    monkeypatch.setattr(cachedirs.tempfile, "tempdir", None)  # re-read TMPDIR
    got = cachedirs.sphcli_cache()
    assert got == tmp_path / f"sphcli-cache-{os.getuid()}" / "sphcli" and got.is_dir()
    with caplog.at_level("WARNING", logger="sphcli"):
        assert cachedirs.warn_if_fallback()
        assert cachedirs.warn_if_fallback()  # still a fallback, but said once
    msgs = [r.getMessage() for r in caplog.records if r.name == "sphcli.cachedirs"]
    assert len(msgs) == 1 and str(blocker / "cache") in msgs[0]
