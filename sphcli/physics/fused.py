"""The SPH passes, as a template compiled once per model combination.

The block between the ``bindings`` markers names the chosen kernel functions, dimension and
switches as module globals. numba freezes globals at compile time, so a switch that is off
is dead code and the pair loops carry no branch on model names. ``sphcli.compile`` writes
a copy of this file with other bindings for each combination a case selects; numba's
on-disk cache then serves it to later runs. Imported as it is, this module is the default
combination in 2D.

One step's passes (spec sections 2-5):
  density  visits the cell grid (half or full stencil), sums rho_i = m sum_j W_ij
           (mass density; number density n_i = sum_j W_ij gives rho_i = m n_i, the same
           with equal masses), the near-pressure sums D_i, D_near_i when enabled, and
           records each particle's neighbours (r < H) in a list; with CONTINUITY the
           density is state instead, integrated from d rho/dt of the force pass;
  eos      p_i and the per-particle factors the gradient forms need;
  forces   walks the neighbour lists: pressure gradient (symmetric, difference or
           canonical form), near-pressure, viscosities, body force;
  radial   the article's radial-velocity averaging (a velocity change, not a force).
Every pair term is a x_ij + b v_ij: on particle i with coefficients (a_i, b) and on j with
(a_j, b) and the opposite sign, a_j = a_i for the forms that conserve momentum.

Neighbour lists: in the half mode particle i lists the j it visits (each pair once, j in
i's slab or the next), so the later passes keep the even/odd slab phases; in the full mode
every particle lists all its neighbours and writes only itself.
"""
import numba as nb
import numpy as np

from sphcli.grid import MAX_FULL_SPANS, MAX_HALF_SPANS, full_spans, half_spans, own_span_end
# All three: the generated bindings below set GRADIENT to one of them.
from sphcli.physics.pressure import CANONICAL, DIFFERENCE, SYMMETRIC  # noqa: F401

# --- bindings ---
from sphcli.kernels import wendland_c2_f as W_F, wendland_c2_dfq as G_F  # noqa: E402
from sphcli.physics.eos import tait7 as EOS, tait7_inv as EOS_INV  # noqa: E402
DIM = 2
GRADIENT = SYMMETRIC
MONAGHAN = True
LAMINAR = False
PSE = False
NEAR = False
BUOYANCY = False
CONTINUITY = False
PX = False
PY = False
PZ = False
# --- end bindings ---

# error_model="numpy": numba's default Python error model guards every division with a
# ZeroDivisionError branch, which stops LLVM from vectorising pair loops (measured 1.6x on
# a force loop). Pair loops are written branch-free (selects) for the same reason.
_inline = nb.njit(cache=True, inline="always", fastmath=True, error_model="numpy")
_par = nb.njit(cache=True, parallel=True, fastmath=True, error_model="numpy")

# The params array (built by sphcli.solver.pass_params).
(P_MASS, P_INV_H, P_H2, P_WNORM, P_GNORM, P_ALPHA_C0_H, P_ETA2, P_NU2, P_NUD, P_KNEAR,
 P_KNN, P_D0, P_RHO_AMB, P_GAIN, P_PB) = range(15)
N_PARAMS = 15

# Rows of the per-particle aux array filled by eos_pass.
AUX_PR2, AUX_P, AUX_INV_RHO, AUX_PNEAR, AUX_PNN, AUX_DRHO = range(6)
N_AUX = 6


@_inline
def _xyz(a, i):
    return a[0, i], a[1, i], (a[2, i] if DIM == 3 else 0.0)


@_inline
def _sep(pos, xi, yi, zi, j, box):
    """x_i - x_j (minimum image along periodic axes: folded away when none is)."""
    dx = xi - pos[0, j]
    dy = yi - pos[1, j]
    dz = (zi - pos[2, j]) if DIM == 3 else 0.0
    if PX:
        dx -= box[0] * np.floor(dx * box[3] + 0.5)
    if PY:
        dy -= box[1] * np.floor(dy * box[4] + 0.5)
    if PZ and DIM == 3:
        dz -= box[2] * np.floor(dz * box[5] + 0.5)
    return dx, dy, dz


