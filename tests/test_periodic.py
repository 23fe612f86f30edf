"""Periodic domain axes (spec sections 7, 8): the grid's wrap-around, minimum images in the
neighbour search and the passes, uniform density of a periodic lattice, zero net force at
uniform pressure, and momentum conservation of a fully periodic run."""
import itertools
import math

import numba
import numpy as np
import pytest

from sphcli.case import load_case_text
from sphcli.compile import Combination, load
from sphcli.grid import (
    SEARCH_MODES,
    NeighbourGrid,
    count_neighbours,
    make_grid,
    pairs_brute,
    pairs_full,
    pairs_half,
    phase_groups,
    wrap_positions,
)
from sphcli.kernels import KERNELS
from sphcli.model import ModelError, derive
from sphcli.physics import fused
from sphcli.physics.layout import PassParams
from sphcli.solver import Solver
from sphcli.state import initial_particles

EPS = np.finfo(np.float64).eps
KERNEL = "wendland_c2"
THREADS = min(3, numba.config.NUMBA_NUM_THREADS)


def combo(dim, per):
    per3 = tuple(bool(p) for p in (tuple(per) + (False,) * 3)[:3])
    return Combination(dim=dim, density_kernel=KERNEL, gradient_kernel=KERNEL,
                       eos_func="tait7", monaghan=True, periodic=per3)


def all_periodic(dim):
    """Every combination of periodic axes (none included)."""
    return [p for p in itertools.product([False, True], repeat=dim)]


def pid(dim, per):
    return f"{dim}d-" + ("".join("xyz"[k] for k in range(dim) if per[k]) or "none")


PER_CASES = [(d, p) for d in (2, 3) for p in all_periodic(d)]
PER_IDS = [pid(d, p) for d, p in PER_CASES]


# ---- clouds ------------------------------------------------------------------------------
BOXES = {
    # (lower, lengths in units of H); "tight": the fewest cells a periodic axis may have
    # (3, and 4 along the last axis); "odd": 9 x 7 (x 5) cells, the last count made even.
    "odd": (np.array([-0.35, 0.2, -1.1]), np.array([9.3, 7.1, 5.6])),
    "tight": (np.array([0.1, -0.2, 0.3]), np.array([3.05, 3.2, 4.1])),
    "tight-2d": (np.array([0.1, -0.2]), np.array([3.05, 4.1])),
    # one cell along the closed axes (y in 2D, z in 3D: the slab axis a single slab)
    "thin": (np.array([0.1, -0.2, 0.3]), np.array([3.3, 4.2, 0.7])),
    "thin-2d": (np.array([0.1, -0.2]), np.array([3.3, 0.6])),
}


def periodic_cloud(dim, per, box="odd", seed=0, n=None):
    """A random cloud in the box, a quarter of it within 0.05 H of a face (on both sides
    of it, then wrapped back along the periodic axes), a few exactly on lower faces."""
    rng = np.random.default_rng(seed + 7 * dim + 31 * sum(per))
    H = 0.1 if dim == 2 else 0.15
    lower, lengths = BOXES.get(f"{box}-{dim}d", BOXES[box])
    lower = lower[:dim].copy()
    L = lengths[:dim] * H
    upper = lower + L
    n = n or (700 if dim == 2 else 1100)
    x = rng.uniform(lower, upper, size=(n, dim))
    m = n // 4
    k = rng.integers(0, dim, m)
    side = rng.integers(0, 2, m)
    face = np.where(side, upper[k], lower[k])
    x[np.arange(m), k] = face + 0.05 * H * rng.uniform(-1, 1, m)
    x[m:m + 4] = lower  # corners, exactly
    pos = np.ascontiguousarray(x.T)
    perv = np.zeros(3, dtype=np.int64)
    perv[:dim] = per
    wrap_positions(pos, lower, L, perv)
    # along closed axes, keep the cloud inside the box
    for a in range(dim):
        if not per[a]:
            pos[a] = np.clip(pos[a], lower[a], upper[a])
    return pos, lower, upper, H


def binned(pos, lower, upper, H, per):
    spec = make_grid(lower, upper, H, per)
    grid = NeighbourGrid(spec, pos.shape[1])
    order = grid.sort(pos).copy()
    return spec, grid.cell_start.copy(), order, np.ascontiguousarray(pos[:, order])


