"""Smoothing kernels (spec section 1): normalisation, support, derivatives, and the
consistency of SPH sums on regular and perturbed lattices."""
import math
from fractions import Fraction

import numpy as np
import pytest

from sphcli.kernels import KERNELS

EPS = np.finfo(np.float64).eps

CASES = [(name, d) for name, k in KERNELS.items() for d in sorted(k.sigma)]
IDS = [f"{n}-{d}d" for n, d in CASES]


def vec(fn, q):
    """Apply a scalar numba kernel function elementwise."""
    return np.array([fn(float(x)) for x in np.ravel(q)]).reshape(np.shape(q))


# ---- the spec's table, written out independently ---------------------------------------
E9 = math.exp(9.0)
PI = math.pi
SPEC_SIGMA = {
    "gaussian": {1: 3 / (math.sqrt(PI) * math.erf(3)), 2: 9 * E9 / (PI * (E9 - 1)),
                 3: 27 * E9 / (PI * (math.sqrt(PI) * E9 * math.erf(3) - 6))},
    "lucy": {1: 5 / 4, 2: 5 / PI, 3: 105 / (16 * PI)},
    "spiky": {1: 2.0, 2: 10 / PI, 3: 15 / PI},
    "poly6": {1: 35 / 32, 2: 4 / PI, 3: 315 / (64 * PI)},
    "cubic_spline": {1: 4 / 3, 2: 40 / (7 * PI), 3: 8 / PI},
    "wendland_c2": {2: 7 / PI, 3: 21 / (2 * PI)},  # the registry has no 1D entry (see kernels.py)
    "wendland_c4": {1: 27 / 16, 2: 9 / PI, 3: 495 / (32 * PI)},
}
# The decimals the spec prints for the gaussian (11 decimal places, so |error| <= 5e-12).
SPEC_GAUSSIAN_DECIMALS = {1: 1.69260614115, 2: 2.86514256234, 3: 4.85098600189}


def _cubic(q):
    s = 2 * q
    return np.where(s < 1, (2 - s) ** 3 / 4 - (1 - s) ** 3, np.where(s < 2, (2 - s) ** 3 / 4, 0))


SPEC_F = {
    "gaussian": lambda q: np.exp(-9 * q * q),
    "lucy": lambda q: (1 + 3 * q) * (1 - q) ** 3,
    "spiky": lambda q: (1 - q) ** 3,
    "poly6": lambda q: (1 - q * q) ** 3,
    "cubic_spline": _cubic,
    "wendland_c2": lambda q: (1 - q) ** 4 * (1 + 4 * q),
    "wendland_c4": lambda q: (1 - q) ** 6 * (1 + 6 * q + 35 / 3 * q * q),
}


def test_registry_matches_spec_table():
    assert set(KERNELS) == set(SPEC_SIGMA)
    for name, k in KERNELS.items():
        assert set(k.sigma) == set(SPEC_SIGMA[name]), name


@pytest.mark.parametrize("name,d", CASES, ids=IDS)
def test_sigma_matches_spec(name, d):
    # Same closed forms evaluated in double precision: only the last ulp or two may differ.
    assert KERNELS[name].sigma[d] == pytest.approx(SPEC_SIGMA[name][d], rel=1e-12, abs=0)
    if name == "gaussian":
        assert abs(KERNELS[name].sigma[d] - SPEC_GAUSSIAN_DECIMALS[d]) < 5.1e-12


# ---- exact normalisation of the polynomial kernels, in rational arithmetic ---------------
def _pmul(a, b):
    out = [Fraction(0)] * (len(a) + len(b) - 1)
    for i, x in enumerate(a):
        for j, y in enumerate(b):
            out[i + j] += x * y
    return out


def _ppow(a, n):
    out = [Fraction(1)]
    for _ in range(n):
        out = _pmul(out, a)
    return out


def _padd(a, b, sb=1):
    n = max(len(a), len(b))
    a = a + [Fraction(0)] * (n - len(a))
    b = b + [Fraction(0)] * (n - len(b))
    return [x + sb * y for x, y in zip(a, b)]


def _pint(a, lo, hi):
    """int_lo^hi of the polynomial a (coefficients, lowest first)."""
    return sum(c * (Fraction(hi) ** (k + 1) - Fraction(lo) ** (k + 1)) / (k + 1)
               for k, c in enumerate(a))