@_inline
def _cell_xyz(c, nx, ny):
    t = c // nx
    return c % nx, t % ny, t // ny


# ---- density: grid visitation, neighbour lists -------------------------------------------
@_inline
def _collect(pos, xi, yi, zi, a, b, box, H2, nl, i, k, cap):
    """Append to i's neighbour list the j in [a, b) with r < H (branch-free: the slot is
    written always, the count advances only for neighbours); returns the new count."""
    for j in range(np.uint64(a), np.uint64(b)):
        dx, dy, dz = _sep(pos, xi, yi, zi, j, box)
        r2 = dx * dx + dy * dy + dz * dz
        nl[i, min(k, cap - 1)] = j
        k += 1 if r2 < H2 else 0
    return k


@_inline
def _reported(m, cap):
    """The list length a pass reports: a list that reached the capacity may have had its
    last slot overwritten by later candidates (see _collect), so it counts as overflow."""
    return m if m < cap else m + 1


@_inline
def _density_i(pos, i, cnt, nl, box, params, rho, near, scatter):
    """Kernel sums over i's listed neighbours; with scatter (half lists) each pair's share
    is also added to j."""
    xi, yi, zi = _xyz(pos, i)
    invH = params[P_INV_H]
    s = 0.0
    d1 = 0.0
    d2 = 0.0
    for t in range(cnt[i]):
        j = nl[i, t]
        dx, dy, dz = _sep(pos, xi, yi, zi, j, box)
        q = np.sqrt(dx * dx + dy * dy + dz * dz) * invH
        if not CONTINUITY:
            w = W_F(q)
            s += w
            if scatter:
                rho[j] += w
        if NEAR:
            u = 1.0 - q
            u2 = u * u
            d1 += u2
            d2 += u2 * u
            if scatter:
                near[0, j] += u2
                near[1, j] += u2 * u
    if not CONTINUITY:
        rho[i] += s
    if NEAR:
        near[0, i] += d1
        near[1, i] += d2


@_par
def density_half(pos, cell_start, dims, per, box, groups, params, rho, near, nl, cnt):
    """Summation density and half neighbour lists: each pair once, listed at the particle
    that visits it; even slabs then odd slabs in parallel, thread g taking the slabs
    groups[phase, g] .. groups[phase, g + 1] of that parity. Returns the longest list
    (the caller grows nl and repeats if it exceeds nl's capacity)."""
    H2 = params[P_H2]
    nx = dims[0]
    ny = dims[1]
    per_slab = nx * ny if DIM == 3 else nx
    nthreads = groups.shape[1] - 1
    cap = nl.shape[1]
    if not CONTINUITY:
        rho[:] = 0.0
    if NEAR:
        near[:] = 0.0
    spans = np.empty((nthreads, MAX_HALF_SPANS, 2), dtype=np.int64)
    longest = np.zeros(nthreads, dtype=np.int64)
    for phase in range(2):
        for g in nb.prange(nthreads):
            sp = spans[g]
            for k in range(groups[phase, g], groups[phase, g + 1]):
                c0 = (phase + 2 * k) * per_slab
                for c in range(c0, c0 + per_slab):
                    ix, iy, iz = _cell_xyz(c, nx, ny)
                    ns = half_spans(cell_start, c, ix, iy, iz, dims, per, sp)
                    e0 = own_span_end(cell_start, c, ix, nx)
                    for i in range(cell_start[c], cell_start[c + 1]):
                        xi, yi, zi = _xyz(pos, i)
                        m = _collect(pos, xi, yi, zi, i + 1, e0, box, H2, nl, i, 0, cap)
                        for q in range(ns):
                            m = _collect(pos, xi, yi, zi, sp[q, 0], sp[q, 1], box, H2, nl, i,
                                         m, cap)
                        longest[g] = max(longest[g], _reported(m, cap))
                        cnt[i] = min(m, cap)
                        _density_i(pos, i, cnt, nl, box, params, rho, near, True)
    if not CONTINUITY:
        w0 = W_F(0.0)  # the self term
        wm = params[P_WNORM] * params[P_MASS]
        for i in nb.prange(rho.size):
            rho[i] = (rho[i] + w0) * wm
    return longest.max()


