"""The pressure-gradient forms (spec section 3) and the optional pair terms (spec 5.1-5.3):
which conserve momentum, which are exact for a constant field, and where each term
vanishes.

The pair terms are isolated by their parameters: one combination with every switch on
(laminar, PSE, near-pressure, Monaghan, buoyancy) and all but one coefficient zero, so that
a handful of compiled modules serve every test."""
import math

import numba
import numpy as np
import pytest

from sphcli.case import load_case_text
from sphcli.compile import Combination, load
from sphcli.grid import SEARCH_MODES, NeighbourGrid, make_grid
from sphcli.kernels import KERNELS
from sphcli.model import derive
from sphcli.physics import fused
from sphcli.physics.layout import PassParams
from sphcli.solver import Solver
from sphcli.state import initial_particles

EPS = np.finfo(np.float64).eps
KERNEL = "wendland_c2"
THREADS = min(3, numba.config.NUMBA_NUM_THREADS)
SEARCHES = ["half", "full"]


FORMS = ("symmetric", "difference", "canonical")  # the tests' indices 0, 1, 2


def combo(dim, gradient=0, all_terms=False):
    return Combination(dim=dim, density_kernel=KERNEL, gradient_kernel=KERNEL,
                       eos_func="tait7", gradient=FORMS[gradient], monaghan=True,
                       laminar=all_terms,
                       pse=all_terms, near=all_terms, buoyancy=all_terms)


class State:
    """A binned cloud with the lists of one search mode built, and the arrays the force
    and radial passes take."""

    def __init__(self, mod, pos, lower, upper, H, search, mass=None):
        dim = pos.shape[0]
        self.mod, self.H, self.search, self.dim = mod, H, search, dim
        self.spec = make_grid(lower, upper, H)
        grid = NeighbourGrid(self.spec, pos.shape[1])
        order = grid.sort(pos)
        self.order = order.copy()
        self.cs = grid.cell_start.copy()
        self.pos = np.ascontiguousarray(pos[:, order])
        n = self.n = self.pos.shape[1]
        self.mass = mass if mass is not None else 1000.0 * (H / 2.6) ** dim
        p = self.params = PassParams.make(
            mass=self.mass, inv_h=1.0 / H, h2=H * H, w_norm=KERNELS[KERNEL].norm(dim, H),
            g_norm=KERNELS[KERNEL].sigma[dim] / H ** (dim + 2), eta2=0.01 * (0.5 * H) ** 2)
        self.groups = SEARCH_MODES[search].groups(self.cs, self.spec.dims, THREADS, dim)
        self.rho = np.full(n, np.nan)
        self.near = np.zeros((2, n))
        self.cnt = np.zeros(n, dtype=np.int64)
        cap = 16
        while True:
            self.nl = np.zeros((n, cap), dtype=np.uint32)
            longest = getattr(mod, f"density_{search}")(
                self.pos, self.cs, self.spec.dims, self.spec.periodic, self.spec.box,
                self.groups, p, self.rho, self.near, self.nl, self.cnt)
            if longest <= cap:
                break
            cap = int(1.25 * longest) + 4
        self.aux = np.zeros((mod.N_AUX, n))
        self.set_pressure(np.zeros(n), self.rho)

    def set_pressure(self, p, rho):
        a, m = self.aux, self.mod
        a[m.AUX_P] = p
        a[m.AUX_INV_RHO] = 1.0 / rho
        a[m.AUX_PR2] = p / rho**2

    def acc(self, vel, gravity=None):
        out = np.full_like(self.pos, np.nan)
        g = np.zeros(self.dim) if gravity is None else np.asarray(gravity, dtype=np.float64)
        getattr(self.mod, f"forces_{self.search}")(
            self.pos, np.ascontiguousarray(vel), self.aux, self.cs, self.spec.dims,
            self.spec.periodic, self.spec.box, self.groups, self.params, g, self.nl, self.cnt,
            out)
        assert np.all(np.isfinite(out))
        return out

    def radial(self, vel):
        out = np.full_like(self.pos, np.nan)
        getattr(self.mod, f"radial_{self.search}")(
            self.pos, np.ascontiguousarray(vel), self.cs, self.spec.dims, self.spec.periodic,
            self.spec.box, self.groups, self.params, self.nl, self.cnt, out)
        assert np.all(np.isfinite(out))
        return out