F = Fraction
ONE_MINUS_Q = [F(1), F(-1)]
# Pieces (polynomial in q, lower, upper) of each polynomial kernel's f on [0, 1].
POLY_PIECES = {
    "lucy": [(_pmul([F(1), F(3)], _ppow(ONE_MINUS_Q, 3)), 0, 1)],
    "spiky": [(_ppow(ONE_MINUS_Q, 3), 0, 1)],
    "poly6": [(_ppow([F(1), F(0), F(-1)], 3), 0, 1)],
    # s = 2q: (2 - s)^3 / 4 - (1 - s)^3 on q < 1/2, (2 - s)^3 / 4 on 1/2 <= q < 1
    "cubic_spline": [
        (_padd([c / 4 for c in _ppow([F(2), F(-2)], 3)], _ppow([F(1), F(-2)], 3), -1), 0, F(1, 2)),
        ([c / 4 for c in _ppow([F(2), F(-2)], 3)], F(1, 2), 1)],
    "wendland_c2": [(_pmul(_ppow(ONE_MINUS_Q, 4), [F(1), F(4)]), 0, 1)],
    "wendland_c4": [(_pmul(_ppow(ONE_MINUS_Q, 6), [F(1), F(6), F(35, 3)]), 0, 1)],
}


@pytest.mark.parametrize("name,d", [c for c in CASES if c[0] in POLY_PIECES],
                         ids=[i for c, i in zip(CASES, IDS) if c[0] in POLY_PIECES])
def test_sigma_exact_from_unity(name, d):
    # sigma_d = 1 / (S_d int_0^1 q^(d-1) f(q) dq), S_1 = 2, S_2 = 2 pi, S_3 = 4 pi: exact
    # rationals (times 1/pi in 2D and 3D), independent of the spec's table and of floats.
    moment = sum(_pint(_pmul([F(0)] * (d - 1) + [F(1)], poly), lo, hi)
                 for poly, lo, hi in POLY_PIECES[name])
    exact = 1 / ({1: F(2), 2: F(2), 3: F(4)}[d] * moment)  # times 1/pi for d = 2, 3
    got = KERNELS[name].sigma[d] * (PI if d > 1 else 1.0)
    assert got == pytest.approx(float(exact), rel=1e-12, abs=0)


@pytest.mark.parametrize("name", sorted(KERNELS))
def test_shape_matches_spec(name):
    q = np.linspace(0, 0.999, 1000)
    # Different but equivalent evaluation orders of O(1) polynomials: a few ulps of O(1).
    np.testing.assert_allclose(vec(KERNELS[name].f, q), SPEC_F[name](q), rtol=0, atol=1e-14)


# ---- normalisation -----------------------------------------------------------------------
def radial_integral(fn, d, n=40):
    """Integral over R^d of fn(|x|) for fn supported on [0, 1]: S_d int_0^1 q^(d-1) fn(q) dq,
    S_d = 2, 2 pi, 4 pi, with Gauss-Legendre on [0, 1/2] and [1/2, 1] (the cubic spline
    changes piece at q = 1/2)."""
    x, w = np.polynomial.legendre.leggauss(n)
    surface = {1: 2.0, 2: 2 * PI, 3: 4 * PI}[d]
    total = 0.0
    for a, b in ((0.0, 0.5), (0.5, 1.0)):
        q = 0.5 * (b - a) * x + 0.5 * (b + a)
        total += 0.5 * (b - a) * np.sum(w * q ** (d - 1) * vec(fn, q))
    return surface * total


@pytest.mark.parametrize("name,d", CASES, ids=IDS)
def test_unity(name, d):
    # 40-point Gauss-Legendre per piece is exact for polynomials of degree <= 79 (every
    # kernel here is a polynomial of degree <= 10 on each piece, times q^(d-1)); the
    # gaussian is entire, and its error at n = 40 is far below round-off. What is left is
    # the round-off of an 80-term sum of O(sigma) terms, ~1e-14. Spec asks for 1e-6.
    k = KERNELS[name]
    total = k.sigma[d] * radial_integral(k.f, d)
    assert abs(total - 1.0) < 1e-12
    # Same with the H scaling: W(r) = sigma / H^d f(r / H) integrates to 1 for any H.
    H = 0.37
    scaled = radial_integral(lambda q: k.norm(d, H) * k.f(q), d) * H**d
    assert abs(scaled - 1.0) < 1e-12