def min_image_d2(pos, spec):
    """(n, n) squared minimum-image separations and the separations (n, n, dim)."""
    x = pos.T
    d = x[:, None, :] - x[None, :, :]
    for a in range(pos.shape[0]):
        if spec.periodic[a]:
            L = spec.length[a]
            d[..., a] -= L * np.round(d[..., a] / L)
    return (d**2).sum(-1), d


def as_original(pairs, order):
    p = np.array(pairs, dtype=np.int64).reshape(-1, 2)
    o = order[p]
    return set(zip(np.minimum(o[:, 0], o[:, 1]).tolist(), np.maximum(o[:, 0], o[:, 1]).tolist()))


# ---- neighbour search --------------------------------------------------------------------
@pytest.mark.parametrize("box", ["odd", "tight"])
@pytest.mark.parametrize("dim,per", PER_CASES, ids=PER_IDS)
def test_periodic_pairs_match_minimum_image_brute_force(dim, per, box):
    pos, lower, upper, H = periodic_cloud(dim, per, box)
    spec, cs, order, ps = binned(pos, lower, upper, H, per)
    P, B = spec.periodic, spec.box
    assert list(P[:dim]) == list(per) and not P[dim:].any()
    brute = {(i, j) for i, j in pairs_brute(pos, H, P, B)}
    # cross-check the helper itself against numpy's minimum image
    d2 = min_image_d2(pos, spec)[0]
    i, j = np.nonzero(np.triu(d2 < H * H, 1))
    assert brute == set(zip(i.tolist(), j.tolist()))
    # pairs across a periodic face exist (the wrap-around is exercised)
    raw = ((pos[:, i] - pos[:, j]) ** 2).sum(0)
    assert (np.sum(raw >= H * H) > 10) == any(per)
    half = pairs_half(ps, cs, spec.dims, P, B, H)
    full = pairs_full(ps, cs, spec.dims, P, B, H)
    assert len(half) == len(set(half)), "a pair visited twice by the half stencil"
    assert len(full) == len(set(full)), "an ordered pair visited twice by the full stencil"
    assert as_original(half, order) == brute and len(half) == len(brute)
    assert set(full) == set(half) | {(b, a) for a, b in half}
    assert count_neighbours(ps, cs, spec.dims, P, B, H) == len(full) == 2 * len(brute)


@pytest.mark.parametrize("dim,per", [(2, (True, True)), (3, (True, True, True)),
                                     (3, (False, True, True))], ids=lambda v: str(v))
def test_periodic_phase_groups_are_race_free(dim, per):
    """A half-stencil pair writes its slab and the next, the last slab's next being slab 0
    along a periodic last axis: no two threads of one phase may write the same slab."""
    pos, lower, upper, H = periodic_cloud(dim, per)
    spec, cs, order, ps = binned(pos, lower, upper, H, per)
    nslab = int(spec.dims[dim - 1])
    assert nslab % 2 == 0
    for nthreads in (1, 2, 3, 5, 64):
        gr = phase_groups(cs, spec.dims, nthreads, dim)
        for p in range(2):
            writes = [{(p + 2 * k + o) % nslab for k in range(gr[p, g], gr[p, g + 1])
                       for o in (0, 1)} for g in range(nthreads)]
            for a in range(nthreads):
                for b in range(a + 1, nthreads):
                    assert not writes[a] & writes[b]


def test_wrap_positions():
    rng = np.random.default_rng(3)
    lower = np.array([-0.3, 0.2, 1.0])
    L = np.array([0.7, 0.5, 0.9])
    per = np.array([1, 0, 1], dtype=np.int64)
    x = np.ascontiguousarray(rng.uniform(lower - 2 * L, lower + 3 * L, size=(500, 3)).T)
    x[:, :3] = (lower + L)[:, None]  # exactly on the upper faces
    y = x.copy()
    wrap_positions(y, lower, L, per)
    for a in range(3):
        if per[a]:
            assert np.all((y[a] >= lower[a]) & (y[a] <= lower[a] + L[a]))
            k = (x[a] - y[a]) / L[a]
            np.testing.assert_allclose(k, np.round(k), atol=1e-12)
        else:
            np.testing.assert_array_equal(y[a], x[a])
    # the upper face is the lower one (up to the rounding of x - lower)
    for a in (0, 2):
        e = np.minimum(np.abs(y[a, :3] - lower[a]), np.abs(y[a, :3] - lower[a] - L[a]))
        assert np.all(e <= 4 * EPS)


