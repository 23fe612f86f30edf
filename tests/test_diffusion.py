"""Density diffusion (delta-SPH; sphcli.physics.diffusion) in continuity's d rho/dt.

Molteni & Colagrossi's term D_i = delta h c0 sum_j 2 (rho_j - rho_i) (-gw_ij) m / rho_j
(grad_i W_ij = gw_ij x_ij), between fluid particles, with Fourtakas et al.'s hydrostatic
correction (rho_j - rho_i) - rho^H_ji. Checked on a layer of fluid over a floor of three
layers of boundary particles, periodic along the horizontal axes, against the formula in
numpy; then its properties: the pairs cancel in sum_i V_i D_i, a uniform density gives
zero, a fluid at hydrostatic rest gives zero with the correction (and the uncorrected
form's drift at the floor and the surface without it), a bump decays at the rate of the
diffusion equation it discretises, and a summed density refuses it.

Only the density (lists) and divergence passes are called, not a Solver: a handful of
small compiled modules serve every test.
"""
from __future__ import annotations

import math

import numba
import numpy as np
import pytest

from sphcli.case import load_case_text
from sphcli.case.load import CaseError
from sphcli.compile import Combination, load
from sphcli.grid import SEARCH_MODES, NeighbourGrid, make_grid
from sphcli.kernels import KERNELS
from sphcli.model import lattice_sum
from sphcli.physics.eos import eos_params
from sphcli.physics.layout import PassParams

EPS = np.finfo(np.float64).eps
THREADS = min(3, numba.config.NUMBA_NUM_THREADS)
KERNEL = "wendland_c2"
DX = 0.01
H = 2.0 * DX
RHO0, C0, GAMMA, DELTA, G = 1000.0, 20.0, 7.0, 0.1, 9.81
EOS_FUNCS = {"tait": "tait7", "linear": "linear"}
WIDTH = {2: 0.2, 3: 0.1}  # the periodic horizontal extent


class Layer:
    """A fluid layer `rows` particles deep over a floor of three layers of boundary
    particles (kind 1), periodic along the horizontal axes, binned and with the lists of
    one search mode; `drho` calls the divergence pass."""

    def __init__(self, dim, form, search, eos="tait", rows=10, jitter=0.0, seed=1):
        self.dim, self.search, self.form, self.eos_name = dim, search, form, eos
        w = WIDTH[dim]
        self.depth = rows * DX
        lower = np.array([0.0] * (dim - 1) + [-3 * DX])
        upper = np.array([w] * (dim - 1) + [self.depth + 3 * DX])
        axes = [np.arange(0.5 * DX, w, DX)] * (dim - 1) + [
            np.arange(-2.5 * DX, self.depth, DX)]
        pts = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")])
        rng = np.random.default_rng(seed)
        kind = (pts[-1] < 0.0).astype(np.int8)
        pts[:, kind == 0] += jitter * DX * rng.uniform(-1, 1, (dim, int((kind == 0).sum())))
        periodic = [True] * (dim - 1) + [False]
        self.spec = make_grid(lower, upper, H, periodic)
        combo = Combination(dim=dim, density_kernel=KERNEL, gradient_kernel=KERNEL,
                            eos_func=EOS_FUNCS[eos], continuity=True, diffusion=form,
                            periodic=tuple(periodic + [False] * (3 - dim)))
        self.mod = load(combo)
        grid = NeighbourGrid(self.spec, pts.shape[1])
        order = grid.sort(np.ascontiguousarray(pts))
        self.cs = grid.cell_start.copy()
        self.pos = np.ascontiguousarray(pts[:, order])
        self.kind = np.ascontiguousarray(kind[order])
        self.n = n = self.pos.shape[1]
        k = KERNELS[KERNEL]
        s, _ = lattice_sum(KERNEL, dim, H / DX)
        self.mass = RHO0 / (k.norm(dim, H) * s)
        self.params = PassParams.make(
            mass=self.mass, inv_h=1.0 / H, h2=H * H, w_norm=k.norm(dim, H),
            g_norm=k.sigma[dim] / H ** (dim + 2),
            diffusion=2.0 * DELTA * 0.5 * H * C0 if form else 0.0)
        self.eos = eos_params(eos, RHO0, C0, GAMMA, False, 0.0)
        self.groups = SEARCH_MODES[search].groups(self.cs, self.spec.dims, THREADS, dim)
        self.cnt = np.zeros(n, dtype=np.int64)
        cap = 16
        while True:
            self.nl = np.zeros((n, cap), dtype=np.uint32)
            longest = getattr(self.mod, f"density_{search}")(
                self.pos, self.cs, self.spec.dims, self.spec.periodic, self.spec.box,
                self.groups, self.params, np.zeros(n), np.zeros((2, n)), self.nl, self.cnt)
            if longest <= cap:
                break
            cap = int(1.25 * longest) + 4

    @property
    def z(self):
        return self.pos[-1]

    @property
    def fluid(self):
        return self.kind == 0

    def gravity(self, g=G):
        out = np.zeros(self.dim)
        out[-1] = -g
        return out

    def hydrostatic(self, g=G):
        """The density of the fluid at rest: rho(p), p = rho0 g (depth - z), by the
        equation of state's inverse (Tait: rho0 (1 + p / B)^(1/gamma))."""
        p = RHO0 * g * (self.depth - self.z)
        return rho_of(p, self.eos_name, self.eos)

    def drho(self, rho, vel=None, g=G):
        vel = np.zeros_like(self.pos) if vel is None else np.ascontiguousarray(vel)
        out = np.full(self.n, np.nan)
        getattr(self.mod, f"divergence_{self.search}")(
            self.pos, vel, np.ascontiguousarray(rho), self.kind, self.gravity(g), self.eos,
            self.cs, self.spec.dims, self.spec.periodic, self.spec.box, self.groups,
            self.params, self.nl, self.cnt, out)
        assert np.all(np.isfinite(out))
        return out


