"""The parallel drivers of the pair passes, generated as source text.

Every pair pass visits the particles the same way; only the per-particle body it calls
(an inline function of a term file, taking a ``scatter`` flag) and the arrays it sets
differ. Each pass comes in two drivers, one per search mode:

  <name>_half  half lists (each pair once, listed at one end): the body adds each pair's
               share to both ends (scatter=True), so the slabs are visited in two phases,
               even then odd, thread g taking the slabs groups[phase, g] .. groups[phase,
               g + 1] of that parity: a pair touches a slab and the next, never two
               threads' slabs at once;
  <name>_full  full lists (every neighbour, at both ends): thread g takes the cells
               groups[g] .. groups[g + 1] and writes only their particles (scatter=False).

The first pass of a step (density) builds the lists as it goes (``lists=True``): its
drivers visit the grid cell by cell, collect each particle's list from the cells of the
stencil (``_list_half`` / ``_list_full``, sphcli/physics/terms/density.py), then call the
body; they return the longest list, so that the caller can grow the lists and repeat.
The later passes walk the lists a slab (or a group of cells) at a time.

``sphcli.compile`` appends ``drivers_source()`` to the generated module of a combination,
after the terms' bodies, so the drivers are compiled with the same bindings. To add a
pass: write its body ``_x_i(..., i, cnt, nl, box, params, ..., scatter)`` in a term file
(sphcli/physics/terms/), add a ``PairPass`` below, and call ``x_<mode>`` from sphcli.passes
(its PAIR_PASSES and ``used``).
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Zeroed:
    """An array a pass sets, zeroed before its sums: shape (n,) or (rows, n)."""

    name: str
    rows: str = ""  # "" for an (n,) array, else the number of rows ("DIM", "2")
    when: str = ""  # a binding under which the pass sets it ("not CONTINUITY"), else always


@dataclass(frozen=True)
class PairPass:
    name: str
    args: str  # the drivers' parameters, as written in the def line
    body: str  # the per-particle call, with {scatter} for the mode's flag
    doc: str = ""
    zero: tuple[Zeroed, ...] = ()
    init: str = ""  # a per-particle statement before the pair sums
    after: str = ""  # a per-particle statement after every particle's sums
    after_when: str = ""  # a binding under which `after` runs, else always
    # Statements before the `after` loop: loop-invariant factors computed once, outside it
    # (inside, fastmath may reassociate them with the per-particle values).
    after_setup: tuple[str, ...] = ()
    lists: bool = False  # build the neighbour lists while visiting the grid


_LIST = "cell_start, dims, per, box, groups, params, nl, cnt"

PAIR_PASSES: tuple[PairPass, ...] = (
    PairPass(
        "density", "pos, cell_start, dims, per, box, groups, params, rho, near, nl, cnt",
        "_density_i(pos, i, cnt, nl, box, params, rho, near, {scatter})",
        doc="Summation density (unless CONTINUITY: then rho is state), the near-pressure "
            "sums (NEAR) and the neighbour lists (r < H). Returns the longest list (the "
            "caller grows nl and repeats if it exceeds nl's capacity).",
        zero=(Zeroed("rho", when="not CONTINUITY"), Zeroed("near", "2", when="NEAR")),
        after="_density_end(rho, w0, wm, i)", after_when="not CONTINUITY",
        after_setup=("w0 = W_F(0.0)  # the self term", "wm = params.w_norm * params.mass"),
        lists=True),
    PairPass(
        "forces",
        "pos, vel, aux, cell_start, dims, per, box, groups, params, gravity, nl, cnt, acc",
        "_forces_i(pos, vel, aux, i, cnt, nl, box, params, acc, {scatter})",
        doc="Pair accelerations over the neighbour lists, plus the body force.",
        init="_body_force(acc, i, gravity, aux, params)"),
    PairPass(
        "radial", f"pos, vel, {_LIST}, dvel",
        "_radial_i(pos, vel, i, cnt, nl, box, params, dvel, {scatter})",
        doc="Velocity changes of radial averaging (applied by the caller all at once, so "
            "the result does not depend on the visiting order).",
        zero=(Zeroed("dvel", "DIM"),)),
    PairPass(
        "walls",
        "pos, vel, kind, aux, rho, gravity, eos_params, cell_start, dims, per, box, groups, "
        "params, nl, cnt, vsum, psum, wsum, normals, vv",
        "_wall_sums_i(pos, vel, kind, aux, rho, gravity, i, cnt, nl, box, params, vsum, "
        "psum, wsum, {scatter})",
        doc="Wall particles' sums over their fluid neighbours, then their state (set only "
            "after every particle's sums: a gather must not see a wall state half-updated "
            "by another thread).",
        zero=(Zeroed("wsum"), Zeroed("psum"), Zeroed("vsum", "DIM")),
        after="_wall_state(vel, kind, aux, eos_params, vsum, psum, wsum, normals, vv, i)"),
    PairPass(
        "shift", f"pos, aux, {_LIST}, grad",
        "_concentration_gradient_i(pos, aux, i, cnt, nl, box, params, grad, {scatter})",
        doc="grad C, the particle concentration's gradient, for shifting.",
        zero=(Zeroed("grad", "DIM"),)),
    PairPass(
        "transport", f"pos, vel, dvt, aux, {_LIST}, acc, accb",
        "_transport_i(pos, vel, dvt, aux, i, cnt, nl, box, params, acc, accb, {scatter})",
        doc="The transport velocity's correction (added to acc) and background push (accb).",
        zero=(Zeroed("accb", "DIM"),)),
    PairPass(
        "divergence", f"pos, vel, rho, kind, gravity, eos_params, {_LIST}, drho",
        "_divergence_i(pos, vel, rho, kind, gravity, eos_params, i, cnt, nl, box, params, "
        "drho, {scatter})",
        doc="Continuity d rho/dt, with density diffusion if compiled in (the caller "
            "integrates it with the velocities of the new step, which keeps the "
            "density-velocity pair symplectic).",
        zero=(Zeroed("drho"),)),
    PairPass(
        "curvature", f"pos, normal, kind, aux, {_LIST}, eps, kap, shep, coeff, fst",
        "_curvature_i(pos, normal, kind, aux, i, cnt, nl, box, params, eps, kap, shep, "
        "{scatter})",
        doc="Surface tension, csf: the curvature sums over the reliable normals, then "
            "fst = sigma kappa n / rho (normal: the colour gradient, from the shift pass).",
        zero=(Zeroed("kap"), Zeroed("shep")),
        after="_capillary_force(fst, normal, kind, aux, kap, shep, coeff, eps, params, w0, i)",
        after_setup=("w0 = params.w_norm * W_F(0.0)",)),
)


def _guarded(when: str, lines: list[str], indent: str) -> list[str]:
    """lines (each without indent) at indent, under `if when:` if a condition is given."""
    if not when:
        return [indent + ln for ln in lines]
    return [f"{indent}if {when}:"] + [indent + "    " + ln for ln in lines]


def _zero_all(p: PairPass) -> list[str]:
    out = []
    for z in p.zero:
        out += _guarded(z.when, [f"{z.name}[:] = 0.0"], "    ")
    return out


def _zero_one(p: PairPass, indent: str) -> list[str]:
    """Zero particle i's entries (the full mode: each thread its own particles)."""
    out = []
    for z in p.zero:
        lines = ([f"for k in range({z.rows}):", f"    {z.name}[k, i] = 0.0"] if z.rows
                 else [f"{z.name}[i] = 0.0"])
        out += _guarded(z.when, lines, indent)
    return out