def random_state(dim, search, gradient=0, all_terms=False, seed=3):
    """An irregular (uniform random) cloud filling [0, 1]^d, with random velocities,
    densities and pressures."""
    rng = np.random.default_rng(seed + dim)
    H = 0.1 if dim == 2 else 0.15
    n = 700 if dim == 2 else 1000
    x = rng.uniform(0.0, 1.0, size=(n, dim))
    x[1] = x[0]  # a coincident pair: no NaN
    s = State(load(combo(dim, gradient, all_terms)), np.ascontiguousarray(x.T), np.zeros(dim),
              np.ones(dim), H, search)
    vel = rng.standard_normal((dim, s.n))
    rho = rng.uniform(900.0, 1100.0, s.n)
    p = rng.uniform(-2e4, 2e5, s.n)
    return s, vel, rho, p, rng


def momentum_ratio(s, acc):
    """|sum_i m a_i| / sum_i m |a_i| (per component, worst): round-off only (<~1e-14)
    for equal and opposite pair terms, O(1e-2 .. 1) otherwise."""
    total = np.array([math.fsum(row) for row in acc])
    return float((np.abs(total) / np.abs(acc).sum(axis=1)).max())


# ---- gradient forms ----------------------------------------------------------------------
@pytest.mark.parametrize("search", SEARCHES)
@pytest.mark.parametrize("dim", [2, 3])
def test_only_symmetric_form_conserves_momentum(dim, search):
    ratios = {}
    for gradient in (0, 1, 2):
        s, vel, rho, p, _ = random_state(dim, search, gradient)
        s.set_pressure(p, rho)
        ratios[gradient] = momentum_ratio(s, s.acc(vel))  # Monaghan's alpha is 0 here
    # Symmetric: t_ji = -t_ij exactly, only accumulation round-off (cf. test_conservation).
    assert ratios[0] < 1e-12, ratios
    # Difference and canonical: a_i != a_j, the pair terms do not cancel.
    assert ratios[1] > 1e-3 and ratios[2] > 1e-3, ratios


@pytest.mark.parametrize("search", SEARCHES)
@pytest.mark.parametrize("dim", [2, 3])
def test_constant_pressure(dim, search):
    """A constant pressure p0 on an irregular cloud (its own summation densities): grad p
    = 0, and so should the acceleration be."""
    p0 = 1.0e5
    scale = None
    err = {}
    for gradient in (0, 1, 2):
        s, vel, rho, p, _ = random_state(dim, search, gradient)
        s.set_pressure(np.full(s.n, p0), s.rho)
        acc = s.acc(np.zeros_like(vel))
        scale = p0 / (s.rho.mean() * s.H)  # what one unbalanced neighbour gives
        err[gradient] = np.abs(acc).max() / scale
        if gradient == 1:
            # difference: (p_j - p_i) = 0 in every pair, exactly
            assert np.all(acc == 0.0)
    # canonical: sum_j (m / rho_j) p0 grad W_ij = p0 grad(sum_j m/rho_j W_ij) != 0, largest at
    # the cloud's free surface but non-zero inside too (the cloud is irregular).
    assert err[2] > 1e-2, err
    # symmetric: 2 p0 m / rho^2 sum_j grad W_ij is not zero either on an irregular cloud or
    # at a free surface (the form's zeroth-order error; what it buys is momentum
    # conservation, above); it is exact only where the particles are locally regular. On
    # this random cloud its error is even larger than the canonical form's (~6 vs ~3 times
    # p0 / (rho H) in 2D, measured), inside the cloud as well as at its surface.
    assert err[0] > 1e-2, err