@_par
def density_full(pos, cell_start, dims, per, box, groups, params, rho, near, nl, cnt):
    """Summation density and full neighbour lists, gathered: thread g takes the cells
    groups[g] .. groups[g + 1] and writes only their particles."""
    H2 = params[P_H2]
    nx = dims[0]
    ny = dims[1]
    nthreads = groups.size - 1
    cap = nl.shape[1]
    spans = np.empty((nthreads, MAX_FULL_SPANS, 2), dtype=np.int64)
    longest = np.zeros(nthreads, dtype=np.int64)
    for g in nb.prange(nthreads):
        sp = spans[g]
        for c in range(groups[g], groups[g + 1]):
            ix, iy, iz = _cell_xyz(c, nx, ny)
            ns = full_spans(cell_start, ix, iy, iz, dims, per, sp)
            for i in range(cell_start[c], cell_start[c + 1]):
                xi, yi, zi = _xyz(pos, i)
                m = 0
                for q in range(ns):
                    # Split the span around i itself: the list holds neighbours only.
                    a = sp[q, 0]
                    b = sp[q, 1]
                    if a <= i < b:
                        m = _collect(pos, xi, yi, zi, a, i, box, H2, nl, i, m, cap)
                        m = _collect(pos, xi, yi, zi, i + 1, b, box, H2, nl, i, m, cap)
                    else:
                        m = _collect(pos, xi, yi, zi, a, b, box, H2, nl, i, m, cap)
                longest[g] = max(longest[g], _reported(m, cap))
                cnt[i] = min(m, cap)
                if not CONTINUITY:
                    rho[i] = 0.0
                if NEAR:
                    near[0, i] = 0.0
                    near[1, i] = 0.0
                _density_i(pos, i, cnt, nl, box, params, rho, near, False)
    if not CONTINUITY:
        w0 = W_F(0.0)  # the self term
        wm = params[P_WNORM] * params[P_MASS]
        for i in nb.prange(rho.size):
            rho[i] = (rho[i] + w0) * wm
    return longest.max()


# ---- equation of state ---------------------------------------------------------------------
@_par
def eos_pass(rho, near, eos_params, params, aux):
    """Pressure from the equation of state and the per-particle factors of the pair terms;
    near-pressure P_i = k (D_i - D_0), P_near_i = k_near D_near_i (Clavet et al. 2005)."""
    for i in nb.prange(rho.size):
        r = rho[i]
        p = EOS(r, eos_params)
        inv = 1.0 / r
        aux[AUX_P, i] = p
        aux[AUX_INV_RHO, i] = inv
        aux[AUX_PR2, i] = p * inv * inv
        if NEAR:
            aux[AUX_PNEAR, i] = params[P_KNEAR] * (near[0, i] - params[P_D0])
            aux[AUX_PNN, i] = params[P_KNN] * near[1, i]


