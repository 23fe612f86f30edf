"""Linear momentum (spec sections 3 and 5): the symmetric pressure term and Monaghan's
viscosity give equal and opposite pair forces, so the pair accelerations sum to zero and a
free blob keeps its momentum; under gravity alone it gains exactly M g t."""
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
THREADS = min(2, numba.config.NUMBA_NUM_THREADS)

COMBOS = {
    "wendland-2d": Combination(2, "wendland_c2", "wendland_c2", "tait7", monaghan=True),
    "wendland-3d": Combination(3, "wendland_c2", "wendland_c2", "tait7", monaghan=True),
    # Mueller et al.'s mix: poly6 density, spiky gradient (whose gradient is not 0 at r = 0)
    "poly6-spiky-2d": Combination(2, "poly6", "spiky", "linear", monaghan=True),
}


def random_cloud(combo, seed):
    dim = combo.dim
    rng = np.random.default_rng(seed)
    H = 0.1 if dim == 2 else 0.15
    n = 800 if dim == 2 else 1200
    x = rng.uniform(0.0, 1.0, size=(n, dim))
    x[1] = x[0]  # coincident pair: zero force, not NaN
    x[:8] += 0.5  # a few outside the box (clamped to the border cells)
    pos = np.ascontiguousarray(x.T)
    spec = make_grid(np.zeros(dim), np.ones(dim), H)
    grid = NeighbourGrid(spec, n)
    order = grid.sort(pos)
    pos = np.ascontiguousarray(pos[:, order])
    vel = np.ascontiguousarray(rng.standard_normal((dim, n)))
    rho = rng.uniform(900.0, 1100.0, n)
    p = rng.uniform(-2e4, 2e5, n)
    mod = load(combo)
    aux = np.zeros((mod.N_AUX, n))
    aux[mod.AUX_P] = p
    aux[mod.AUX_INV_RHO] = 1.0 / rho
    aux[mod.AUX_PR2] = p / rho**2
    mass = 1000.0 * (H / 2.6) ** dim
    h = 0.5 * H
    params = PassParams.make(
        mass=mass, inv_h=1.0 / H, h2=H * H, w_norm=KERNELS[combo.density_kernel].norm(dim, H),
        g_norm=KERNELS[combo.gradient_kernel].sigma[dim] / H ** (dim + 2),
        alpha_c0_h=0.5 * 30.0 * h,  # alpha = 0.5, c0 = 30
        eta2=0.01 * h * h)
    gravity = np.zeros(dim)
    gravity[-1] = -9.81
    return mod, spec, grid.cell_start, pos, vel, aux, params, gravity, mass


# The poly6/spiky combination only with the gather: one compile less keeps the cold run
# short (the coincident pair puts r = 0, where spiky's dfq is guarded, in both modes).
FORCE_CASES = [("wendland-2d", "half"), ("wendland-2d", "full"), ("wendland-3d", "half"),
               ("wendland-3d", "full"), ("poly6-spiky-2d", "full")]


@pytest.mark.parametrize("name,search", FORCE_CASES, ids=[f"{a}-{b}" for a, b in FORCE_CASES])
def test_pair_forces_sum_to_zero(name, search):
    mod, spec, cs, pos, vel, aux, params, g, m = random_cloud(COMBOS[name], seed=11)
    n = pos.shape[1]
    gr = SEARCH_MODES[search].groups(cs, spec.dims, THREADS, pos.shape[0])
    # The density pass builds the neighbour lists the force pass walks; its pressures are
    # then replaced by the random ones above.
    nl = np.zeros((n, 256), dtype=np.uint32)
    cnt = np.zeros(n, dtype=np.int64)
    longest = getattr(mod, f"density_{search}")(pos, cs, spec.dims, spec.periodic, spec.box, gr,
                                                params, np.zeros(n), np.zeros((2, n)), nl, cnt)
    assert longest < nl.shape[1]
    acc = np.full_like(pos, np.nan)
    getattr(mod, f"forces_{search}")(pos, vel, aux, cs, spec.dims, spec.periodic, spec.box, gr,
                                     params, g, nl, cnt, acc)
    assert np.all(np.isfinite(acc))
    # The coincident pair (ids 0, 1 before sorting) feels the same force: x_01 = 0.
    pair = m * (acc - g[:, None])
    # Each pair term t_ij is computed (or, half stencil, added and subtracted) so that
    # t_ji = -t_ij exactly: only the per-particle accumulation round-off survives the total,
    # |sum| <= N eps sum_ij |t_ij| with N <= ~100 neighbours, while for independent random
    # pressures sum_i |a_i| >~ sum_ij |t_ij| / sqrt(N): ratio <= 1e3 eps ~ 2e-13 worst case
    # (a random-walk of errors gives far less). The subtraction of g adds eps |g| per entry,
    # negligible against pair accelerations of order 1e3.
    total = np.array([math.fsum(row) for row in pair])
    ratio = np.abs(total).max() / np.abs(pair).sum()
    assert ratio < 1e-12
    # Monaghan's term took part: approaching pairs exist in a random velocity field, and the
    # check above holds with it (its coefficient is symmetric in i and j).
    assert np.abs(pair).sum() > 0