def brute_acc(s, vel, gradient):
    """The pair accelerations from the spec's formulas (sections 3, 5.1, 5.2), O(N^2) in
    numpy, with each term's coefficient from s.params / s.aux; and per particle the sum of
    |pair terms|. PSE uses the pair-mean density (sphcli's symmetric form of m_j / rho_j);
    coincident particles (r = 0) feel PSE only (its weight W(0) is not zero)."""
    k = KERNELS[KERNEL]
    m, pr, aux, mod = s.mass, s.params, s.aux, s.mod
    x, v = s.pos.T, vel.T
    d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(-1)
    i, j = np.nonzero((d2 < s.H**2) & ~np.eye(x.shape[0], dtype=bool))
    xij, vij, r2 = x[i] - x[j], v[i] - v[j], d2[i, j]
    r = np.sqrt(r2)
    assert np.sum(r == 0) == 2  # the coincident pair, both ways
    q = r / s.H
    gw = pr.g_norm * np.array([k.dfq(float(t)) for t in q])  # grad_i W = gw x_ij
    w = pr.w_norm * np.array([k.f(float(t)) for t in q])
    P, inv = aux[mod.AUX_P], aux[mod.AUX_INV_RHO]
    rho_bar = 0.5 * (1 / inv[i] + 1 / inv[j])
    if gradient == 0:
        c = -m * (P[i] * inv[i] ** 2 + P[j] * inv[j] ** 2) * gw
    elif gradient == 1:
        c = -inv[i] ** 2 * m * (P[j] - P[i]) * gw
    else:
        c = -inv[i] * m * inv[j] * P[j] * gw
    xv = (xij * vij).sum(-1)
    h = 0.5 * s.H
    mu = h * xv / (r2 + pr.eta2)
    alpha_c0 = pr.alpha_c0_h / h
    c = c - m * np.where(xv < 0, -alpha_c0 * mu / rho_bar, 0.0) * gw
    u = 1 - q
    c = c + 0.5 * ((aux[mod.AUX_PNEAR, i] + aux[mod.AUX_PNEAR, j]) * u
                   + (aux[mod.AUX_PNN, i] + aux[mod.AUX_PNN, j]) * u * u) / np.where(
                       r > 0, r, np.inf)
    b = m * pr.nu2 * gw * r2 / (rho_bar * (r2 + pr.eta2))
    b = b - pr.nu_d * m / rho_bar * w
    term = c[:, None] * xij + b[:, None] * vij
    n = x.shape[0]
    acc = np.stack([np.bincount(i, weights=term[:, a], minlength=n) for a in range(s.dim)])
    scale = np.stack([np.bincount(i, weights=np.abs(term[:, a]), minlength=n)
                      for a in range(s.dim)])
    return acc, scale


@pytest.mark.parametrize("search", SEARCHES)
@pytest.mark.parametrize("gradient", [0, 1, 2])
def test_forms_match_spec_formulas(gradient, search):
    s, vel, rho, p, rng = random_state(2, search, gradient)
    s.set_pressure(p, rho)
    s.params = s.params._replace(alpha_c0_h=0.5 * 30.0 * 0.5 * s.H)
    ref, scale = brute_acc(s, vel, gradient)
    assert np.all(np.abs(s.acc(vel) - ref) <= 1e-12 * scale)


@pytest.mark.parametrize("search", SEARCHES)
def test_all_terms_match_spec_formulas(search):
    s, vel, rho, p, rng = random_state(2, search, all_terms=True)
    isolate(s, "laminar", rng)  # every coefficient zero; then all of them set
    m = s.mod
    s.params = s.params._replace(alpha_c0_h=0.5 * 30.0 * 0.5 * s.H, nu2=2.0 * NU, nu_d=NU_D)
    s.set_pressure(p, rho)
    s.aux[m.AUX_PNEAR] = rng.uniform(-50.0, 100.0, s.n)
    s.aux[m.AUX_PNN] = rng.uniform(0.0, 100.0, s.n)
    ref, scale = brute_acc(s, vel, 0)
    assert np.all(np.abs(s.acc(vel) - ref) <= 1e-12 * scale)


# ---- viscous and near-pressure terms -----------------------------------------------------
NU = 2e-2  # laminar nu (m^2/s): large, so the term is well above round-off
NU_D = 50.0  # PSE rate (1/s)


def isolate(s, term, rng):
    """Leave only `term` acting: pressure zero, every other coefficient zero."""
    m = s.mod
    s.params = s.params._replace(alpha_c0_h=0.0, nu2=0.0, nu_d=0.0, k_near=0.0, k_nn=0.0,
                                 d0=0.0, rho_amb=0.0, gain=0.0)
    s.aux[m.AUX_P] = 0.0
    s.aux[m.AUX_PR2] = 0.0
    s.aux[m.AUX_PNEAR] = 0.0
    s.aux[m.AUX_PNN] = 0.0
    if term == "monaghan":
        s.params = s.params._replace(alpha_c0_h=0.5 * 30.0 * 0.5 * s.H)
    elif term == "laminar":
        s.params = s.params._replace(nu2=2.0 * NU)
    elif term == "pse":
        s.params = s.params._replace(nu_d=NU_D)
    elif term == "near":
        # P_i = k (D_i - D0) of either sign, P_near_i = k_near D_near_i >= 0
        s.aux[m.AUX_PNEAR] = rng.uniform(-50.0, 100.0, s.n)
        s.aux[m.AUX_PNN] = rng.uniform(0.0, 100.0, s.n)
    elif term == "radial":
        s.params = s.params._replace(gain=0.7)
    else:
        raise KeyError(term)