# ---- forces --------------------------------------------------------------------------------
@_inline
def _pair_coeffs(r2, xv, aux, i, j, params):
    """(a_i, a_j, b, gw): the pair's acceleration is a_i x_ij + b v_ij on i and
    -(a_j x_ij + b v_ij) on j; grad_i W_ij = gw x_ij."""
    m = params[P_MASS]
    r = np.sqrt(r2)
    q = r * params[P_INV_H]
    gw = params[P_GNORM] * G_F(q)  # grad_i W_ij = gw x_ij
    # Pressure gradient (spec 3): -(1/rho_i) grad p_i.
    if GRADIENT == SYMMETRIC:  # equal and opposite
        ai = -m * (aux[AUX_PR2, i] + aux[AUX_PR2, j]) * gw
        aj = ai
    elif GRADIENT == DIFFERENCE:  # grad p_i = (1/rho_i) sum m (p_j - p_i) grad W
        dp = aux[AUX_P, j] - aux[AUX_P, i]
        ai = -m * dp * aux[AUX_INV_RHO, i] * aux[AUX_INV_RHO, i] * gw
        aj = m * dp * aux[AUX_INV_RHO, j] * aux[AUX_INV_RHO, j] * gw
    else:  # CANONICAL: grad p_i = sum (m / rho_j) p_j grad W
        f = -m * aux[AUX_INV_RHO, i] * aux[AUX_INV_RHO, j] * gw
        ai = f * aux[AUX_P, j]
        aj = f * aux[AUX_P, i]
    b = 0.0
    inv_rho_bar = 2.0 * aux[AUX_INV_RHO, i] * aux[AUX_INV_RHO, j] / (
        aux[AUX_INV_RHO, i] + aux[AUX_INV_RHO, j])
    if MONAGHAN or LAMINAR:
        inv_r2e = 1.0 / (r2 + params[P_ETA2])
    if MONAGHAN:
        # Pi_ij = -alpha c0 mu_ij / rho_bar, mu_ij = h v.x / (r^2 + eta^2), approaching only
        xn = xv if xv < 0.0 else 0.0
        v = m * params[P_ALPHA_C0_H] * xn * inv_r2e * inv_rho_bar * gw
        ai += v
        aj += v
    if LAMINAR:
        # Morris et al. (1997): m 2 nu (x . grad W) / (rho_bar (r^2 + eta^2)) v_ij
        b += m * params[P_NU2] * gw * r2 * inv_rho_bar * inv_r2e
    if PSE:
        # Shear diffusion: nu_d (m / rho) (v_j - v_i) W_ij, rho the pair mean (symmetric)
        b -= params[P_NUD] * m * params[P_WNORM] * W_F(q) * inv_rho_bar
    if NEAR:
        u = 1.0 - q if q < 1.0 else 0.0
        mag = 0.5 * ((aux[AUX_PNEAR, i] + aux[AUX_PNEAR, j]) * u
                     + (aux[AUX_PNN, i] + aux[AUX_PNN, j]) * u * u)
        c = mag / r if r2 > 0.0 else 0.0
        ai += c
        aj += c
    return ai, aj, b, gw


@_inline
def _body_force(acc, i, gravity, aux, params):
    """Gravity, with buoyancy against an ambient density: g (rho - rho_amb) / rho."""
    f = 1.0
    if BUOYANCY:
        f = 1.0 - params[P_RHO_AMB] * aux[AUX_INV_RHO, i]
    for k in range(DIM):
        acc[k, i] = gravity[k] * f


@_inline
def _forces_i(pos, vel, aux, i, cnt, nl, box, params, acc, scatter):
    xi, yi, zi = _xyz(pos, i)
    ui, vi, wi = _xyz(vel, i)
    ax = 0.0
    ay = 0.0
    az = 0.0
    for t in range(cnt[i]):
        j = nl[i, t]
        dx, dy, dz = _sep(pos, xi, yi, zi, j, box)
        du = ui - vel[0, j]
        dv = vi - vel[1, j]
        dw = (wi - vel[2, j]) if DIM == 3 else 0.0
        r2 = dx * dx + dy * dy + dz * dz
        xv = dx * du + dy * dv + dz * dw
        ai, aj, b, gw = _pair_coeffs(r2, xv, aux, i, j, params)
        ax += ai * dx + b * du
        ay += ai * dy + b * dv
        if scatter:
            acc[0, j] -= aj * dx + b * du
            acc[1, j] -= aj * dy + b * dv
        if DIM == 3:
            az += ai * dz + b * dw
            if scatter:
                acc[2, j] -= aj * dz + b * dw
    acc[0, i] += ax
    acc[1, i] += ay
    if DIM == 3:
        acc[2, i] += az