# ---- whole solver: free flight -----------------------------------------------------------
def blob_case(dim, gravity, lower, upper, velocity, search="half"):
    vec = lambda v: "[" + ", ".join(f"{x:.17g}" for x in v) + "]"  # noqa: E731
    return load_case_text(f"""
[domain]
dimension = {dim}
lower = {vec([0.0] * dim)}
upper = {vec([2.0 if dim == 2 else 1.0] * dim)}
[particles]
dx = 0.02
h_over_dx = 2.0
search = "{search}"
[fluid]
c0 = 20.0
[viscosity.monaghan]
alpha = 0.1
[forces]
gravity = {vec(gravity)}
[time]
end = 1.0
[[blocks]]
lower = {vec(lower)}
upper = {vec(upper)}
velocity = {vec(velocity)}
""")


def pair_scale(solver):
    """sum_i sum_j m |t_ij| (1-norm over components) of the pair accelerations t_ij at the
    solver's current state, from the spec's formulas in numpy: the scale of the round-off
    of the pair sums."""
    md = solver.model
    k = KERNELS[md.combination.gradient_kernel]
    x = solver.pos.T
    v = solver.vel.T
    d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(-1)
    i, j = np.nonzero((d2 < md.H**2) & (d2 > 0))
    xij = x[i] - x[j]
    r2 = d2[i, j]
    xv = ((v[i] - v[j]) * xij).sum(-1)
    c = solver.aux[fused.AUX_PR2][i] + solver.aux[fused.AUX_PR2][j]
    c -= md.alpha * md.c0 * md.h * np.minimum(xv, 0) / ((r2 + 0.01 * md.h**2)
                                                        * 0.5 * (solver.rho[i] + solver.rho[j]))
    gw = md.params.g_norm * np.array([k.dfq(float(q)) for q in np.sqrt(r2) / md.H])
    return md.mass * np.abs(md.mass * (c * gw)[:, None] * xij).sum()


def momentum(solver):
    """Total momentum, exactly rounded (math.fsum): no summation error of its own."""
    return np.array([solver.model.mass * math.fsum(row) for row in solver.vel])


def wall_gap(solver):
    """Smallest distance from a particle to the container's walls."""
    lo = np.asarray(solver.model.planes[0::2, -1])
    hi = -np.asarray(solver.model.planes[1::2, -1])
    return min((solver.pos - lo[:, None]).min(), (hi[:, None] - solver.pos).min())


def make_solver(case, seed, noise, threads=THREADS):
    model = derive(case)
    pos, vel, kind = initial_particles(case)
    rng = np.random.default_rng(seed)
    # Random velocities (approaching pairs: Monaghan's term acts) and a slightly jittered
    # lattice (pressures vary from particle to particle).
    vel = vel + noise * rng.standard_normal(vel.shape)
    pos = pos + 0.05 * case.particles.dx * rng.uniform(-1, 1, pos.shape)
    return Solver(model, np.ascontiguousarray(pos), np.ascontiguousarray(vel), kind,
                  threads=threads)