def rho_of(p, eos, params):
    """The inverse equation of state, in numpy."""
    if eos == "linear":
        return params.rho0 + p / params.stiffness
    return params.rho0 * (1.0 + p / params.stiffness) ** (1.0 / params.gamma)


def pairs(s):
    """Every ordered pair (i, j), i != j, r < H, by minimum image: i, j, x_ij."""
    x = s.pos.T
    d = x[:, None, :] - x[None, :, :]
    L = s.spec.length[:s.dim]
    for k in range(s.dim - 1):  # the periodic axes
        d[..., k] -= L[k] * np.round(d[..., k] / L[k])
    r2 = (d ** 2).sum(-1)
    i, j = np.nonzero((r2 < H * H) & ~np.eye(s.n, dtype=bool))
    return i, j, d[i, j]


def reference(s, rho, vel, g=G, form="", literal=False):
    """d rho_i/dt from the formulas in numpy: sum_j m v_ij . grad_i W_ij over every
    neighbour, plus the diffusion between fluid particles (form: the layer's, unless given;
    None: none), and per particle the sum of the |pair terms| (the round-off scale).
    literal: Fourtakas's rho^H_ji as published, rho0 [(1 + rho0 |g| (z_i - z_j) / B)^(1/gamma)
    - 1], not its odd part."""
    form = s.form if form == "" else form
    i, j, xij = pairs(s)
    r = np.sqrt((xij ** 2).sum(-1))
    k = KERNELS[KERNEL]
    gw = s.params.g_norm * np.array([k.dfq(float(q)) for q in r / H])
    terms = s.mass * gw * ((vel[:, i] - vel[:, j]).T * xij).sum(-1)
    if form is not None:
        dr = rho[j] - rho[i]
        if form == "fourtakas":
            dz = xij[:, -1]  # z_i - z_j
            if literal:
                dr = dr - (rho_of(RHO0 * g * dz, s.eos_name, s.eos) - RHO0)
            else:
                dr = dr - 0.5 * (rho_of(RHO0 * g * dz, s.eos_name, s.eos)
                                 - rho_of(-RHO0 * g * dz, s.eos_name, s.eos))
        both = (s.kind[i] == 0) & (s.kind[j] == 0)
        terms = terms + np.where(both, DELTA * 0.5 * H * C0 * 2.0 * dr * (-gw) * s.mass
                                 / rho[j], 0.0)
    return (np.bincount(i, weights=terms, minlength=s.n),
            np.bincount(i, weights=np.abs(terms), minlength=s.n))