@_par
def forces_half(pos, vel, aux, cell_start, dims, per, box, groups, params, gravity, nl, cnt,
                acc):
    """Pair accelerations over the half lists (each pair once, both ends), plus the body
    force; the lists' pairs touch a slab and the next, hence the even/odd phases."""
    nx = dims[0]
    ny = dims[1]
    per_slab = nx * ny if DIM == 3 else nx
    nthreads = groups.shape[1] - 1
    for i in nb.prange(cnt.size):
        _body_force(acc, i, gravity, aux, params)
    for phase in range(2):
        for g in nb.prange(nthreads):
            for k in range(groups[phase, g], groups[phase, g + 1]):
                c0 = (phase + 2 * k) * per_slab
                # A slab's particles are contiguous in cell order.
                for i in range(cell_start[c0], cell_start[c0 + per_slab]):
                    _forces_i(pos, vel, aux, i, cnt, nl, box, params, acc, True)


@_par
def forces_full(pos, vel, aux, cell_start, dims, per, box, groups, params, gravity, nl, cnt,
                acc):
    """Pair accelerations gathered over the full lists: each particle writes only itself."""
    nthreads = groups.size - 1
    for g in nb.prange(nthreads):
        for i in range(cell_start[groups[g]], cell_start[groups[g + 1]]):
            _body_force(acc, i, gravity, aux, params)
            _forces_i(pos, vel, aux, i, cnt, nl, box, params, acc, False)


# ---- radial-velocity averaging (the article's viscosity) -------------------------------------
@_inline
def _radial_i(pos, vel, i, cnt, nl, box, params, dvel, scatter):
    """For each approaching pair, move both radial velocities toward their mean by
    gain (1 - r/H): dv_i = -gain (1 - q) (v_ij . x_ij) x_ij / (2 r^2), dv_j = -dv_i."""
    xi, yi, zi = _xyz(pos, i)
    ui, vi, wi = _xyz(vel, i)
    gain = params[P_GAIN]
    for t in range(cnt[i]):
        j = nl[i, t]
        dx, dy, dz = _sep(pos, xi, yi, zi, j, box)
        r2 = dx * dx + dy * dy + dz * dz
        xv = dx * (ui - vel[0, j]) + dy * (vi - vel[1, j])
        if DIM == 3:
            xv += dz * (wi - vel[2, j])
        q = np.sqrt(r2) * params[P_INV_H]
        c = -0.5 * gain * (1.0 - q) * xv / r2 if (xv < 0.0 and r2 > 0.0) else 0.0
        dvel[0, i] += c * dx
        dvel[1, i] += c * dy
        if scatter:
            dvel[0, j] -= c * dx
            dvel[1, j] -= c * dy
        if DIM == 3:
            dvel[2, i] += c * dz
            if scatter:
                dvel[2, j] -= c * dz


@_par
def radial_half(pos, vel, cell_start, dims, per, box, groups, params, nl, cnt, dvel):
    """Velocity changes of radial averaging over the half lists (applied by the caller
    all at once, so the result does not depend on the visiting order)."""
    nx = dims[0]
    ny = dims[1]
    per_slab = nx * ny if DIM == 3 else nx
    nthreads = groups.shape[1] - 1
    dvel[:] = 0.0
    for phase in range(2):
        for g in nb.prange(nthreads):
            for k in range(groups[phase, g], groups[phase, g + 1]):
                c0 = (phase + 2 * k) * per_slab
                for i in range(cell_start[c0], cell_start[c0 + per_slab]):
                    _radial_i(pos, vel, i, cnt, nl, box, params, dvel, True)


@_par
def radial_full(pos, vel, cell_start, dims, per, box, groups, params, nl, cnt, dvel):
    nthreads = groups.size - 1
    for g in nb.prange(nthreads):
        for i in range(cell_start[groups[g]], cell_start[groups[g + 1]]):
            for k in range(DIM):
                dvel[k, i] = 0.0
            _radial_i(pos, vel, i, cnt, nl, box, params, dvel, False)


