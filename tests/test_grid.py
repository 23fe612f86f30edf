"""Neighbour search (spec section 8): half and full stencils against brute force, the
density and force passes of both visitations, and the even/odd slab phases."""
import subprocess
import sys
import textwrap

import numba
import numpy as np
import pytest

from sphcli.compile import Combination, load
from sphcli.grid import (
    SEARCH_MODES,
    NeighbourGrid,
    cell_groups,
    count_neighbours,
    make_grid,
    pairs_brute,
    pairs_full,
    pairs_half,
    phase_groups,
)
from sphcli.kernels import KERNELS
from sphcli.physics.layout import PassParams
from timeouts import scaled

EPS = np.finfo(np.float64).eps
KERNEL = "wendland_c2"


@pytest.fixture(autouse=True)
def all_threads():
    """Run the passes on every thread numba has (an earlier test may have lowered it), so
    that a race between slab phases would show."""
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)


def combo(dim):
    return Combination(dim=dim, density_kernel=KERNEL, gradient_kernel=KERNEL,
                       eos_func="tait7", monaghan=True)


def vec(fn, q):
    return np.array([fn(float(x)) for x in q])


def cell_ranges(ncells, nthreads, rng=None):
    """(nthreads + 1,) boundaries of contiguous cell ranges: even, or random (some empty)."""
    if rng is None:
        return np.linspace(0, ncells, nthreads + 1).round().astype(np.int64)
    inner = np.sort(rng.integers(0, ncells + 1, nthreads - 1))
    return np.concatenate(([0], inner, [ncells])).astype(np.int64)


def groups(search, cs, dims, nthreads, rng=None, dim=None):
    """The work split a pass takes (SEARCH_MODES[search].groups); for the gather, with rng,
    a random split into contiguous cell ranges instead (any split must give the same).
    dim defaults to 3 unless dims[2] == 1."""
    dim = dim or (3 if dims[2] > 1 else 2)
    if search == "full" and rng is not None:
        return cell_ranges(cs.size - 1, nthreads, rng)
    return SEARCH_MODES[search].groups(cs, dims, nthreads, dim)


def binned(pos, lower, upper, H, periodic=None):
    spec = make_grid(lower, upper, H, periodic)
    grid = NeighbourGrid(spec, pos.shape[1])
    order = grid.sort(pos).copy()
    ps = np.ascontiguousarray(pos[:, order])
    return spec, grid.cell_start.copy(), order, ps


def pass_params(mod, dim, H, mass=1.0, kernel=KERNEL):
    """A params array with what the density pass reads (and the kernel gradient norm)."""
    return PassParams.make(mass=mass, inv_h=1.0 / H, h2=H * H,
                           w_norm=KERNELS[kernel].norm(dim, H),
                           g_norm=KERNELS[kernel].sigma[dim] / H ** (dim + 2))


def run_density(mod, search, ps, cs, spec, gr, params, cap=4):
    """One density pass of the given mode, starting from a too-small neighbour-list
    capacity and growing it as the solver does (with a margin: a list exactly at capacity
    is test_list_exactly_at_capacity's). Returns rho, near, nl, cnt, longest and how many
    passes it took."""
    fn = getattr(mod, f"density_{search}")
    n = ps.shape[1]
    rho = np.full(n, np.nan)
    near = np.zeros((2, n))
    cnt = np.full(n, -1, dtype=np.int64)
    passes = 0
    while True:
        nl = np.zeros((n, cap), dtype=np.uint32)
        longest = fn(ps, cs, spec.dims, spec.periodic, spec.box, gr, params, rho, near, nl,
                     cnt)
        passes += 1
        if longest <= cap:
            return rho, near, nl, cnt, longest, passes
        cap = int(longest * 1.25) + 4