def _after(p: PairPass) -> list[str]:
    if not p.after:
        return []
    return _guarded(p.after_when, [*p.after_setup, "for i in nb.prange(cnt.size):",
                                   f"    {p.after}"], "    ")


def _list_setup(max_spans: str) -> list[str]:
    return ["    H2 = params.h2", "    cap = nl.shape[1]",
            f"    spans = np.empty((nthreads, {max_spans}, 2), dtype=np.int64)",
            "    longest = np.zeros(nthreads, dtype=np.int64)"]


_LIST_END = ["longest[g] = max(longest[g], _reported(m, cap))", "cnt[i] = min(m, cap)"]


def _half(p: PairPass) -> list[str]:
    out = ["@_par", f"def {p.name}_half({p.args}):", f'    """{p.doc} Half lists."""',
           "    nx = dims[0]", "    ny = dims[1]",
           "    per_slab = nx * ny if DIM == 3 else nx",
           "    nthreads = groups.shape[1] - 1"]
    out += _zero_all(p)
    if p.init:
        out += ["    for i in nb.prange(cnt.size):", f"        {p.init}"]
    body = p.body.format(scatter="True")
    if p.lists:
        out += _list_setup("MAX_HALF_SPANS")
        out += ["    for phase in range(2):",
                "        for g in nb.prange(nthreads):",
                "            sp = spans[g]",
                "            for k in range(groups[phase, g], groups[phase, g + 1]):",
                "                c0 = (phase + 2 * k) * per_slab",
                "                for c in range(c0, c0 + per_slab):",
                "                    ix, iy, iz = _cell_xyz(c, nx, ny)",
                "                    ns = half_spans(cell_start, c, ix, iy, iz, dims, per, sp)",
                "                    e0 = own_span_end(cell_start, c, ix, nx)",
                "                    for i in range(cell_start[c], cell_start[c + 1]):",
                "                        m = _list_half(pos, i, e0, sp, ns, box, H2, nl, cap)"]
        out += ["                        " + ln for ln in [*_LIST_END, body]]
    else:
        out += ["    for phase in range(2):",
                "        for g in nb.prange(nthreads):",
                "            for k in range(groups[phase, g], groups[phase, g + 1]):",
                "                c0 = (phase + 2 * k) * per_slab",
                "                # A slab's particles are contiguous in cell order.",
                "                for i in range(cell_start[c0], cell_start[c0 + per_slab]):",
                "                    " + body]
    out += _after(p)
    if p.lists:
        out += ["    return longest.max()"]
    return out