def random_fields(s, seed=5):
    rng = np.random.default_rng(seed)
    rho = s.hydrostatic() * (1.0 + 0.01 * rng.uniform(-1, 1, s.n))
    vel = 0.1 * rng.standard_normal((s.dim, s.n))
    return rho, vel


FORMS = ["fourtakas", "molteni"]
SEARCHES = ["half", "full"]


# ---- the pass against the formula ------------------------------------------------------------
@pytest.mark.parametrize("search", SEARCHES)
@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("dim", [2, 3])
def test_matches_the_formula(dim, form, search):
    """A jittered layer with random densities (1 % about the hydrostatic ones) and
    velocities: the pass is the formula to round-off, boundary particles included (they
    feel the velocity term only)."""
    s = Layer(dim, form, search, jitter=0.2)
    rho, vel = random_fields(s)
    ref, scale = reference(s, rho, vel)
    got = s.drho(rho, vel)
    assert np.all(np.abs(got - ref) <= 1e-12 * scale)
    # The diffusion is there: it changes the rate by far more than round-off.
    plain, _ = reference(s, rho, vel, form=None)
    assert np.abs(ref - plain).max() > 1e-3 * np.abs(ref).max()


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("dim", [2, 3])
def test_half_and_full_search_agree(dim, form):
    rates = {}
    for search in SEARCHES:
        s = Layer(dim, form, search, jitter=0.2)
        rho, vel = random_fields(s)
        rates[search] = by_position(s, s.drho(rho, vel))
    _, scale = reference(s, rho, vel)
    assert np.abs(rates["half"] - rates["full"]).max() <= 1e-12 * scale.max()


def by_position(s, a):
    """A per-particle array in a fixed order (the layer's sites sorted by position), the
    same whatever the search mode's cell order."""
    keys = np.lexsort(tuple(np.round(s.pos[k] / DX * 8) for k in range(s.dim)))
    return a[keys]


def test_odd_part_is_fourtakas_to_second_order():
    """sphcli's rho^H_ji is the odd part of Fourtakas's; the even part left out is
    (1 - 1/gamma) Delta p / (2 B) of the correction, Delta p / B <= gamma |g| H / c0^2."""
    s = Layer(2, "fourtakas", "half")
    rho = s.hydrostatic()
    vel = np.zeros_like(s.pos)
    odd, _ = reference(s, rho, vel)
    lit, _ = reference(s, rho, vel, literal=True)
    plain, _ = reference(s, rho, vel, form="molteni")
    a = GAMMA * G * H / C0 ** 2
    assert np.abs(odd - lit).max() <= 1.01 * (1 - 1 / GAMMA) * a / 2 * np.abs(plain).max()


# ---- properties --------------------------------------------------------------------------
@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("dim", [2, 3])
def test_pairs_cancel_in_the_volume_sum(dim, form):
    """Each pair's share on j is the opposite of its share on i with V_i for V_j (the
    correction's rho^H_ij = -rho^H_ji): sum_i V_i D_i = 0 to round-off, for any density."""
    s = Layer(dim, form, "half", jitter=0.2)
    rho, _ = random_fields(s)
    d = s.drho(rho)
    V = s.mass / rho
    _, scale = reference(s, rho, np.zeros_like(s.pos))
    total = math.fsum(V * d)
    assert abs(total) <= 100 * EPS * float((V * scale).sum())
    assert float((V * np.abs(d)).sum()) > 1e6 * abs(total)  # not zero term by term


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("dim", [2, 3])
def test_uniform_density_diffuses_nothing(dim, form):
    """A uniform density (not rho0) without gravity: every rho_j - rho_i and rho^H_ji is
    zero, so is the term, exactly; with gravity the uncorrected form still gives zero."""
    s = Layer(dim, form, "half", jitter=0.2)
    rho = np.full(s.n, 1003.0)
    assert np.all(s.drho(rho, g=0.0) == 0.0)
    if form == "molteni":
        assert np.all(s.drho(rho) == 0.0)