# ---- particle clouds: (pos (dim, n), lower, upper, H) ------------------------------------
def cloud(kind, dim, seed=0):
    rng = np.random.default_rng(seed + 17 * dim)
    lower = np.zeros(dim)
    upper = np.ones(dim)
    H = 0.1 if dim == 2 else 0.15
    n = 600 if dim == 2 else 1000
    if kind == "uniform":
        x = rng.uniform(lower, upper, size=(n, dim))
    elif kind == "offset_box":  # non-zero lower corner, box not a multiple of H
        lower = np.array([-0.35, 0.2, -1.1])[:dim]
        upper = lower + np.array([0.93, 0.71, 0.66])[:dim]
        x = rng.uniform(lower, upper, size=(n, dim))
    elif kind == "clustered":  # a few tight blobs: many particles per cell, most cells empty
        centres = rng.uniform(0.1, 0.9, size=(4, dim))
        x = np.concatenate([c + 0.3 * H * rng.standard_normal((n // 4, dim)) for c in centres])
    elif kind == "outside":  # a box half the cloud's size: clamped into the border cells
        x = rng.uniform(-0.5, 1.5, size=(n, dim))
        x[:5] = 1e3 * rng.standard_normal((5, dim))  # far away: must still bin
    elif kind == "empty_cells":  # fluid in one corner, a few stragglers elsewhere
        x = np.concatenate([rng.uniform(0, 0.3, size=(n - 10, dim)),
                            rng.uniform(0, 1, size=(10, dim))])
    elif kind == "on_boundaries":  # lattice at cell / 2: half the particles on cell faces,
        H = 0.1                    # pairs at exactly r = H along the axes
        m = 21 if dim == 2 else 11
        step = 0.05 if dim == 2 else 0.1
        g = np.meshgrid(*[np.arange(m) * step] * dim, indexing="ij")
        x = np.stack([a.ravel() for a in g], -1)
        x = np.concatenate([x, rng.uniform(0, 1, size=(50, dim))])
        x[-1] = upper  # on the upper face itself
    elif kind.startswith("thin"):  # boxes under 3 cells along some axes
        H = 0.1
        upper = {
            ("thin_a", 2): [1.0, 0.15], ("thin_b", 2): [0.05, 1.0], ("thin_c", 2): [1.0, 0.25],
            ("thin_d", 2): [0.05, 0.05],
            ("thin_a", 3): [1.0, 0.12, 1.0], ("thin_b", 3): [0.25, 1.0, 0.35],
            ("thin_c", 3): [0.05, 0.05, 1.0], ("thin_d", 3): [0.18, 0.18, 0.18],
            # nz = 1 in 3D: see test_half_stencil_passes_3d_single_z_slab
            ("thin_z1", 3): [1.0, 1.0, 0.08], ("thin_z1b", 3): [0.3, 0.5, 0.15],
        }[(kind, dim)]
        upper = np.array(upper)
        x = rng.uniform(lower, upper, size=(n // 2, dim))
    else:
        raise KeyError(kind)
    return np.ascontiguousarray(x.T), lower, upper, H


KINDS = ["uniform", "offset_box", "clustered", "outside", "empty_cells", "on_boundaries",
         "thin_a", "thin_b", "thin_c", "thin_d"]
CASES = [(k, d) for d in (2, 3) for k in KINDS] + [("thin_z1", 3), ("thin_z1b", 3)]
# The production half-stencil passes crash for 3D grids with nz = 1 (see below); the pair
# helpers do not use the slab phases and are tested on those grids too.
PASS_CASES = [c for c in CASES if not c[0].startswith("thin_z1")]


def ids(cases):
    return [f"{k}-{d}d" for k, d in cases]


def as_original(pairs, order):
    """Unordered pairs of original indices."""
    p = np.array(pairs, dtype=np.int64).reshape(-1, 2)
    o = order[p]
    return set(zip(np.minimum(o[:, 0], o[:, 1]).tolist(), np.maximum(o[:, 0], o[:, 1]).tolist()))


@pytest.mark.parametrize("kind,dim", CASES, ids=ids(CASES))
def test_stencils_match_brute_force(kind, dim):
    pos, lower, upper, H = cloud(kind, dim)
    spec, cs, order, ps = binned(pos, lower, upper, H)
    assert np.all(spec.dims[:dim] >= 1)
    assert np.all((spec.cell[:dim] >= H * (1 - 1e-12)) | (spec.dims[:dim] == 1))
    per, box = spec.periodic, spec.box
    assert not per.any()
    brute = pairs_brute(pos, H, per, box)
    assert len(brute) > 0
    brute_set = {(i, j) for i, j in brute}
    half = pairs_half(ps, cs, spec.dims, per, box, H)
    full = pairs_full(ps, cs, spec.dims, per, box, H)
    assert len(half) == len(set(half)), "a pair visited twice by the half stencil"
    assert len(full) == len(set(full)), "an ordered pair visited twice by the full stencil"
    assert as_original(half, order) == brute_set
    # each unordered pair once: no (i, j) and (j, i) both
    assert len(as_original(half, order)) == len(half)
    # full pairs are exactly the symmetric closure of the half pairs
    closure = set(half) | {(j, i) for i, j in half}
    assert set(full) == closure
    assert count_neighbours(ps, cs, spec.dims, per, box, H) == len(full) == 2 * len(brute)


def test_make_grid_cells_at_least_H():
    for lower, upper, H in [([0, 0], [1, 1], 0.1), ([0, 0, 0], [1.0, 0.3, 0.05], 0.1),
                            ([-1, 2], [3.3, 2.7], 0.23), ([0, 0], [0.05, 1], 0.1),
                            ([0, 0, 0], [0.7, 0.29, 1.3], 0.1), ([0.1, 0.2], [0.4, 0.5], 0.1)]:
        spec = make_grid(lower, upper, H)
        d = len(lower)
        L = np.asarray(upper, dtype=float) - np.asarray(lower, dtype=float)
        assert spec.cell.shape == (3,) and spec.dims.shape == (3,)
        assert np.all(spec.dims[d:] == 1)
        assert not spec.periodic.any()
        np.testing.assert_array_equal(spec.length[:d], L)
        np.testing.assert_array_equal(spec.box[:d], L)
        np.testing.assert_allclose(spec.box[3:3 + d], 1.0 / L, rtol=1e-15)
        # Each cell at least H (up to an ulp: 0.3 / 3 rounds to just under 0.1), unless the
        # box is shorter than H and is one cell; and as many cells as fit: one more would
        # make them shorter than H.
        c = spec.cell[:d]
        n = spec.dims[:d]
        assert np.all((c >= H * (1 - 1e-12)) | ((n == 1) & (L < H)))
        assert np.all(L / (n + 1) < H)
        # the cells tile the box exactly
        np.testing.assert_allclose(n * c, L, rtol=1e-15)


def test_sort_is_a_stable_counting_sort():
    pos, lower, upper, H = cloud("clustered", 3)
    spec, cs, order, ps = binned(pos, lower, upper, H)
    assert np.array_equal(np.sort(order), np.arange(pos.shape[1]))
    assert cs[0] == 0 and cs[-1] == pos.shape[1] and np.all(np.diff(cs) >= 0)
    # every particle lies in (or is clamped to) the cell it was put in
    c = np.repeat(np.arange(cs.size - 1), np.diff(cs))
    ijk = np.stack([c % spec.dims[0], (c // spec.dims[0]) % spec.dims[1],
                    c // (spec.dims[0] * spec.dims[1])])[:3]
    expect = np.clip(np.floor((ps - lower[:, None]) / spec.cell[:3, None]), 0,
                     spec.dims[:3, None] - 1)
    assert np.array_equal(ijk, expect.astype(np.int64))
    # stable: within a cell, original order is kept
    for a, b in zip(cs[:-1], cs[1:]):
        assert np.all(np.diff(order[a:b]) > 0)


# ---- density -----------------------------------------------------------------------------
def brute_density(pos, H, mass):
    k = KERNELS[KERNEL]
    x = pos.T
    d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(-1)
    i, j = np.nonzero(d2 < H * H)  # includes i == j: the self term
    w = vec(k.f, np.sqrt(d2[i, j]) / H)
    return mass * k.norm(pos.shape[0], H) * np.bincount(i, weights=w, minlength=x.shape[0])


@pytest.mark.parametrize("kind,dim", PASS_CASES, ids=ids(PASS_CASES))
def test_density_half_full_brute(kind, dim):
    mod = load(combo(dim))
    pos, lower, upper, H = cloud(kind, dim)
    spec, cs, order, ps = binned(pos, lower, upper, H)
    mass = 0.37
    params = pass_params(mod, dim, H, mass)
    ref = brute_density(ps, H, mass)
    rng = np.random.default_rng(1)
    # Sums of <= 300 positive terms in different orders: relative error <= 300 eps ~ 7e-14.
    for nthreads, r in ((2, None), (3, rng), (1, None), (7, None), (5, rng)):
        gf = groups("full", cs, spec.dims, nthreads, r, dim)
        rho_full, _, nl, cnt, longest, passes = run_density(mod, "full", ps, cs, spec, gf,
                                                            params)
        np.testing.assert_allclose(rho_full, ref, rtol=1e-12, atol=0)
        # the longest list is what the lists hold; a first pass with capacity 4 overflowed
        assert longest == cnt.max() and passes == (2 if longest > 4 else 1)
        gh = groups("half", cs, spec.dims, nthreads, None, dim)
        rho_half, _, nl, cnt, longest, passes = run_density(mod, "half", ps, cs, spec, gh,
                                                            params)
        np.testing.assert_allclose(rho_half, rho_full, rtol=1e-12, atol=0)
        assert longest == cnt.max() and passes == (2 if longest > 4 else 1)


LIST_CASES = [(k, d) for d in (2, 3) for k in ("uniform", "clustered", "outside",
                                               "on_boundaries", "thin_b", "thin_d")]


@pytest.mark.parametrize("kind,dim", LIST_CASES, ids=ids(LIST_CASES))
def test_neighbour_lists(kind, dim):
    """The density passes' lists: full lists hold exactly each particle's neighbours, half
    lists each pair once, at a particle whose slab is the pair's lower one (what lets the
    later passes keep the even/odd phases)."""
    mod = load(combo(dim))
    pos, lower, upper, H = cloud(kind, dim)
    spec, cs, order, ps = binned(pos, lower, upper, H)
    params = pass_params(mod, dim, H)
    n = ps.shape[1]
    per, box = spec.periodic, spec.box
    half_pairs = set(pairs_half(ps, cs, spec.dims, per, box, H))
    full_pairs = set(pairs_full(ps, cs, spec.dims, per, box, H))
    nslab = int(spec.dims[dim - 1])
    per_slab = int(np.prod(spec.dims[:dim - 1]))
    slab = np.repeat(np.arange(cs.size - 1), np.diff(cs)) // per_slab
    for search, expect in (("full", full_pairs), ("half", half_pairs)):
        gr = groups(search, cs, spec.dims, 3, None, dim)
        _, _, nl, cnt, longest, _ = run_density(mod, search, ps, cs, spec, gr, params)
        assert np.all(cnt >= 0) and longest == cnt.max()
        got = [(i, int(j)) for i in range(n) for j in nl[i, :cnt[i]]]
        assert len(got) == len(set(got)), f"{search}: a neighbour listed twice"
        assert set(got) == expect
        if search == "half":
            a = np.array(got).reshape(-1, 2)
            assert np.all(np.isin((slab[a[:, 1]] - slab[a[:, 0]]) % max(nslab, 1), [0, 1]))


# Regression: a list holding exactly its capacity once lost its last entry silently.
@pytest.mark.parametrize("search", ["full", "half"])
@pytest.mark.parametrize("dim", [2, 3])
def test_list_exactly_at_capacity(dim, search):
    mod = load(combo(dim))
    pos, lower, upper, H = cloud("offset_box", dim)
    spec, cs, order, ps = binned(pos, lower, upper, H)
    params = pass_params(mod, dim, H, 0.37)
    gr = groups(search, cs, spec.dims, 2, None, dim)
    longest = run_density(mod, search, ps, cs, spec, gr, params)[4]
    rho, _, nl, cnt, got, passes = run_density(mod, search, ps, cs, spec, gr, params,
                                               cap=longest)
    # A list exactly at capacity is reported as overflow, so the lists are grown once.
    assert passes == 2 and got == longest
    ref = run_density(mod, search, ps, cs, spec, gr, params, cap=longest + 1)
    np.testing.assert_array_equal(nl[:, :longest], ref[2][:, :longest])
    np.testing.assert_allclose(rho, brute_density(ps, H, 0.37), rtol=1e-12, atol=0)


_CRASH_SCRIPT = textwrap.dedent("""
    import sys, numpy as np
    sys.path[:0] = {path!r}
    import test_grid as T
    mod = T.load(T.combo(3))
    pos, lower, upper, H = T.cloud({kind!r}, 3)
    spec, cs, order, ps = T.binned(pos, lower, upper, H)
    params = T.pass_params(mod, 3, H)
    params = params._replace(eta2=1e-4)
    gh = T.phase_groups(cs, spec.dims, 2, 3)
    gf = T.cell_groups(cs, spec.dims, 2, 3)
    a = T.run_density(mod, "full", ps, cs, spec, gf, params)[0]
    rho, near, nl, cnt = T.run_density(mod, "half", ps, cs, spec, gh, params)[:4]
    ok = np.allclose(a, rho, rtol=1e-12, atol=0)
    acc = np.zeros_like(ps)
    aux = np.ones((mod.N_AUX, ps.shape[1]))
    mod.forces_half(ps, np.zeros_like(ps), aux, cs, spec.dims, spec.periodic, spec.box, gh,
                    params, np.zeros(3), nl, cnt, acc)
    ok = ok and np.all(np.isfinite(acc))
    sys.exit(0 if ok else 3)
""")


# Regression: a 3D grid one cell thick along z (dims[2] == 1) was once split as if 2D.
@pytest.mark.parametrize("kind", ["thin_z1", "thin_z1b"])
def test_half_stencil_passes_3d_single_z_slab(kind):
    # Run in a child process: the failure is a segmentation fault, not an exception.
    import os
    here = os.path.dirname(os.path.abspath(__file__))
    res = subprocess.run([sys.executable, "-c", _CRASH_SCRIPT.format(path=[here], kind=kind)],
                         capture_output=True, text=True, timeout=scaled(120))
    assert res.returncode == 0, f"child exited {res.returncode}: {res.stderr[-500:]}"


# ---- forces ------------------------------------------------------------------------------
def random_state(dim, seed=5, kind="uniform"):
    pos, lower, upper, H = cloud(kind, dim, seed)
    spec, cs, order, ps = binned(pos, lower, upper, H)
    n = ps.shape[1]
    rng = np.random.default_rng(seed)
    vel = np.ascontiguousarray(rng.standard_normal((dim, n)))
    rho = rng.uniform(900.0, 1100.0, n)
    p = rng.uniform(-2e4, 2e5, n)
    pr2 = p / rho**2
    mass = 1000.0 * (H / 2.6) ** dim
    c0, alpha, h = 30.0, 0.1, 0.5 * H
    mod = load(combo(dim))
    params = pass_params(mod, dim, H, mass)
    params = params._replace(alpha_c0_h=alpha * c0 * h, eta2=0.01 * h * h)
    gravity = np.zeros(dim)
    gravity[-1] = -9.81
    return mod, spec, cs, ps, vel, rho, pr2, params, gravity, H


def make_aux(mod, rho, p):
    """The eos pass's per-particle rows for given densities and pressures."""
    aux = np.zeros((mod.N_AUX, rho.size))
    aux[mod.AUX_P] = p
    aux[mod.AUX_INV_RHO] = 1.0 / rho
    aux[mod.AUX_PR2] = p / rho**2
    return aux


def forces(mod, search, ps, vel, rho, pr2, cs, spec, gr, params, gravity):
    """Density pass (for the neighbour lists) then the force pass of one mode, with the
    given densities and pressures (p = pr2 rho^2) in place of the eos pass's."""
    nl, cnt = run_density(mod, search, ps, cs, spec, gr, params)[2:4]
    aux = make_aux(mod, rho, pr2 * rho**2)
    aux[mod.AUX_PR2] = pr2
    acc = np.full_like(ps, np.nan)
    getattr(mod, f"forces_{search}")(ps, vel, aux, cs, spec.dims, spec.periodic, spec.box, gr,
                                    params, gravity, nl, cnt, acc)
    return acc


def brute_forces(ps, vel, rho, pr2, params, gravity, H, mod):
    """Reference accelerations from the spec's formulas (section 5), O(N^2) in numpy,
    and per particle the sum of |pair terms| (the scale of its round-off)."""
    k = KERNELS[KERNEL]
    x = ps.T
    v = vel.T
    d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(-1)
    i, j = np.nonzero((d2 < H * H) & (d2 > 0))
    xij = x[i] - x[j]
    vij = v[i] - v[j]
    r2 = d2[i, j]
    xv = (xij * vij).sum(-1)
    c = pr2[i] + pr2[j]
    h = 0.5 * H
    alpha_c0 = params.alpha_c0_h / h
    mu = h * xv / (r2 + 0.01 * h * h)
    pi_ij = np.where(xv < 0, -alpha_c0 * mu / (0.5 * (rho[i] + rho[j])), 0.0)
    gw = k.sigma[ps.shape[0]] / H ** (ps.shape[0] + 2) * vec(k.dfq, np.sqrt(r2) / H)
    term = -params.mass * (c + pi_ij)[:, None] * gw[:, None] * xij
    n = x.shape[0]
    acc = np.stack([np.bincount(i, weights=term[:, a], minlength=n) for a in range(x.shape[1])])
    scale = np.stack([np.bincount(i, weights=np.abs(term[:, a]), minlength=n)
                      for a in range(x.shape[1])])
    return acc + gravity[:, None], scale + np.abs(gravity)[:, None]


FORCE_CASES = [(k, d) for d in (2, 3) for k in ("uniform", "clustered", "outside", "thin_b")]


@pytest.mark.parametrize("kind,dim", FORCE_CASES, ids=ids(FORCE_CASES))
def test_forces_half_full_brute(kind, dim):
    mod, spec, cs, ps, vel, rho, pr2, params, gravity, H = random_state(dim, kind=kind)
    ref, scale = brute_forces(ps, vel, rho, pr2, params, gravity, H, mod)
    # Each acceleration is a sum of <= ~300 pair terms, each a product/quotient chain of
    # ~20 roundings: the error is <= (300 + 20) eps sum_j |term_j| ~ 7e-14 of the scale.
    tol = 1e-12 * scale
    rng = np.random.default_rng(2)
    for nthreads, r in ((2, None), (3, rng), (1, None), (7, None)):
        acc_full = forces(mod, "full", ps, vel, rho, pr2, cs, spec,
                          groups("full", cs, spec.dims, nthreads, r, dim), params, gravity)
        assert np.all(np.abs(acc_full - ref) <= tol)
        acc_half = forces(mod, "half", ps, vel, rho, pr2, cs, spec,
                          groups("half", cs, spec.dims, nthreads, None, dim), params, gravity)
        assert np.all(np.abs(acc_half - ref) <= tol)
        assert np.all(np.abs(acc_half - acc_full) <= 2 * tol)
    # the viscous branch was exercised: some pairs approach, some recede
    assert np.any(np.abs(ref - gravity[:, None]) > 0)


def test_monaghan_term_only_for_approaching_pairs():
    # Two particles, zero pressure: receding -> no force; approaching -> repulsion.
    dim = 2
    mod = load(combo(dim))
    H = 0.1
    pos = np.ascontiguousarray([[0.5, 0.53], [0.5, 0.5]])
    spec, cs, order, ps = binned(pos, [0, 0], [1, 1], H)
    params = pass_params(mod, dim, H)
    params = params._replace(alpha_c0_h=1.0, eta2=1e-6)
    rho = np.full(2, 1000.0)
    pr2 = np.zeros(2)
    gr = phase_groups(cs, spec.dims, 1, 2)
    x = ps[0]
    for sign in (+1, -1):  # +1: receding, -1: approaching
        vel = np.zeros_like(ps)
        vel[0] = sign * np.sign(x - x.mean())
        acc = forces(mod, "half", ps, vel, rho, pr2, cs, spec, gr, params, np.zeros(2))
        if sign > 0:
            assert np.all(acc == 0.0)
        else:
            # pushed apart: acceleration along the outward direction of each particle
            assert np.all(acc[0] * np.sign(x - x.mean()) > 0)
            assert acc[0].sum() == pytest.approx(0.0, abs=1e-12 * np.abs(acc[0]).max())


# ---- phase groups ------------------------------------------------------------------------
def slab_lists(groups):
    """For each phase, each thread's list of slabs."""
    return [[[p + 2 * k for k in range(groups[p, g], groups[p, g + 1])]
             for g in range(groups.shape[1] - 1)] for p in range(2)]


PG_CASES = [(k, d) for d in (2, 3) for k in ("uniform", "clustered", "empty_cells", "thin_a",
                                             "thin_c", "thin_d")]


@pytest.mark.parametrize("nthreads", [1, 2, 3, 4, 7, 64])
@pytest.mark.parametrize("kind,dim", PG_CASES, ids=ids(PG_CASES))
def test_phase_groups(kind, dim, nthreads):
    pos, lower, upper, H = cloud(kind, dim)
    spec, cs, order, ps = binned(pos, lower, upper, H)
    dims = spec.dims
    gr = phase_groups(cs, dims, nthreads, dim)
    assert gr.shape == (2, nthreads + 1)
    nslab = int(dims[dim - 1])
    per_slab = int(np.prod(dims[: dim - 1]))
    counts = np.diff(cs[::per_slab][: nslab + 1])
    assert counts.sum() == ps.shape[1]
    lists = slab_lists(gr)
    for p in range(2):
        assert gr[p, 0] == 0 and np.all(np.diff(gr[p]) >= 0)
        flat = [s for lst in lists[p] for s in lst]
        # every slab of this parity assigned to exactly one thread, in order (contiguous)
        assert flat == list(range(p, nslab, 2))
        for lst in lists[p]:
            assert all(b - a == 2 for a, b in zip(lst, lst[1:]))
        # race check: a half-stencil pair writes its slab and the next one, so two threads
        # of one phase must never hold slabs closer than 2 apart
        for a in range(nthreads):
            for b in range(a + 1, nthreads):
                for sa in lists[p][a]:
                    for sb in lists[p][b]:
                        assert abs(sa - sb) >= 2
                wa = {s + o for s in lists[p][a] for o in (0, 1)}
                wb = {s + o for s in lists[p][b] for o in (0, 1)}
                assert not wa & wb
        # balance: each thread's load exceeds the fair share by less than one slab
        c = counts[p::2]
        loads = [c[gr[p, g]:gr[p, g + 1]].sum() for g in range(nthreads)]
        assert sum(loads) == c.sum()
        assert max(loads) <= c.sum() / nthreads + (c.max() if c.size else 0)
    # both phases together: every slab exactly once
    assert sorted(s for p in range(2) for lst in lists[p] for s in lst) == list(range(nslab))


@pytest.mark.parametrize("nthreads", [1, 2, 3, 7, 64])
@pytest.mark.parametrize("kind,dim", PG_CASES, ids=ids(PG_CASES))
def test_cell_groups(kind, dim, nthreads):
    pos, lower, upper, H = cloud(kind, dim)
    spec, cs, order, ps = binned(pos, lower, upper, H)
    gr = cell_groups(cs, spec.dims, nthreads, dim)
    ncells = cs.size - 1
    assert gr.shape == (nthreads + 1,)
    # contiguous ranges covering every cell exactly once
    assert gr[0] == 0 and gr[-1] == ncells and np.all(np.diff(gr) >= 0)
    # balance: each range holds less than the fair share plus one cell's particles
    loads = cs[gr[1:]] - cs[gr[:-1]]
    assert loads.sum() == ps.shape[1]
    assert loads.max() <= ps.shape[1] / nthreads + np.diff(cs).max()
