"""Transport-velocity formulation (Adami, Hu & Adams 2013): the pass against its formula in
numpy, its momentum balance, and the Taylor-Green vortex it makes accurate
(sphcli/data/reference/analytic.md)."""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sphcli.compile import Combination
from sphcli.grid import SEARCH_MODES
from sphcli.io import read_vtkhdf
from sphcli.validation.analytic import taylor_green_decay_rate, taylor_green_velocity
from sphcli.validation.taylor_green import NU, kinetic_energy_rate
from test_conservation import THREADS, random_cloud
from timeouts import scaled

REPO = Path(__file__).resolve().parents[1]
COMBO = Combination(2, "wendland_c2", "wendland_c2", "linear", monaghan=False, laminar=True)


def transport_reference(mod, pos, vel, dvt, aux, params, H):
    """accb_i = -p_b m sum_j (1/rho_i^2 + 1/rho_j^2) grad_i W_ij and the correction
    m sum_j (v_i (dvt_i . grad W)/rho_i + v_j (dvt_j . grad W)/rho_j), by brute force."""
    from sphcli.kernels import KERNELS
    x = pos.T
    d = x[:, None, :] - x[None, :, :]
    r2 = (d**2).sum(-1)
    i, j = np.nonzero((r2 < H * H) & (r2 > 0))
    q = np.sqrt(r2[i, j]) / H
    k = KERNELS[COMBO.gradient_kernel]
    gw = params.g_norm * np.array([k.dfq(float(s)) for s in q])
    grad = gw[:, None] * d[i, j]
    inv = aux[mod.AUX_INV_RHO]
    m = params.mass
    accb = np.zeros_like(x)
    np.add.at(accb, i, (-params.p_b * m * (inv[i] ** 2 + inv[j] ** 2))[:, None] * grad)
    di = (dvt.T[i] * grad).sum(-1) * inv[i]
    dj = (dvt.T[j] * grad).sum(-1) * inv[j]
    corr = np.zeros_like(x)
    np.add.at(corr, i, m * (vel.T[i] * di[:, None] + vel.T[j] * dj[:, None]))
    return accb.T, corr.T


@pytest.mark.parametrize("search", ["half", "full"])
def test_transport_pass_matches_formula_and_balances(search):
    mod, spec, cs, pos, vel, aux, params, g, m = random_cloud(COMBO, seed=5)
    n = pos.shape[1]
    params = params._replace(p_b=1.0e5)
    rng = np.random.default_rng(3)
    dvt = np.ascontiguousarray(0.01 * rng.standard_normal(pos.shape))
    gr = SEARCH_MODES[search].groups(cs, spec.dims, THREADS, pos.shape[0])
    nl = np.zeros((n, 256), dtype=np.uint32)
    cnt = np.zeros(n, dtype=np.int64)
    getattr(mod, f"density_{search}")(pos, cs, spec.dims, spec.periodic, spec.box, gr, params,
                                      np.zeros(n), np.zeros((2, n)), nl, cnt)
    acc = np.zeros_like(pos)
    accb = np.full_like(pos, np.nan)
    getattr(mod, f"transport_{search}")(pos, vel, dvt, aux, cs, spec.dims, spec.periodic,
                                        spec.box, gr, params, nl, cnt, acc, accb)
    H = 1.0 / params.inv_h
    ref_b, ref_c = transport_reference(mod, pos, vel, dvt, aux, params, H)
    # Same sums in another order: agreement to round-off of the largest terms.
    for got, ref in ((accb, ref_b), (acc, ref_c)):
        scale = np.abs(ref).max()
        assert scale > 0
        assert np.abs(got - ref).max() < 1e-10 * scale
        # Both sums are antisymmetric in i, j: their totals vanish (momentum is kept).
        total = np.array([math.fsum(row) for row in got])
        assert np.abs(total).max() < 1e-11 * np.abs(got).sum()


# The shipped 50^2 is slow (make test-slow); make test runs the same checks at 25^2 (an
# eighth of the work), where the same bounds hold (measured: decay rate -1.3 %, L1 4.2 %).
@pytest.fixture(scope="module", params=[pytest.param(0.04, id="n25"),
                                        pytest.param(0.02, id="n50", marks=pytest.mark.slow)])
def taylor_green(tmp_path_factory, request):
    out = tmp_path_factory.mktemp("tg") / "run"
    cmd = [sys.executable, "-m", "sphcli.cli", "run", str(REPO / "cases/taylor_green_2d.toml"),
           "-o", str(out), "--threads", "2", "-q", "--set", "output.every=0.25",
           "--set", f"particles.dx={request.param}"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=scaled(900))
    assert proc.returncode == 0, proc.stderr
    return out


RATE = taylor_green_decay_rate(NU)  # KE ~ exp(-16 pi^2 nu t), U = L = 1


def test_taylor_green_decay_rate(taylor_green):
    # The bound: decay rate within 10 % over 0 < t < 1 at Re = 100 (50^2 particles).
    # Measured: +2 % at 50^2 (docs/validation.md); plain WCSPH (transport off) is +48 % and fails.
    rate = kinetic_energy_rate(taylor_green, 1.0)
    assert abs(rate / RATE - 1.0) < 0.10


def test_taylor_green_velocity_field(taylor_green):
    # Velocity against the analytic field at the particles at t = 1: L1 (PySPH's metric,
    # mean | |v| - |v_exact| | / mean |v_exact|) measured 2.2 % at 50^2 (the validation
    # suite); 10 % is the bound a noisy but right flow passes and plain WCSPH with the cubic
    # spline (KE at 0.46 of exact by t = 1, speeds ~30 % low) fails.
    r = read_vtkhdf(taylor_green / "particles.vtkhdf")
    k = int(np.argmin(abs(r.times - 1.0)))
    assert abs(r.times[k] - 1.0) < 1e-9
    pts, f = r.frame(k)
    x, y = pts[:, 0], pts[:, 1]
    exact = np.linalg.norm(taylor_green_velocity(x, y, 1.0, NU), axis=1)
    speed = np.linalg.norm(f["velocity"], axis=1)
    l1 = np.abs(speed - exact).mean() / exact.mean()
    assert l1 < 0.10