# ---- walls of boundary particles (Adami, Hu & Adams 2012) ------------------------------------
@_inline
def _wall_sums_i(pos, vel, kind, aux, rho, gravity, i, cnt, nl, box, params, vsum, psum, wsum,
                 scatter):
    """Kernel-weighted sums over the fluid neighbours of boundary particles: velocity, and
    pressure extrapolated hydrostatically to the wall particle, p_f + rho_f g . (x_w - x_f)."""
    xi, yi, zi = _xyz(pos, i)
    for t in range(cnt[i]):
        j = nl[i, t]
        if kind[i] == kind[j]:
            continue
        dx, dy, dz = _sep(pos, xi, yi, zi, j, box)
        w = W_F(np.sqrt(dx * dx + dy * dy + dz * dz) * params[P_INV_H])
        gr = gravity[0] * dx + gravity[1] * dy  # g . (x_i - x_j)
        if DIM == 3:
            gr += gravity[2] * dz
        if kind[i] != 0:  # i wall, j fluid: r_wf = x_i - x_j
            wsum[i] += w
            psum[i] += w * (aux[AUX_P, j] + rho[j] * gr)
            for k in range(DIM):
                vsum[k, i] += w * vel[k, j]
        elif scatter:  # i fluid, j wall: r_wf = x_j - x_i
            wsum[j] += w
            psum[j] += w * (aux[AUX_P, i] - rho[i] * gr)
            for k in range(DIM):
                vsum[k, j] += w * vel[k, i]


@_inline
def _wall_state(vel, kind, aux, eos_params, vsum, psum, wsum, vv, i):
    """What a particle shows the fluid: its own velocity if fluid; for a wall particle next
    to fluid, the ghost velocity 2 v_wall - <v_fluid>, which puts the no-slip condition on
    the wall surface rather than half a spacing inside it, and the pressure of the fluid
    extrapolated to it (with the density of that pressure), which holds the fluid up
    without the summation deficit of the outer wall layers."""
    wall = kind[i] != 0 and wsum[i] > 0.0
    for k in range(DIM):
        vv[k, i] = 2.0 * vel[k, i] - vsum[k, i] / wsum[i] if wall else vel[k, i]
    if wall:
        p = psum[i] / wsum[i]
        r = EOS_INV(p, eos_params)
        inv = 1.0 / r
        aux[AUX_P, i] = p
        aux[AUX_INV_RHO, i] = inv
        aux[AUX_PR2, i] = p * inv * inv


@_par
def walls_half(pos, vel, kind, aux, rho, gravity, eos_params, cell_start, dims, per, box,
               groups, params, nl, cnt, vsum, psum, wsum, vv):
    nx = dims[0]
    ny = dims[1]
    per_slab = nx * ny if DIM == 3 else nx
    nthreads = groups.shape[1] - 1
    vsum[:] = 0.0
    psum[:] = 0.0
    wsum[:] = 0.0
    for phase in range(2):
        for g in nb.prange(nthreads):
            for k in range(groups[phase, g], groups[phase, g + 1]):
                c0 = (phase + 2 * k) * per_slab
                for i in range(cell_start[c0], cell_start[c0 + per_slab]):
                    _wall_sums_i(pos, vel, kind, aux, rho, gravity, i, cnt, nl, box, params,
                                 vsum, psum, wsum, True)
    for i in nb.prange(cnt.size):
        _wall_state(vel, kind, aux, eos_params, vsum, psum, wsum, vv, i)


@_par
def walls_full(pos, vel, kind, aux, rho, gravity, eos_params, cell_start, dims, per, box,
               groups, params, nl, cnt, vsum, psum, wsum, vv):
    nthreads = groups.size - 1
    for g in nb.prange(nthreads):
        for i in range(cell_start[groups[g]], cell_start[groups[g + 1]]):
            wsum[i] = 0.0
            psum[i] = 0.0
            for k in range(DIM):
                vsum[k, i] = 0.0
            _wall_sums_i(pos, vel, kind, aux, rho, gravity, i, cnt, nl, box, params, vsum,
                         psum, wsum, False)
    # Set only after every particle's sums: the sums read the fluid's pressures alone, but
    # a gather must not see a wall state half-updated by another thread.
    for i in nb.prange(cnt.size):
        _wall_state(vel, kind, aux, eos_params, vsum, psum, wsum, vv, i)