class MomentumLedger:
    """Steps a solver and keeps the round-off budget of its total momentum.

    Per step the momentum changes by dt sum_i m a_i. Rounding enters (1) in the pair sums:
    t_ji = -t_ij exactly, so only the accumulation error is left, <= (N + 1) eps dt m
    sum_ij |t_ij| with N <= 100 terms per particle; (2) in the update v + dt a, one or two
    roundings, <= 2 eps m (|v| + dt |a|) per particle and component. The ledger sums these
    bounds; the momentum itself is summed exactly (fsum)."""

    N_MAX = 100

    def __init__(self, solver):
        self.s = solver
        self.p0 = momentum(solver)
        self.budget = 0.0
        self.dts = []

    def step(self):
        s = self.s
        s.compute()
        T = pair_scale(s)
        v1 = np.abs(s.vel).sum()
        a1 = np.abs(s.acc).sum()
        dt = s.step()
        self.dts.append(dt)
        m = s.model.mass
        self.budget += (self.N_MAX + 1) * EPS * dt * T + 2 * EPS * m * (v1 + dt * a1)
        return dt

    def error(self, gravity):
        """|P(t) - P(0) - M g t| (1-norm), t the exact sum of the steps taken."""
        s = self.s
        t = math.fsum(self.dts)
        expect = self.p0 + s.model.mass * s.n * np.asarray(gravity) * t
        return np.abs(momentum(s) - expect).sum()


@pytest.mark.parametrize("search", ["half", "full"])
@pytest.mark.parametrize("dim", [2, 3])
def test_free_flight_conserves_momentum(dim, search):
    L = 2.0 if dim == 2 else 1.0
    c = 0.5 * L
    w = 0.2 if dim == 2 else 0.16
    velocity = [0.3, -0.2, 0.1][:dim]
    case = blob_case(dim, [0.0] * dim, [c - w / 2] * dim, [c + w / 2] * dim, velocity, search)
    solver = make_solver(case, seed=dim, noise=0.5)
    ledger = MomentumLedger(solver)
    assert np.abs(ledger.p0).sum() > 0
    assert solver.model.search == search
    for _ in range(50):
        ledger.step()
        assert solver.penetrations == 0
        assert wall_gap(solver) > 0.1 * L  # far from every wall: no collision impulse
        assert np.all(np.isfinite(solver.vel))
        # the budget bounds the error at every step, not only at the end
        assert ledger.error(np.zeros(dim)) <= ledger.budget
    # the fluid did move: momentum conservation is not trivial here
    assert solver.t > 0 and np.abs(solver.acc).max() > 1.0


@pytest.mark.parametrize("dim", [2, 3])
def test_gravity_adds_exactly_mgt_until_wall_contact(dim):
    L = 2.0 if dim == 2 else 1.0
    c = 0.5 * L
    w = 0.2 if dim == 2 else 0.16
    dx = 0.02
    gravity = [0.0] * (dim - 1) + [-9.81]
    lower = [c - w / 2] * (dim - 1) + [0.015 - dx / 2]  # bottom row 1.5 cm above the floor
    upper = [c + w / 2] * (dim - 1) + [0.015 - dx / 2 + w]
    velocity = [0.1] * (dim - 1) + [-1.0]
    case = blob_case(dim, gravity, lower, upper, velocity)
    # One thread: this test is about the gravity bookkeeping; the free-flight runs above
    # cover the threaded phases (and a second thread only waits on a loaded 2-core box).
    solver = make_solver(case, seed=10 + dim, noise=0.1, threads=1)
    ledger = MomentumLedger(solver)
    steps = 0
    while True:
        ledger.step()
        steps += 1
        assert steps < 400, "the blob never reached the floor"
        if wall_gap(solver) <= 1e-12:  # a particle was put back onto a wall
            break
        assert ledger.error(gravity) <= ledger.budget, f"step {steps}"
    assert steps >= 20
    # The contact step itself is detected: the floor's impulse (1 + e) m |v_n| ~ m * 1 m/s
    # is far outside the round-off budget (so the check above can fail).
    assert ledger.error(gravity) > 1e3 * ledger.budget