@pytest.mark.parametrize("dim", [2, 3])
def test_hydrostatic_rest_tait(dim):
    """A lattice at hydrostatic rest (Tait). Uncorrected, the term reads the hydrostatic
    density gradient where the kernel is cut off: the density falls at the floor (its
    particles see lighter fluid above and no fluid below, the walls taking no part) and
    rises at the surface, the known drift. Corrected, only the difference between Tait's
    hydrostatic density and the pair's rho^H is left, of relative size (1 - 1/gamma) p/B,
    largest at the floor."""
    mol = Layer(dim, "molteni", "half")
    fou = Layer(dim, "fourtakas", "half")
    rho = mol.hydrostatic()
    dm, df = mol.drho(rho), fou.drho(rho)
    f = mol.fluid
    floor = f & (mol.z < DX)
    top = f & (mol.z > mol.depth - DX)
    # the drift: a rate of order delta h c0 grad rho / h on the boundary rows
    grad = RHO0 * G / C0 ** 2  # d rho / dz at rest, to first order
    assert np.all(dm[floor] < -0.2 * DELTA * C0 * grad)
    assert np.all(dm[top] > 0.2 * DELTA * C0 * grad)
    p_floor = RHO0 * G * mol.depth / fou.eos.stiffness
    assert np.abs(df).max() <= 1.25 * (1 - 1 / GAMMA) * p_floor * np.abs(dm).max()
    # boundary particles: no diffusion (at rest: no rate at all)
    assert np.all(dm[~f] == 0.0) and np.all(df[~f] == 0.0)


def test_hydrostatic_rest_linear_eos_exact():
    """With the linear equation of state rho^H_ji is the exact hydrostatic difference: the
    corrected term vanishes at rest to round-off."""
    mol = Layer(2, "molteni", "half", eos="linear")
    fou = Layer(2, "fourtakas", "half", eos="linear")
    rho = fou.hydrostatic()
    dm, df = mol.drho(rho), fou.drho(rho)
    _, scale = reference(fou, rho, np.zeros_like(fou.pos), form="molteni")
    assert np.abs(dm).max() > 1.0
    assert np.all(np.abs(df) <= 1e-9 * scale.max())


def test_boundary_densities_take_no_part():
    """Whatever the density of the boundary particles, the fluid's diffusion is the same,
    and theirs is zero."""
    s = Layer(2, "fourtakas", "full")
    rho = s.hydrostatic()
    a = s.drho(rho)
    rho2 = rho.copy()
    rho2[~s.fluid] = 1200.0
    b = s.drho(rho2)
    assert np.array_equal(a, b)
    assert np.all(b[~s.fluid] == 0.0)


def test_a_bump_decays_as_the_diffusion_equation():
    """D_i ~ delta h c0 lap rho (Morris's Laplacian): a Gaussian bump of width s0 on the
    hydrostatic density, positions fixed, decays as s0^2 / (s0^2 + 2 kappa t) in 2D, kappa =
    delta h c0; the correction leaves the hydrostatic part alone, so only the bump decays."""
    s = Layer(2, "fourtakas", "half", rows=30)
    base = s.hydrostatic()
    s0 = 3 * DX
    centre = np.array([0.1, 0.15])
    r2 = ((s.pos - centre[:, None]) ** 2).sum(0)
    amp = 0.5  # kg/m^3
    rho = base + amp * np.exp(-r2 / (2 * s0 ** 2)) * s.fluid
    kappa = DELTA * 0.5 * H * C0
    t_end = s0 ** 2 / (2 * kappa)  # the amplitude halves
    steps = 200
    dt = t_end / steps
    mass0 = math.fsum(s.mass / rho)
    for _ in range(steps):
        rho = rho + dt * s.drho(rho)
    bump = rho - base
    peak = bump[np.argmin(r2)]
    assert peak == pytest.approx(0.5 * amp, rel=0.05)
    # spread, not lost: the volume sum moves by the second order of the change only
    assert abs(math.fsum(s.mass / rho) - mass0) < 1e-6 * mass0
    # and everywhere the bump is the diffusion equation's, s^2 = s0^2 + 2 kappa t = 2 s0^2,
    # over a hydrostatic part left alone: away from the floor and the surface (where
    # Tait's residual of test_hydrostatic_rest_tait acts) and to the Laplacian's
    # discretisation error (a few % of the amplitude)
    inner = s.fluid & (s.z > 2 * H) & (s.z < s.depth - 2 * H)
    exact = 0.5 * amp * np.exp(-r2 / (4 * s0 ** 2))
    assert np.abs(bump - exact)[inner].max() < 0.03 * amp