@pytest.mark.parametrize("name", sorted(KERNELS))
def test_compact_support(name):
    k = KERNELS[name]
    for q in (1.0, 1.0 + 1e-15, 1.0 + 1e-9, 1.2, 1.5, 2.0, 3.0, 10.0, 1e6):
        assert k.f(q) == 0.0, q
        assert k.df(q) == 0.0, q
        assert k.dfq(q) == 0.0, q


@pytest.mark.parametrize("name", sorted(KERNELS))
def test_non_negative_and_decreasing(name):
    k = KERNELS[name]
    q = np.linspace(0.0, 1.0, 20001)[:-1]
    assert np.all(vec(k.f, q) >= 0.0)
    assert np.all(vec(k.f, q[q < 0.999]) > 0.0)
    assert np.all(vec(k.df, q) <= 0.0)


@pytest.mark.parametrize("name", sorted(KERNELS))
def test_derivative_matches_finite_difference(name):
    k = KERNELS[name]
    h = 1e-6
    q = np.linspace(0.01, 0.99, 197)
    fd = (vec(k.f, q + h) - vec(k.f, q - h)) / (2 * h)
    # Central difference: truncation h^2/6 max|f'''| (|f'''| < 2000 for all of these
    # kernels: the largest is the gaussian's, 12*81 q - 648 q^3 times exp(-9 q^2), < 150)
    # gives < 4e-10; round-off eps |f| / h < 3e-10. A wrong coefficient errs by >= 1e-3.
    np.testing.assert_allclose(vec(k.df, q), fd, rtol=0, atol=1e-8)


@pytest.mark.parametrize("name", sorted(KERNELS))
def test_dfq_times_q_is_df(name):
    k = KERNELS[name]
    q = np.concatenate([np.geomspace(1e-8, 1e-2, 50), np.linspace(1e-2, 0.9999, 500)])
    # Both are evaluations of O(1) expressions whose intermediate terms are at most ~60 in
    # size (coefficients 18, 20, 56/3, ...): a few ulps of that is < 1e-13 absolute. (The
    # cubic spline's df cancels 3 - 3 at small q, so a relative test would be wrong there.)
    np.testing.assert_allclose(vec(k.dfq, q) * q, vec(k.df, q), rtol=1e-12, atol=1e-13)
    if name == "spiky":
        assert k.dfq(0.0) == 0.0  # documented guard: coincident particles get no force
    else:
        assert math.isfinite(k.dfq(0.0))
        assert k.df(0.0) == 0.0


# ---- lattice sums ------------------------------------------------------------------------
def lattice(d, n, dx=1.0):
    """(n^d, d) regular lattice points centred on the origin, and their integer indices."""
    idx = np.stack(np.meshgrid(*[np.arange(n)] * d, indexing="ij"), -1).reshape(-1, d)
    return (idx - (n - 1) / 2) * dx, idx


def grad_w(k, d, H, xij):
    """grad_i W_ij = sigma_d / H^(d+2) dfq(q) x_ij for rows x_ij = x_i - x_j."""
    r = np.linalg.norm(xij, axis=1)
    return (k.sigma[d] / H ** (d + 2) * vec(k.dfq, r / H))[:, None] * xij


@pytest.mark.parametrize("name,d", [c for c in CASES if c[1] > 1],
                         ids=[i for c, i in zip(CASES, IDS) if c[1] > 1])
def test_gradient_matches_finite_difference_of_w(name, d):
    # Checks the convention grad_i W_ij = sigma / H^(d+2) dfq(q) x_ij, normalisation included.
    k = KERNELS[name]
    H = 0.7
    rng = np.random.default_rng(3)
    xij = rng.uniform(-H, H, size=(200, d))
    xij = xij[(np.linalg.norm(xij, axis=1) < 0.98 * H) & (np.linalg.norm(xij, axis=1) > 0.02 * H)]

    def W(x):
        return k.norm(d, H) * vec(k.f, np.linalg.norm(x, axis=1) / H)

    h = 1e-6 * H
    fd = np.stack([(W(xij + h * e) - W(xij - h * e)) / (2 * h) for e in np.eye(d)], axis=1)
    scale = k.sigma[d] / H ** (d + 1)  # |grad W| is of order sigma / H^(d+1)
    # As in the 1D test: truncation + round-off < 1e-9 of the scale.
    np.testing.assert_allclose(grad_w(k, d, H, xij), fd, rtol=0, atol=1e-7 * scale)