# ---- make_grid ---------------------------------------------------------------------------
def test_make_grid_periodic_needs_cells_and_evens_the_slab_count():
    H = 0.1
    # a periodic axis needs 3 cells, the last (slab) axis 4
    with pytest.raises(ValueError, match="periodic axis x"):
        make_grid([0, 0], [0.29, 1.0], H, [True, False])
    with pytest.raises(ValueError, match="periodic axis y"):
        make_grid([0, 0], [1.0, 0.39], H, [False, True])
    with pytest.raises(ValueError, match="periodic axis y"):  # 3 cells, made 2: too few
        make_grid([0, 0], [1.0, 0.35], H, [True, True])
    with pytest.raises(ValueError, match="periodic axis z"):
        make_grid([0, 0, 0], [1, 1, 0.39], H, [False, False, True])
    with pytest.raises(ValueError, match="periodic axis y"):
        make_grid([0, 0, 0], [1, 0.25, 1], H, [False, True, False])
    # the same boxes closed are fine (one or two cells)
    make_grid([0, 0], [0.29, 0.35], H)
    # the minimum: 3 cells, 4 along the last axis
    s = make_grid([0, 0, 0], [0.3, 0.3, 0.4], H, [True, True, True])
    assert list(s.dims) == [3, 3, 4] and list(s.periodic) == [1, 1, 1]
    s = make_grid([0, 0], [0.3, 0.4], H, [True, True])
    assert list(s.dims) == [3, 4, 1] and list(s.periodic) == [1, 1, 0]
    # odd counts: made even along a periodic last axis only
    for dim, per, expect in [(2, (True, True), [9, 6]), (2, (True, False), [9, 7]),
                             (2, (False, True), [9, 6]), (3, (True, True, True), [9, 7, 4]),
                             (3, (True, True, False), [9, 7, 5]),
                             (3, (False, False, True), [9, 7, 4])]:
        lower = np.array([-0.35, 0.2, -1.1])[:dim]
        L = np.array([0.93, 0.71, 0.56])[:dim]
        s = make_grid(lower, lower + L, H, per)
        assert list(s.dims[:dim]) == expect, (dim, per)
        assert s.dims.dtype == np.int64 and s.periodic.dtype == np.int64
        assert list(s.periodic[:dim]) == [int(p) for p in per]
        assert np.all(s.cell[:dim] >= H)
        np.testing.assert_allclose(s.dims[:dim] * s.cell[:dim], L, rtol=1e-15)
        np.testing.assert_allclose(s.box[:dim], L, rtol=1e-15)
        np.testing.assert_allclose(s.box[3:3 + dim], 1.0 / L, rtol=1e-15)


def test_derive_rejects_too_short_periodic_box():
    case = lattice_case(2, [0.14, 0.2], 0.02)  # x: 3.5 cells of H = 0.04, y: 5, made 4
    assert list(derive(case).grid.dims[:2]) == [3, 4]
    with pytest.raises(ModelError, match="domain.periodic"):
        derive(lattice_case(2, [0.2, 0.14], 0.02))  # y: 3 cells, made 2
    with pytest.raises(ModelError, match="domain.periodic"):
        derive(lattice_case(3, [0.2, 0.1, 0.2], 0.02))  # y: 2 cells


# ---- passes ------------------------------------------------------------------------------
def params_for(mod, dim, H, mass):
    params = PassParams.make(mass=mass, inv_h=1.0 / H, h2=H * H,
                             w_norm=KERNELS[KERNEL].norm(dim, H),
                             g_norm=KERNELS[KERNEL].sigma[dim] / H ** (dim + 2))
    h = 0.5 * H
    params = params._replace(alpha_c0_h=0.1 * 30.0 * h, eta2=0.01 * h * h)
    return params


def density(mod, search, ps, cs, spec, nthreads, params):
    """A density pass (growing the lists as the solver does): rho, nl, cnt, groups."""
    dim = ps.shape[0]
    gr = SEARCH_MODES[search].groups(cs, spec.dims, nthreads, dim)
    n = ps.shape[1]
    rho = np.full(n, np.nan)
    cnt = np.zeros(n, dtype=np.int64)
    cap = 8
    while True:
        nl = np.zeros((n, cap), dtype=np.uint32)
        longest = getattr(mod, f"density_{search}")(ps, cs, spec.dims, spec.periodic, spec.box,
                                                    gr, params, rho, np.zeros((2, n)), nl, cnt)
        if longest <= cap:
            return rho, nl, cnt, gr
        cap = int(1.25 * longest) + 4