# ---- particle shifting (Skillen et al. 2013), for confined flows ------------------------------
@_inline
def _concentration_gradient_i(pos, aux, i, cnt, nl, box, params, grad, scatter):
    """grad C_i = sum_j (m / rho_j) grad_i W_ij, the gradient of the particle concentration:
    it points to where particles are crowded, so shifting along -grad C evens them out."""
    xi, yi, zi = _xyz(pos, i)
    m = params[P_MASS]
    for t in range(cnt[i]):
        j = nl[i, t]
        dx, dy, dz = _sep(pos, xi, yi, zi, j, box)
        q = np.sqrt(dx * dx + dy * dy + dz * dz) * params[P_INV_H]
        gw = params[P_GNORM] * G_F(q)
        ci = m * aux[AUX_INV_RHO, j] * gw
        grad[0, i] += ci * dx
        grad[1, i] += ci * dy
        if DIM == 3:
            grad[2, i] += ci * dz
        if scatter:
            cj = m * aux[AUX_INV_RHO, i] * gw  # grad_j W_ji = -gw x_ij
            grad[0, j] -= cj * dx
            grad[1, j] -= cj * dy
            if DIM == 3:
                grad[2, j] -= cj * dz


@_par
def shift_half(pos, aux, cell_start, dims, per, box, groups, params, nl, cnt, grad):
    nx = dims[0]
    ny = dims[1]
    per_slab = nx * ny if DIM == 3 else nx
    nthreads = groups.shape[1] - 1
    grad[:] = 0.0
    for phase in range(2):
        for g in nb.prange(nthreads):
            for k in range(groups[phase, g], groups[phase, g + 1]):
                c0 = (phase + 2 * k) * per_slab
                for i in range(cell_start[c0], cell_start[c0 + per_slab]):
                    _concentration_gradient_i(pos, aux, i, cnt, nl, box, params, grad, True)


@_par
def shift_full(pos, aux, cell_start, dims, per, box, groups, params, nl, cnt, grad):
    nthreads = groups.size - 1
    for g in nb.prange(nthreads):
        for i in range(cell_start[groups[g]], cell_start[groups[g + 1]]):
            for k in range(DIM):
                grad[k, i] = 0.0
            _concentration_gradient_i(pos, aux, i, cnt, nl, box, params, grad, False)


# ---- transport velocity (Adami, Hu & Adams 2013) ---------------------------------------------
@_inline
def _transport_i(pos, vel, dvt, aux, i, cnt, nl, box, params, acc, accb, scatter):
    """Two sums over the pair gradients grad_i W_ij = gw x_ij, in the symmetric form:
    accb, the background pressure's push -p_b sum m (1/rho_i^2 + 1/rho_j^2) grad W, which
    makes the transport velocity v + dvt carry particles towards an even spread; and on
    acc the correction for moving with it, (1/rho) div A, A = rho v (x) dvt, as
    sum m (A_i/rho_i^2 + A_j/rho_j^2) . grad W, where (A . grad W) = rho v (dvt . grad W)."""
    xi, yi, zi = _xyz(pos, i)
    ui, vi, wi = _xyz(vel, i)
    ti, si, ri = _xyz(dvt, i)
    m = params[P_MASS]
    pb = params[P_PB]
    inv_i = aux[AUX_INV_RHO, i]
    bx = 0.0
    by = 0.0
    bz = 0.0
    ax = 0.0
    ay = 0.0
    az = 0.0
    for t in range(cnt[i]):
        j = nl[i, t]
        dx, dy, dz = _sep(pos, xi, yi, zi, j, box)
        q = np.sqrt(dx * dx + dy * dy + dz * dz) * params[P_INV_H]
        gw = params[P_GNORM] * G_F(q)
        inv_j = aux[AUX_INV_RHO, j]
        cb = -pb * m * (inv_i * inv_i + inv_j * inv_j) * gw
        # (dvt . x_ij) / rho for both ends
        di = (ti * dx + si * dy) * inv_i
        dj = (dvt[0, j] * dx + dvt[1, j] * dy) * inv_j
        if DIM == 3:
            di += ri * dz * inv_i
            dj += dvt[2, j] * dz * inv_j
        di *= m * gw
        dj *= m * gw
        fx = ui * di + vel[0, j] * dj
        fy = vi * di + vel[1, j] * dj
        bx += cb * dx
        by += cb * dy
        ax += fx
        ay += fy
        if scatter:
            accb[0, j] -= cb * dx
            accb[1, j] -= cb * dy
            acc[0, j] -= fx
            acc[1, j] -= fy
        if DIM == 3:
            fz = wi * di + vel[2, j] * dj
            bz += cb * dz
            az += fz
            if scatter:
                accb[2, j] -= cb * dz
                acc[2, j] -= fz
    accb[0, i] += bx
    accb[1, i] += by
    acc[0, i] += ax
    acc[1, i] += ay
    if DIM == 3:
        accb[2, i] += bz
        acc[2, i] += az