@pytest.mark.parametrize("kappa", [2.0, 2.6])
@pytest.mark.parametrize("name,d", [c for c in CASES if c[1] > 1],
                         ids=[i for c, i in zip(CASES, IDS) if c[1] > 1])
def test_gradient_sum_vanishes_on_lattice(name, d, kappa):
    k = KERNELS[name]
    dx = 0.01
    H = kappa * dx
    pts, _ = lattice(d, 9, dx)
    i = np.argmin(np.linalg.norm(pts, axis=1))  # the centre: all neighbours within 4 dx
    xij = pts[i] - pts
    keep = np.linalg.norm(xij, axis=1) < H
    terms = grad_w(k, d, H, xij[keep]) * dx**d
    # Exact cancellation in pairs +-x_ij; only the summation round-off remains,
    # <= N eps sum|terms| with N <= 100 neighbours.
    assert np.all(np.abs(terms.sum(axis=0)) <= 100 * EPS * np.abs(terms).sum(axis=0) + 1e-300)
    assert np.abs(terms).sum() > 0


# ---- interpolation of a linear field ------------------------------------------------------
KAPPA = 2.6
PERTURB = 0.1  # of dx, uniform in [-0.1, 0.1] dx per component
SIDE = {2: 20, 3: 12}


def _interp_setup(name, d, perturbed, seed=7):
    k = KERNELS[name]
    dx = 1.0
    H = KAPPA * dx
    x0, idx = lattice(d, SIDE[d], dx)
    rng = np.random.default_rng(seed)
    delta = rng.uniform(-PERTURB * dx, PERTURB * dx, size=x0.shape) if perturbed else 0 * x0
    x = x0 + delta
    # Interior: every lattice point that can come within H (H + 2 * 0.1 sqrt(d) dx < 3 dx
    # after perturbation) exists.
    margin = 3
    inner = np.where(np.all((idx >= margin) & (idx < SIDE[d] - margin), axis=1))[0]
    a = 1.3
    b = np.array([0.31, -0.17, 0.23])[:d]
    return k, dx, H, x0, delta, x, inner, a, b


def _sums(k, d, H, V, x, inner, fvals):
    """Plain sum_j f_j W_ij V and Shepard (normalised) form, for particles inner."""
    plain = np.empty(inner.size)
    shep = np.empty(inner.size)
    for n, i in enumerate(inner):
        r = np.linalg.norm(x[i] - x, axis=1)
        j = np.where(r < H)[0]
        wv = k.norm(d, H) * vec(k.f, r[j] / H) * V
        plain[n] = np.sum(fvals[j] * wv)
        shep[n] = plain[n] / np.sum(wv)
    return plain, shep


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("name", sorted(KERNELS))
def test_shepard_reproduces_constant_on_perturbed_lattice(name, d):
    k, dx, H, x0, delta, x, inner, a, b = _interp_setup(name, d, True)
    _, shep = _sums(k, d, H, dx**d, x, inner, np.full(x.shape[0], a))
    # sum(a w) / sum(w) with w >= 0: each sum has relative error <= N eps, N <= 120.
    np.testing.assert_allclose(shep, a, rtol=500 * EPS, atol=0)


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("name", sorted(KERNELS))
def test_linear_field_on_regular_lattice(name, d):
    # Unperturbed lattice: the first moment sum_j x_ji W_ij vanishes by symmetry, so the
    # Shepard form is exact for f = a + b.x and the plain form is f_i times the lattice sum
    # L0 = sum_j W_ij V (its quadrature error, not round-off, is what separates it from f_i).
    k, dx, H, x0, delta, x, inner, a, b = _interp_setup(name, d, False)
    f = a + x @ b
    plain, shep = _sums(k, d, H, dx**d, x, inner, f)
    L0 = np.sum(k.norm(d, H) * vec(k.f, np.linalg.norm(x0[inner[0]] - x0, axis=1) / H)) * dx**d
    # Round-off: ~N eps times the largest |f_j| (<= |a| + |b| 12 dx < 6) over |f_i| >= 0.0x;
    # scale the check by max |f| instead of f_i, since f_i may pass near 0.
    fmax = np.abs(f).max()
    np.testing.assert_allclose(shep, f[inner], rtol=0, atol=500 * EPS * fmax)
    np.testing.assert_allclose(plain, L0 * f[inner], rtol=0, atol=500 * EPS * fmax)
    # The lattice sum is the unity integral up to the quadrature error of a lattice of
    # spacing H/2.6: not round-off, but a wrong sigma (factors like pi, 2^d) is far outside.
    assert abs(L0 - 1.0) < 0.15