TERMS = ["monaghan", "laminar", "pse", "near", "radial"]


@pytest.mark.parametrize("search", SEARCHES)
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("term", TERMS)
def test_pair_terms_equal_and_opposite(term, dim, search):
    s, vel, rho, p, rng = random_state(dim, search, all_terms=True)
    s.set_pressure(np.zeros(s.n), rho)  # random densities: rho_bar differs pair to pair
    isolate(s, term, rng)
    a = s.radial(vel) if term == "radial" else s.acc(vel)
    assert np.abs(a).sum() > 0
    assert momentum_ratio(s, a) < 1e-12
    if term in ("monaghan", "laminar", "pse", "radial"):
        # and dissipative: sum_i m v_i . a_i = sum_pairs (negative) < 0
        assert np.sum(vel * a) < 0
    # the other mode gives the same, to round-off
    other = State(s.mod, s.pos, np.zeros(dim), np.ones(dim), s.H,
                  "full" if search == "half" else "half")
    other.aux[:] = s.aux
    other.params = s.params
    b = other.radial(vel) if term == "radial" else other.acc(vel)
    assert np.abs(a - b).max() <= 1e-12 * np.abs(a).max()


@pytest.mark.parametrize("search", SEARCHES)
@pytest.mark.parametrize("term", ["laminar", "pse", "monaghan", "radial"])
def test_viscous_terms_vanish_for_uniform_velocity(term, search):
    s, vel, rho, p, rng = random_state(2, search, all_terms=True)
    s.set_pressure(np.zeros(s.n), rho)
    isolate(s, term, rng)
    u = np.ascontiguousarray(np.broadcast_to(np.array([[0.7], [-1.3]]), vel.shape))
    a = s.radial(u) if term == "radial" else s.acc(u)
    assert np.all(a == 0.0)  # v_ij = 0 exactly
    # not vacuous: the same term acts on the random field
    a = s.radial(vel) if term == "radial" else s.acc(vel)
    assert np.abs(a).max() > 0


@pytest.mark.parametrize("search", SEARCHES)
@pytest.mark.parametrize("term", ["monaghan", "radial"])
def test_monaghan_and_radial_vanish_for_receding_pairs(term, search):
    """A uniform expansion v = c (x - x0) makes every pair recede (v_ij . x_ij = c r^2):
    both terms act on approaching pairs only; the contraction (-c) is felt."""
    s, vel, rho, p, rng = random_state(2, search, all_terms=True)
    s.set_pressure(np.zeros(s.n), rho)
    isolate(s, term, rng)
    x0 = np.array([[0.43], [0.61]])
    for c in (2.0, -2.0):
        v = c * (s.pos - x0)
        a = s.radial(v) if term == "radial" else s.acc(v)
        if c > 0:
            assert np.all(a == 0.0)
        else:
            assert np.abs(a).max() > 0
            # it opposes the contraction: pushes outward on average
            assert np.sum(a * (s.pos - x0)) > 0


@pytest.mark.parametrize("search", SEARCHES)
def test_radial_averaging_isolated_pair(search):
    """One pair, separation q H, random velocities, gain g <= 1: the approaching pair's
    radial relative velocity v_r = v_ij . x_ij / r becomes v_r (1 - g (1 - q)) -- reduced,
    never beyond zero (not reversed, let alone sped up); the tangential part and the
    momentum are untouched; a receding pair is left alone."""
    H = 0.1
    rng = np.random.default_rng(12)
    mod = load(combo(2, all_terms=True))
    checked = 0
    for _trial in range(30):
        q = rng.uniform(0.02, 0.98)
        e = rng.standard_normal(2)
        e /= np.linalg.norm(e)
        pos = np.ascontiguousarray(np.stack([0.5 + 0.5 * q * H * e, 0.5 - 0.5 * q * H * e], 1))
        s = State(mod, pos, np.zeros(2), np.ones(2), H, search)
        vel = np.ascontiguousarray(rng.standard_normal((2, 2)) * rng.choice([1e-3, 1.0, 1e3]))
        for gain in (0.0, 0.3, 1.0):
            isolate(s, "radial", rng)
            s.params = s.params._replace(gain=float(gain))
            dv = s.radial(vel)
            assert np.all(dv[:, 0] == -dv[:, 1])  # equal and opposite
            x = s.pos[:, 0] - s.pos[:, 1]
            r = np.linalg.norm(x)
            qq = r / H
            vij = vel[:, 0] - vel[:, 1]
            new = vij + dv[:, 0] - dv[:, 1]
            vr, vr_new = vij @ x / r, new @ x / r
            tang = lambda w, x=x, r=r: w - (w @ x) * x / r**2  # noqa: E731
            scale = np.abs(vij).max()
            np.testing.assert_allclose(tang(new), tang(vij), rtol=0, atol=1e-13 * scale)
            if vr >= 0:
                assert np.all(dv == 0.0)
                continue
            np.testing.assert_allclose(vr_new, vr * (1 - gain * (1 - qq)), rtol=1e-12,
                                       atol=1e-14 * scale)
            assert vr - 1e-14 * scale <= vr_new <= 1e-14 * scale
            checked += 1
    assert checked > 15