# ---- the case key ------------------------------------------------------------------------
CASE = """
[domain]
dimension = 2
lower = [0.0, 0.0]
upper = [1.0, 1.0]

[particles]
dx = 0.05
density = "{density}"

[density_diffusion]
enabled = true

[time]
end = 0.1

[[blocks]]
lower = [0.0, 0.0]
upper = [0.5, 0.5]
"""


@pytest.mark.parametrize("density", ["mass", "number"])
def test_refused_with_a_summed_density(density):
    text = CASE.format(density=density)
    with pytest.raises(CaseError) as e:
        load_case_text(text, file="tank.toml")
    msg = str(e.value)
    line = text.splitlines().index("enabled = true") + 1
    assert msg.startswith(f"tank.toml:{line}: density_diffusion.enabled: ")
    assert f'particles.density = "{density}"' in msg and '"continuity"' in msg
    assert "(allowed: true only with particles.density = \"continuity\")" in msg
    # through --set, the override is named
    with pytest.raises(CaseError) as e:
        load_case_text(CASE.format(density="continuity"), file="tank.toml",
                       overrides=[f"particles.density={density}"])
    assert str(e.value).startswith("--set: density_diffusion.enabled: ")


def test_accepted_with_continuity_density():
    from sphcli.model import derive

    case = load_case_text(CASE.format(density="continuity"))
    dd = case.density_diffusion
    assert dd.enabled and dd.form == "fourtakas" and dd.delta == 0.1
    m = derive(case)
    assert m.combination.diffusion == "fourtakas"
    assert m.params.diffusion == pytest.approx(2 * 0.1 * m.h * m.c0)
    off = derive(load_case_text(CASE.format(density="continuity").replace(
        "enabled = true", "enabled = false")))
    assert off.combination.diffusion is None and off.params.diffusion == 0.0
    with pytest.raises(CaseError, match="density_diffusion.form"):
        load_case_text(CASE.format(density="continuity"), overrides=[
            "density_diffusion.form=antuono"])


@pytest.mark.parametrize("gamma", [7.0, 1.5])
def test_odd_part_series_matches_the_inverse(gamma):
    """EOS_ODD, the series of the inverse's odd part the compiled passes use for every
    pair, against the two inverses it replaces: to x^4 / 7 relative (x = dp / B), 2e-9 at
    the x = 0.01 of a column at c0 = 10 sqrt(g H), 1e-6 at 0.05; the linear EOS exactly."""
    from sphcli.physics.eos import linear_inv, linear_inv_odd, tait_inv, tait_inv_odd

    for eos, inv, odd in (("tait", tait_inv, tait_inv_odd), ("linear", linear_inv,
                                                             linear_inv_odd)):
        prm = eos_params(eos, RHO0, C0, gamma, False, 300.0)  # with a background pressure
        for x, tol in ((0.01, 2e-9), (-0.01, 2e-9), (0.05, 1e-6), (1e-6, 1e-12)):
            dp = x * prm.stiffness
            exact = 0.5 * (inv(prm.background + dp, prm) - inv(prm.background - dp, prm))
            got = odd(dp, prm)
            assert got == pytest.approx(exact, rel=tol if eos == "tait" else 1e-13)
