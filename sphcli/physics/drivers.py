"""The parallel drivers of the list-walking pair passes, generated as source text.

Every pass after the density pass walks the neighbour lists the same way; only the
per-particle body it calls (an inline function of a term file, taking a ``scatter`` flag)
and the arrays it sets differ. Each pass comes in two drivers, one per search mode:

  <name>_half  half lists (each pair once, listed at one end): the body adds each pair's
               share to both ends (scatter=True), so the slabs are visited in two phases,
               even then odd, thread g taking the slabs groups[phase, g] .. groups[phase,
               g + 1] of that parity: a pair touches a slab and the next, never two
               threads' slabs at once;
  <name>_full  full lists (every neighbour, at both ends): thread g takes the cells
               groups[g] .. groups[g + 1] and writes only their particles (scatter=False).

``sphcli.compile`` appends ``drivers_source()`` to the generated module of a combination,
after the terms' bodies, so the drivers are compiled with the same bindings. To add a
pass: write its body ``_x_i(..., i, cnt, nl, box, params, ..., scatter)`` in a term file
(sphcli/physics/terms/), add a ``PairPass`` below, and call ``x_<mode>`` from sphcli.passes
(its PAIR_PASSES and ``used``).
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PairPass:
    name: str
    args: str  # the drivers' parameters, as written in the def line
    body: str  # the per-particle call, with {scatter} for the mode's flag
    doc: str = ""
    # Arrays the pass sets (zeroed before its sums), each (name, per_axis): per_axis for a
    # (DIM, n) array, else an (n,) one.
    zero: tuple[tuple[str, bool], ...] = ()
    init: str = ""  # a per-particle statement before the pair sums
    after: str = ""  # a per-particle statement after every particle's sums


_LIST = "cell_start, dims, per, box, groups, params, nl, cnt"

PAIR_PASSES: tuple[PairPass, ...] = (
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
        zero=(("dvel", True),)),
    PairPass(
        "walls",
        "pos, vel, kind, aux, rho, gravity, eos_params, cell_start, dims, per, box, groups, "
        "params, nl, cnt, vsum, psum, wsum, vv",
        "_wall_sums_i(pos, vel, kind, aux, rho, gravity, i, cnt, nl, box, params, vsum, "
        "psum, wsum, {scatter})",
        doc="Wall particles' sums over their fluid neighbours, then their state (set only "
            "after every particle's sums: a gather must not see a wall state half-updated "
            "by another thread).",
        zero=(("wsum", False), ("psum", False), ("vsum", True)),
        after="_wall_state(vel, kind, aux, eos_params, vsum, psum, wsum, vv, i)"),
    PairPass(
        "shift", f"pos, aux, {_LIST}, grad",
        "_concentration_gradient_i(pos, aux, i, cnt, nl, box, params, grad, {scatter})",
        doc="grad C, the particle concentration's gradient, for shifting.",
        zero=(("grad", True),)),
    PairPass(
        "transport", f"pos, vel, dvt, aux, {_LIST}, acc, accb",
        "_transport_i(pos, vel, dvt, aux, i, cnt, nl, box, params, acc, accb, {scatter})",
        doc="The transport velocity's correction (added to acc) and background push (accb).",
        zero=(("accb", True),)),
    PairPass(
        "divergence", f"pos, vel, {_LIST}, drho",
        "_divergence_i(pos, vel, i, cnt, nl, box, params, drho, {scatter})",
        doc="Continuity d rho/dt (the caller integrates it with the velocities of the new "
            "step, which keeps the density-velocity pair symplectic).",
        zero=(("drho", False),)),
)


def _half(p: PairPass) -> list[str]:
    out = ["@_par", f"def {p.name}_half({p.args}):", f'    """{p.doc} Half lists."""',
           "    nx = dims[0]", "    ny = dims[1]",
           "    per_slab = nx * ny if DIM == 3 else nx",
           "    nthreads = groups.shape[1] - 1"]
    out += [f"    {a}[:] = 0.0" for a, _ in p.zero]
    if p.init:
        out += ["    for i in nb.prange(cnt.size):", f"        {p.init}"]
    out += ["    for phase in range(2):",
            "        for g in nb.prange(nthreads):",
            "            for k in range(groups[phase, g], groups[phase, g + 1]):",
            "                c0 = (phase + 2 * k) * per_slab",
            "                # A slab's particles are contiguous in cell order.",
            "                for i in range(cell_start[c0], cell_start[c0 + per_slab]):",
            "                    " + p.body.format(scatter="True")]
    if p.after:
        out += ["    for i in nb.prange(cnt.size):", f"        {p.after}"]
    return out


def _full(p: PairPass) -> list[str]:
    out = ["@_par", f"def {p.name}_full({p.args}):", f'    """{p.doc} Full lists."""',
           "    nthreads = groups.size - 1",
           "    for g in nb.prange(nthreads):",
           "        for i in range(cell_start[groups[g]], cell_start[groups[g + 1]]):"]
    for a, per_axis in p.zero:
        if per_axis:
            out += ["            for k in range(DIM):", f"                {a}[k, i] = 0.0"]
        else:
            out += [f"            {a}[i] = 0.0"]
    if p.init:
        out += [f"            {p.init}"]
    out += ["            " + p.body.format(scatter="False")]
    if p.after:
        out += ["    for i in nb.prange(cnt.size):", f"        {p.after}"]
    return out


def drivers_source(passes: tuple[PairPass, ...] = PAIR_PASSES) -> str:
    """The half and full drivers of every pass, as module-level source text."""
    blocks = ["\n\n# ---- generated drivers (sphcli.physics.drivers) " + "-" * 40]
    for p in passes:
        blocks += ["\n".join(_half(p)), "\n".join(_full(p))]
    return "\n\n\n".join(blocks) + "\n"