@pytest.mark.parametrize("search", SEARCHES)
def test_buoyancy_vanishes_at_ambient_density(search):
    s, vel, rho, p, rng = random_state(2, search, all_terms=True)
    isolate(s, "laminar", rng)
    s.params = s.params._replace(nu2=0.0)  # nothing but the body force
    g = np.array([0.3, -9.81])
    rho_amb = 998.2
    s.params = s.params._replace(rho_amb=rho_amb)
    s.set_pressure(np.zeros(s.n), np.full(s.n, rho_amb))
    a = s.acc(vel, g)
    assert np.abs(a).max() <= 2 * EPS * np.abs(g).max()
    # elsewhere: g (rho - rho_amb) / rho
    s.set_pressure(np.zeros(s.n), rho)
    a = s.acc(vel, g)
    np.testing.assert_allclose(a, g[:, None] * (rho - rho_amb) / rho, rtol=1e-12,
                               atol=4 * EPS * np.abs(g).max())


# ---- near-pressure and buoyancy on a lattice at rest -------------------------------------
def lattice_case(search):
    return load_case_text(f"""
[domain]
dimension = 2
lower = [0.0, 0.0]
upper = [0.5, 0.5]
[particles]
dx = 0.02
h_over_dx = 2.0
search = "{search}"
[fluid]
c0 = 20.0
[viscosity.monaghan]
alpha = 0.1
[viscosity.laminar]
nu = 1e-3
[viscosity.pse]
nu_d = 1.0
[near_pressure]
enabled = true
k = 1000.0
k_near = 1000.0
[forces]
gravity = [0.0, -9.81]
ambient_density = 1000.0
[time]
end = 1.0
[[blocks]]
lower = [0.0, 0.0]
upper = [0.5, 0.5]
""")


@pytest.mark.parametrize("search", SEARCHES)
def test_near_pressure_and_buoyancy_vanish_inside_a_lattice_at_rest(search):
    """Inside a lattice at rest D_i = D0 (the derived rest value), rho = rho0 = rho_amb:
    P = k (D - D0) = 0, the P_near pushes cancel by symmetry, the body force vanishes and
    so does every viscous term; at the free surface D < D0 and rho < rho_amb."""
    case = lattice_case(search)
    model = derive(case)  # every switch on: the combination the tests above compile
    pos, vel, kind = initial_particles(case)
    s = Solver(model, pos, vel, kind, threads=THREADS)
    s.compute()
    H, L = model.H, 0.5
    x = s.pos
    wall = np.minimum(x, L - x).min(axis=0)  # distance to the nearest face
    inside = wall > 2 * H + model.dx
    assert inside.sum() >= 49
    d0 = model.params.d0
    np.testing.assert_allclose(s.near[0, inside], d0, rtol=1e-13)
    k, kn = model.params.k_near, model.params.k_nn
    assert np.abs(s.aux[fused.AUX_PNEAR, inside]).max() <= 1e-12 * k * d0
    scale = k * d0 + kn * s.near[1].max() + 9.81
    assert np.abs(s.acc[:, inside]).max() <= 1e3 * EPS * scale
    # the surface feels them: D < D0 there (P < 0), rho < rho0 = rho_amb
    edge = wall < 0.5 * model.dx + 1e-9
    assert np.all(s.aux[fused.AUX_PNEAR, edge] < 0)
    assert np.all(s.rho[edge] < model.rho0)
    assert np.all(np.abs(s.acc[:, edge]).max(axis=0) > 1e6 * 1e3 * EPS * scale)