@pytest.mark.parametrize("dim,per", PER_CASES, ids=PER_IDS)
def test_periodic_density_half_full_brute(dim, per):
    mod = load(combo(dim, per))
    pos, lower, upper, H = periodic_cloud(dim, per, seed=4)
    spec, cs, order, ps = binned(pos, lower, upper, H, per)
    mass = 0.37
    params = params_for(mod, dim, H, mass)
    d2 = min_image_d2(ps, spec)[0]
    k = KERNELS[KERNEL]
    i, j = np.nonzero(d2 < H * H)  # i == j included: the self term
    w = np.array([k.f(float(q)) for q in np.sqrt(d2[i, j]) / H])
    ref = mass * k.norm(dim, H) * np.bincount(i, weights=w, minlength=ps.shape[1])
    for nthreads in (1, THREADS, 7):
        rho_full = density(mod, "full", ps, cs, spec, nthreads, params)[0]
        rho_half = density(mod, "half", ps, cs, spec, nthreads, params)[0]
        np.testing.assert_allclose(rho_full, ref, rtol=1e-12, atol=0)
        np.testing.assert_allclose(rho_half, rho_full, rtol=1e-12, atol=0)


THIN_CASES = [(2, (True, False)), (3, (True, False, False)), (3, (False, True, False)),
              (3, (True, True, False))]


@pytest.mark.parametrize("dim,per", THIN_CASES, ids=[pid(d, p) for d, p in THIN_CASES])
def test_periodic_with_one_cell_thin_closed_axes(dim, per):
    pos, lower, upper, H = periodic_cloud(dim, per, "thin", seed=2, n=400)
    spec, cs, order, ps = binned(pos, lower, upper, H, per)
    assert spec.dims[dim - 1] == 1 or (dim == 3 and spec.dims[2] == 1)
    P, B = spec.periodic, spec.box
    brute = {(i, j) for i, j in pairs_brute(pos, H, P, B)}
    half = pairs_half(ps, cs, spec.dims, P, B, H)
    assert as_original(half, order) == brute and len(half) == len(brute)
    assert count_neighbours(ps, cs, spec.dims, P, B, H) == 2 * len(brute)
    mod = load(combo(dim, per))
    params = params_for(mod, dim, H, 1.0)
    rho_full = density(mod, "full", ps, cs, spec, THREADS, params)[0]
    rho_half = density(mod, "half", ps, cs, spec, THREADS, params)[0]
    d2 = min_image_d2(ps, spec)[0]
    i, j = np.nonzero(d2 < H * H)
    k = KERNELS[KERNEL]
    w = np.array([k.f(float(q)) for q in np.sqrt(d2[i, j]) / H])
    ref = k.norm(dim, H) * np.bincount(i, weights=w, minlength=ps.shape[1])
    np.testing.assert_allclose(rho_full, ref, rtol=1e-12, atol=0)
    np.testing.assert_allclose(rho_half, ref, rtol=1e-12, atol=0)


def brute_forces(ps, vel, rho, p, params, spec, H):
    """Pressure (symmetric) + Monaghan accelerations by minimum-image brute force, and
    per particle the sum of |pair terms|."""
    k = KERNELS[KERNEL]
    d2, d = min_image_d2(ps, spec)
    i, j = np.nonzero((d2 < H * H) & (d2 > 0))
    xij = d[i, j]
    vij = (vel.T)[i] - (vel.T)[j]
    r2 = d2[i, j]
    xv = (xij * vij).sum(-1)
    pr2 = p / rho**2
    h = 0.5 * H
    mu = h * xv / (r2 + 0.01 * h * h)
    pi_ij = np.where(xv < 0, -(params.alpha_c0_h / h) * mu / (0.5 * (rho[i] + rho[j])),
                     0.0)
    gw = params.g_norm * np.array([k.dfq(float(q)) for q in np.sqrt(r2) / H])
    term = -params.mass * (pr2[i] + pr2[j] + pi_ij)[:, None] * gw[:, None] * xij
    n = ps.shape[1]
    acc = np.stack([np.bincount(i, weights=term[:, a], minlength=n) for a in range(ps.shape[0])])
    scale = np.stack([np.bincount(i, weights=np.abs(term[:, a]), minlength=n)
                      for a in range(ps.shape[0])])
    return acc, scale