def _first_order(k, d, H, dx, x0, inner, a, b):
    """First-order (in the perturbation delta) theory of the interpolation error e_i.

    With z_j = x0_i - x0_j, Delta_j = delta_i - delta_j and W(z + Delta) ~ W(z) + grad W(z).Delta,
    and using sum_j z_j W(z_j) = 0 and sum_j grad W(z_j) = 0 on the regular lattice:
      plain:   P_i - f_i ~ f0_i (L0 - 1) + sum_j c_j . delta_j,
               c_j = V [W_j b - (f0_i - b.z_j) grad W_j]  (j != i),
               c_i = -V sum_j (b.z_j) grad W_j - b + V W_0 b;
      Shepard: S_i - f_i ~ (1/L0) sum_j s_j . delta_j,
               s_j = V [W_j b + (b.z_j) grad W_j]  (j != i),  s_i = -sum_{j != i} s_j.
    The delta components are independent, uniform on [-e dx, e dx], variance (e dx)^2 / 3,
    so each error has the standard deviation sqrt((e dx)^2 / 3 sum |c|^2)."""
    V = dx**d
    var = (PERTURB * dx) ** 2 / 3.0
    out = []
    for i in inner:
        z = x0[i] - x0
        r = np.linalg.norm(z, axis=1)
        # Neighbours that can enter the support after perturbation carry W = 0 and grad W = 0
        # at zero order, so the lattice points within H are all that matter at first order.
        j = np.where((r < H) & (r > 0))[0]
        W = k.norm(d, H) * vec(k.f, r[j] / H)
        G = grad_w(k, d, H, z[j])
        bz = z[j] @ b
        f0 = a + x0[i] @ b
        L0 = np.sum(W) * V + k.norm(d, H) * k.f(0.0) * V
        cj = V * (W[:, None] * b - (f0 - bz)[:, None] * G)
        ci = -V * (bz[:, None] * G).sum(axis=0) - b + V * k.norm(d, H) * k.f(0.0) * b
        sj = V * (W[:, None] * b + bz[:, None] * G)
        si = -sj.sum(axis=0)
        sd_plain = math.sqrt(var * (np.sum(cj**2) + np.sum(ci**2)))
        sd_shep = math.sqrt(var * (np.sum(sj**2) + np.sum(si**2))) / L0
        out.append((f0 * (L0 - 1.0), sd_plain, sd_shep))
    return np.array(out).T


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("name", sorted(KERNELS))
def test_linear_field_on_perturbed_lattice(name, d):
    """On a perturbed lattice neither form is exact for a linear field: the Shepard form
    reproduces constants only, and its error b . sum_j x_ji W_ij / sum_j W_ij is first order
    in the perturbation. Both errors are checked against their first-order statistics
    (see _first_order): the standardised errors have unit variance to first order; second
    order terms are O(e dx / H * |f''| / |f'|) ~ 0.04 * O(5) relative, and the sample RMS of
    >= 196 particles scatters by ~5%, so RMS <= 1.5 holds with room; a sum of >= 20
    independent uniforms is close to normal, so no particle lies beyond 7 sd."""
    k, dx, H, x0, delta, x, inner, a, b = _interp_setup(name, d, True)
    f = a + x @ b
    plain, shep = _sums(k, d, H, dx**d, x, inner, f)
    mean_plain, sd_plain, sd_shep = _first_order(k, d, H, dx, x0, inner, a, b)
    zp = (plain - f[inner] - mean_plain) / sd_plain
    zs = (shep - f[inner]) / sd_shep
    for z in (zp, zs):
        assert math.sqrt(np.mean(z**2)) < 1.5
        assert np.max(np.abs(z)) < 7.0
    # And the error is first order in the perturbation, not round-off: the standard
    # deviations themselves are a few percent of |b| dx at most.
    assert np.all(sd_shep < 0.1 * np.linalg.norm(b) * dx)