@_par
def transport_half(pos, vel, dvt, aux, cell_start, dims, per, box, groups, params, nl, cnt,
                   acc, accb):
    nx = dims[0]
    ny = dims[1]
    per_slab = nx * ny if DIM == 3 else nx
    nthreads = groups.shape[1] - 1
    accb[:] = 0.0
    for phase in range(2):
        for g in nb.prange(nthreads):
            for k in range(groups[phase, g], groups[phase, g + 1]):
                c0 = (phase + 2 * k) * per_slab
                for i in range(cell_start[c0], cell_start[c0 + per_slab]):
                    _transport_i(pos, vel, dvt, aux, i, cnt, nl, box, params, acc, accb, True)


@_par
def transport_full(pos, vel, dvt, aux, cell_start, dims, per, box, groups, params, nl, cnt,
                   acc, accb):
    nthreads = groups.size - 1
    for g in nb.prange(nthreads):
        for i in range(cell_start[groups[g]], cell_start[groups[g + 1]]):
            for k in range(DIM):
                accb[k, i] = 0.0
            _transport_i(pos, vel, dvt, aux, i, cnt, nl, box, params, acc, accb, False)


# ---- continuity density (Monaghan 1992) ------------------------------------------------------
@_inline
def _divergence_i(pos, vel, i, cnt, nl, box, params, drho, scatter):
    """d rho_i / dt = sum_j m v_ij . grad_i W_ij; each pair adds the same to j."""
    xi, yi, zi = _xyz(pos, i)
    ui, vi, wi = _xyz(vel, i)
    s = 0.0
    for t in range(cnt[i]):
        j = nl[i, t]
        dx, dy, dz = _sep(pos, xi, yi, zi, j, box)
        xv = dx * (ui - vel[0, j]) + dy * (vi - vel[1, j])
        if DIM == 3:
            xv += dz * (wi - vel[2, j])
        q = np.sqrt(dx * dx + dy * dy + dz * dz) * params[P_INV_H]
        d = params[P_MASS] * params[P_GNORM] * G_F(q) * xv
        s += d
        if scatter:
            drho[j] += d
    drho[i] += s


@_par
def divergence_half(pos, vel, cell_start, dims, per, box, groups, params, nl, cnt, drho):
    """Continuity d rho/dt over the half lists (the caller integrates it with the velocities
    of the new step, which keeps the density-velocity pair symplectic)."""
    nx = dims[0]
    ny = dims[1]
    per_slab = nx * ny if DIM == 3 else nx
    nthreads = groups.shape[1] - 1
    drho[:] = 0.0
    for phase in range(2):
        for g in nb.prange(nthreads):
            for k in range(groups[phase, g], groups[phase, g + 1]):
                c0 = (phase + 2 * k) * per_slab
                for i in range(cell_start[c0], cell_start[c0 + per_slab]):
                    _divergence_i(pos, vel, i, cnt, nl, box, params, drho, True)


@_par
def divergence_full(pos, vel, cell_start, dims, per, box, groups, params, nl, cnt, drho):
    nthreads = groups.size - 1
    for g in nb.prange(nthreads):
        for i in range(cell_start[groups[g]], cell_start[groups[g + 1]]):
            drho[i] = 0.0
            _divergence_i(pos, vel, i, cnt, nl, box, params, drho, False)