@pytest.mark.parametrize("dim,per", [(2, (True, True)), (2, (True, False)),
                                     (3, (True, True, True)), (3, (True, False, True))],
                         ids=lambda v: str(v))
def test_periodic_forces_half_full_brute(dim, per):
    mod = load(combo(dim, per))
    pos, lower, upper, H = periodic_cloud(dim, per, seed=9)
    spec, cs, order, ps = binned(pos, lower, upper, H, per)
    n = ps.shape[1]
    rng = np.random.default_rng(1)
    vel = np.ascontiguousarray(rng.standard_normal((dim, n)))
    rho = rng.uniform(900.0, 1100.0, n)
    p = rng.uniform(-2e4, 2e5, n)
    params = params_for(mod, dim, H, 1000.0 * (H / 2.6) ** dim)
    ref, scale = brute_forces(ps, vel, rho, p, params, spec, H)
    for search in ("half", "full"):
        _, nl, cnt, gr = density(mod, search, ps, cs, spec, THREADS, params)
        aux = np.zeros((mod.N_AUX, n))
        aux[mod.AUX_P] = p
        aux[mod.AUX_INV_RHO] = 1.0 / rho
        aux[mod.AUX_PR2] = p / rho**2
        acc = np.full_like(ps, np.nan)
        getattr(mod, f"forces_{search}")(ps, vel, aux, cs, spec.dims, spec.periodic, spec.box,
                                         gr, params, np.zeros(dim), nl, cnt, acc)
        assert np.all(np.abs(acc - ref) <= 1e-12 * scale), search


# ---- a periodic lattice ------------------------------------------------------------------
def vec(v):
    return "[" + ", ".join(f"{x:.17g}" for x in v) + "]"


def lattice_case(dim, upper, dx, search="half", h_over_dx=2.0, velocity=None, alpha=0.1):
    """A fully periodic box filled with a lattice, no gravity."""
    vel = f"velocity = {vec(velocity)}\n" if velocity is not None else ""
    return load_case_text(f"""
[domain]
dimension = {dim}
lower = {vec([0.0] * dim)}
upper = {vec(upper)}
periodic = [{", ".join(["true"] * dim)}]
[particles]
dx = {dx!r}
h_over_dx = {h_over_dx!r}
search = "{search}"
[fluid]
c0 = 20.0
[viscosity.monaghan]
alpha = {alpha!r}
[forces]
gravity = {vec([0.0] * dim)}
[time]
end = 1.0
[[blocks]]
lower = {vec([0.0] * dim)}
upper = {vec(upper)}
{vel}""")


LATTICES = [(2, [0.24, 0.32], 0.02, 2.0), (2, [0.26, 0.26], 0.02, 2.6),
            (3, [0.2, 0.15, 0.2], 0.025, 2.0), (3, [0.2, 0.2, 0.25], 0.025, 1.7)]
LATTICE_IDS = [f"{d}d-kappa{k}" for d, _, _, k in LATTICES]


def lattice_solver(dim, upper, dx, kappa, search, shift):
    case = lattice_case(dim, upper, dx, search, kappa)
    model = derive(case)
    pos, vel, kind = initial_particles(case)
    # Shift the whole lattice by a fraction of dx, wrapping it across the faces: the
    # density must not notice where the box's faces are.
    pos = pos + (shift * dx)[:dim, None]
    wrap_positions(pos, model.grid.lower, model.grid.length, model.grid.periodic)
    return Solver(model, np.ascontiguousarray(pos), vel, kind, threads=THREADS), model