def _full(p: PairPass) -> list[str]:
    out = ["@_par", f"def {p.name}_full({p.args}):", f'    """{p.doc} Full lists."""',
           "    nthreads = groups.size - 1"]
    body = p.body.format(scatter="False")
    if p.lists:
        out += ["    nx = dims[0]", "    ny = dims[1]", *_list_setup("MAX_FULL_SPANS"),
                "    for g in nb.prange(nthreads):",
                "        sp = spans[g]",
                "        for c in range(groups[g], groups[g + 1]):",
                "            ix, iy, iz = _cell_xyz(c, nx, ny)",
                "            ns = full_spans(cell_start, ix, iy, iz, dims, per, sp)",
                "            for i in range(cell_start[c], cell_start[c + 1]):",
                "                m = _list_full(pos, i, sp, ns, box, H2, nl, cap)"]
        out += ["                " + ln for ln in _LIST_END]
        indent = "                "
    else:
        out += ["    for g in nb.prange(nthreads):",
                "        for i in range(cell_start[groups[g]], cell_start[groups[g + 1]]):"]
        indent = "            "
    out += _zero_one(p, indent)
    if p.init:
        out += [indent + p.init]
    out += [indent + body]
    out += _after(p)
    if p.lists:
        out += ["    return longest.max()"]
    return out


def drivers_source(passes: tuple[PairPass, ...] = PAIR_PASSES) -> str:
    """The half and full drivers of every pass, as module-level source text."""
    blocks = ["\n\n# ---- generated drivers (sphcli.physics.drivers) " + "-" * 40 + "\n"
              # what the list-building drivers call beyond the terms and base
              + "from sphcli.grid import (  # noqa: E402\n"
              "    MAX_FULL_SPANS, MAX_HALF_SPANS, full_spans, half_spans, own_span_end)"]
    for p in passes:
        blocks += ["\n".join(_half(p)), "\n".join(_full(p))]
    return "\n\n\n".join(blocks) + "\n"
