"""The collision response of spec section 7 against one body, as a numba pass.

A body's world planes are rows (n_1 .. n_d, d), inward normals (inside the polytope:
n . x >= d). A container keeps the fluid inside, an obstacle outside. Relative normal
speeds are taken against the body's velocity at the contact point, V + omega x (x - X).
"""
from __future__ import annotations

import numba as nb
import numpy as np

_CHUNK = 512  # particles per piece of collide_body's sums


@nb.njit(cache=True, inline="always", error_model="numpy")
def _signed(pos, i, planes, p, dim):
    s = -planes[p, dim]
    for k in range(dim):
        s += planes[p, k] * pos[k, i]
    return s


@nb.njit(cache=True, error_model="numpy")
def _extreme_plane(pos, i, planes, dim, container):
    """Container: the face particle i is farthest behind (s < 0), or -1 if inside.
    Obstacle: the face it is least deep behind when inside every face (s > 0 for all),
    or -1 if outside."""
    if container:
        worst = -1
        smin = 0.0
        for p in range(planes.shape[0]):
            s = _signed(pos, i, planes, p, dim)
            if s < smin:
                smin = s
                worst = p
        return worst, smin
    best = -1
    smin = np.inf
    for p in range(planes.shape[0]):
        s = _signed(pos, i, planes, p, dim)
        if s <= 0.0:
            return -1, 0.0
        if s < smin:
            smin = s
            best = p
    return best, smin


@nb.njit(cache=True, parallel=True, error_model="numpy")
def collide_body(pos, vel, kind, planes, container, elasticity, X, V, omega):
    """Move fluid particles found on the wrong side of the body's faces onto the face and,
    if approaching it (v_n = (v - v_body(x)) . n < 0, n towards the fluid), set
    v <- v - (1 + e) v_n n, which turns v_n into -e v_n. Containers: up to 3 rounds,
    deepest face first (a corner puts a particle behind several faces). Obstacles: out
    through the nearest face. Boundary particles (kind != 0) are skipped.
    Returns (penetrations: how many particles are still on the wrong side, the particles'
    velocity change summed (the impulse per particle mass; the body receives the
    opposite), and its moment sum (x - X) x dv about X, a 3-vector)."""
    dim = pos.shape[0]
    n = pos.shape[1]
    # The sums in fixed pieces of particles, added up in order: bit-identical whatever the
    # threads and threading layer (a prange reduction depends on both).
    pieces = (n + _CHUNK - 1) // _CHUNK
    part = np.zeros((pieces, 7))
    for c in nb.prange(pieces):
        bad = 0
        jx = 0.0
        jy = 0.0
        jz = 0.0
        lx = 0.0
        ly = 0.0
        lz = 0.0
        for i in range(c * _CHUNK, min(n, (c + 1) * _CHUNK)):
            if kind[i] != 0:
                continue
            # the common case first, written out here: on the right side of every face
            # (container: no face has s < 0; obstacle: some face has s <= 0)
            smin = np.inf
            for q in range(planes.shape[0]):
                sq = -planes[q, dim]
                for k in range(dim):
                    sq += planes[q, k] * pos[k, i]
                smin = min(smin, sq)
            if (smin >= 0.0) if container else (smin <= 0.0):
                continue
            bad, jx, jy, jz, lx, ly, lz = _collide_one(
                pos, vel, i, planes, container, elasticity, X, V, omega, dim,
                bad, jx, jy, jz, lx, ly, lz)
        part[c, 0] = bad
        part[c, 1] = jx
        part[c, 2] = jy
        part[c, 3] = jz
        part[c, 4] = lx
        part[c, 5] = ly
        part[c, 6] = lz
    tot = np.zeros(7)
    for c in range(pieces):
        for k in range(7):
            tot[k] += part[c, k]
    return int(tot[0]), tot[1:4].copy(), tot[4:7].copy()