@pytest.mark.parametrize("search", ["half", "full"])
@pytest.mark.parametrize("dim,upper,dx,kappa", LATTICES, ids=LATTICE_IDS)
def test_periodic_lattice_uniform_density_and_zero_force(dim, upper, dx, kappa, search):
    for shift in (np.zeros(3), np.array([0.37, -0.61, 0.5])):
        s, model = lattice_solver(dim, upper, dx, kappa, search, shift)
        assert model.planes.shape[0] == 0  # no walls
        s.compute()
        # Every particle has the lattice's density, rho0 by the mass calibration: sums of
        # <= ~100 terms in different orders, positions rounded to ~eps L.
        np.testing.assert_allclose(s.rho, model.rho0, rtol=1e-13, atol=0)
        # at rest, p(rho0) = 0 and nothing moves
        assert np.all(np.abs(s.acc) <= 1e-9)
        # A uniform pressure instead of the lattice's zero one: every pair term has a
        # mirror image, the forces cancel to round-off (the pair terms are ~m 2 p/rho0^2 |gW| r).
        p0 = 1.0e5
        s.aux[fused.AUX_P] = p0
        s.aux[fused.AUX_INV_RHO] = 1.0 / model.rho0
        s.aux[fused.AUX_PR2] = p0 / model.rho0**2
        acc = np.full_like(s.pos, np.nan)
        getattr(s.mod, f"forces_{search}")(
            s.pos, s.vel, s.aux, s.grid.cell_start, model.grid.dims, model.grid.periodic,
            model.grid.box, s.neighbours.groups, model.params, np.zeros(dim), s.nl, s.cnt, acc)
        k = KERNELS[model.combination.gradient_kernel]
        q = np.linspace(0, 1, 2001)
        gmax = max(abs(k.dfq(float(x)) * x) for x in q) * model.params.g_norm * model.H
        term = model.mass * 2 * p0 / model.rho0**2 * gmax
        assert np.all(np.isfinite(acc))
        assert np.abs(acc).max() <= 1e3 * EPS * term, np.abs(acc).max() / term


# ---- a fully periodic run ----------------------------------------------------------------
def pair_scale(s):
    """sum_ij m |t_ij| of the symmetric pressure + Monaghan pair accelerations (minimum
    image), the scale of the pair sums' round-off."""
    md = s.model
    acc, scale = brute_forces(s.pos, s.vel, s.rho, s.aux[fused.AUX_P], md.params, md.grid,
                              md.H)
    return md.mass * scale.sum()


def momentum(s):
    return np.array([s.model.mass * math.fsum(row) for row in s.vel])


@pytest.mark.parametrize("integrator", ["symplectic_euler", "velocity_verlet"])
@pytest.mark.parametrize("search", ["half", "full"])
@pytest.mark.parametrize("dim", [2, 3])
def test_periodic_run_conserves_momentum(dim, search, integrator):
    if dim == 2:
        upper, dx = [0.3, 0.24], 0.02
    else:
        upper, dx = [0.2, 0.15, 0.2], 0.025
    mean = np.array([0.8, -0.5, 0.3])[:dim]
    case = lattice_case(dim, upper, dx, search, velocity=mean, alpha=0.1)
    model = derive(case)
    pos, vel, kind = initial_particles(case)
    rng = np.random.default_rng(dim)
    # Lattice shifted to the upper faces (particles 0.01 dx inside), jittered, random
    # velocities: pressures vary, pairs approach (Monaghan acts), particles cross faces.
    pos = pos + 0.49 * dx + 0.05 * dx * rng.uniform(-1, 1, pos.shape)
    wrap_positions(pos, model.grid.lower, model.grid.length, model.grid.periodic)
    vel = vel + 0.5 * rng.standard_normal(vel.shape)
    vel0 = vel.copy()  # the solver reuses the arrays it is given
    s = Solver(model, np.ascontiguousarray(pos), np.ascontiguousarray(vel), kind,
               threads=THREADS, integrator=integrator)
    p0 = momentum(s)
    start = s.by_id(s.pos).copy()
    budget = 0.0
    t = []
    for step in range(30):
        s.compute()
        T = pair_scale(s)
        v1 = np.abs(s.vel).sum()
        a1 = np.abs(s.acc).sum()
        dt = s.step()
        t.append(dt)
        # pair sums: t_ji = -t_ij exactly, only the accumulation round-off (<= 100 terms)
        # is left; the update v + dt a: a rounding or two per entry (twice for Verlet).
        budget += 101 * EPS * dt * T + 4 * EPS * model.mass * (v1 + dt * a1)
        err = np.abs(momentum(s) - p0).sum()
        assert err <= budget, f"step {step}: {err:.3g} > {budget:.3g}"
        assert np.all(np.isfinite(s.vel))
    # non-trivial: the velocities changed by far more than the budget, and particles went
    # through the periodic faces (their positions jumped by about a box length)
    assert np.abs(s.by_id(s.vel) - vel0).sum() * model.mass > 1e6 * budget
    jump = np.abs(s.by_id(s.pos) - start) > 0.5 * model.grid.length[:dim, None]
    assert jump.any(axis=1).all()
    lo = model.grid.lower[:, None]
    assert np.all((s.pos >= lo) & (s.pos <= lo + model.grid.length[:dim, None]))