# Neither inlined: numba's IR inlining of these loops into collide_body's parallel loop
# took most of a cold start (collide_body compiled in 26 s inlined, 7 s not); they run only
# for the few particles collide_body's own check finds behind a face.
@nb.njit(cache=True, error_model="numpy")
def _collide_one(pos, vel, i, planes, container, elasticity, X, V, omega, dim,
                 bad, jx, jy, jz, lx, ly, lz):
    """collide_body for particle i; returns the sums with its share added."""
    p, s = _extreme_plane(pos, i, planes, dim, container)
    rounds = 0
    while p >= 0 and rounds < 3:
        sign = 1.0 if container else -1.0  # the normal pointing into the fluid
        for k in range(dim):
            pos[k, i] -= s * planes[p, k]
        # body velocity at the contact point
        rx = pos[0, i] - X[0]
        ry = pos[1, i] - X[1]
        rz = pos[2, i] - X[2] if dim == 3 else 0.0
        vb0 = V[0] + omega[1] * rz - omega[2] * ry
        vb1 = V[1] + omega[2] * rx - omega[0] * rz
        vb2 = (V[2] + omega[0] * ry - omega[1] * rx) if dim == 3 else 0.0
        vn = sign * ((vel[0, i] - vb0) * planes[p, 0] + (vel[1, i] - vb1) * planes[p, 1])
        if dim == 3:
            vn += sign * (vel[2, i] - vb2) * planes[p, 2]
        if vn < 0.0:
            f = -(1.0 + elasticity) * vn * sign
            for k in range(dim):
                vel[k, i] += f * planes[p, k]
            dx_ = f * planes[p, 0]
            dy_ = f * planes[p, 1]
            dz_ = f * planes[p, 2] if dim == 3 else 0.0
            jx += dx_
            jy += dy_
            jz += dz_
            lx += ry * dz_ - rz * dy_
            ly += rz * dx_ - rx * dz_
            lz += rx * dy_ - ry * dx_
        rounds += 1
        if not container:
            break
        p, s = _extreme_plane(pos, i, planes, dim, container)
    if rounds > 0:
        p, s = _extreme_plane(pos, i, planes, dim, container)
        # A particle moved onto a face may read as 1 ulp across it: not a penetration.
        if p >= 0 and abs(s) > 1e-12 * (1.0 + abs(planes[p, dim])):
            bad += 1
    return bad, jx, jy, jz, lx, ly, lz


@nb.njit(cache=True, parallel=True, error_model="numpy")
def depth_into_solid(pos, planes, container):
    """How deep each point lies in the body's solid part (> 0 inside the solid; < 0 in
    the fluid part, by the distance to the nearest face for an obstacle and a lower bound
    of it for a container): the container's solid is outside its faces."""
    dim = pos.shape[0]
    n = pos.shape[1]
    out = np.empty(n)
    for i in nb.prange(n):
        if container:
            d = -np.inf
            for p in range(planes.shape[0]):
                d = max(d, -_signed(pos, i, planes, p, dim))
        else:
            d = np.inf
            for p in range(planes.shape[0]):
                d = min(d, _signed(pos, i, planes, p, dim))
        out[i] = d
    return out


@nb.njit(cache=True, parallel=True, error_model="numpy")
def place_attached(pos, vel, ids, body_of, ref, Xs, Rs, Vs, omegas):
    """Boundary particles that belong to a body: x = X + R r, v = V + omega x (x - X), r
    their reference offset from the body's pivot (ref and body_of indexed by particle id)."""
    dim = pos.shape[0]
    for i in nb.prange(pos.shape[1]):
        b = body_of[ids[i]]
        if b < 0:
            continue
        r = ref[:, ids[i]]
        rot = np.zeros(3)
        for k in range(dim):
            s = Xs[b, k]
            for m in range(dim):
                s += Rs[b, k, m] * r[m]
            pos[k, i] = s
            rot[k] = s - Xs[b, k]
        w = omegas[b]
        vel[0, i] = Vs[b, 0] + w[1] * rot[2] - w[2] * rot[1]
        vel[1, i] = Vs[b, 1] + w[2] * rot[0] - w[0] * rot[2]
        if dim == 3:
            vel[2, i] = Vs[b, 2] + w[0] * rot[1] - w[1] * rot[0]


@nb.njit(cache=True, parallel=True, error_model="numpy")
def place_normals(out, ids, body_of, nref, Rs):
    """The wall normals of free-slip boundary particles in the world frame, in slot order:
    R n_ref (nref and body_of indexed by particle id; a zero n_ref, no free slip, stays
    zero, and so does every particle of no body)."""
    dim = out.shape[0]
    for i in nb.prange(out.shape[1]):
        k = ids[i]
        b = body_of[k]
        for a in range(dim):
            s = 0.0
            if b >= 0:
                for c in range(dim):
                    s += Rs[b, a, c] * nref[c, k]
            out[a, i] = s


@nb.njit(cache=True, error_model="numpy")
def attached_loads(pos, acc, ids, body_of, Xs, g, m, force, torque):
    """force[b] += m (a_i - g), torque[b] += (x_i - X_b) x m (a_i - g) over body b's
    boundary particles (serial: a handful of bodies, one pass)."""
    dim = pos.shape[0]
    for i in range(pos.shape[1]):
        b = body_of[ids[i]]
        if b < 0:
            continue
        fx = m * (acc[0, i] - g[0])
        fy = m * (acc[1, i] - g[1])
        fz = m * (acc[2, i] - g[2]) if dim == 3 else 0.0
        rx = pos[0, i] - Xs[b, 0]
        ry = pos[1, i] - Xs[b, 1]
        rz = pos[2, i] - Xs[b, 2] if dim == 3 else 0.0
        force[b, 0] += fx
        force[b, 1] += fy
        if dim == 3:
            force[b, 2] += fz
        torque[b, 0] += ry * fz - rz * fy
        torque[b, 1] += rz * fx - rx * fz
        torque[b, 2] += rx * fy - ry * fx
