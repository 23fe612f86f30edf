"""The shared part of the compiled passes: the bindings of a model combination, the jit
decorators and the geometry helpers every term uses (see sphcli/physics/terms/__init__.py).

The block between the ``bindings`` markers names the chosen kernel functions, dimension and
switches as module globals. numba freezes globals at compile time, so a switch that is off
is dead code and the pair loops carry no branch on model names. ``sphcli.compile`` replaces
the block with a combination's own; imported as it is, it is the default combination in 2D.
"""
import numba as nb
import numpy as np

# The whole layout: callers of a generated module read mod.PassParams, mod.AUX_* and the like
# from it (each term imports the names it uses itself).
from sphcli.physics.layout import *  # noqa: F403
# All three: the generated bindings below set GRADIENT to one of them.
from sphcli.physics.pressure import CANONICAL, DIFFERENCE, SYMMETRIC  # noqa: F401
# Likewise DIFFUSION (density diffusion in continuity's d rho/dt).
from sphcli.physics.diffusion import FOURTAKAS, MOLTENI, NO_DIFFUSION  # noqa: F401

# --- bindings ---
# (The default combination's; the terms import these, hence F401 here.)
from sphcli.kernels import wendland_c2_f as W_F, wendland_c2_dfq as G_F  # noqa: E402, F401
from sphcli.physics.eos import tait7 as EOS, tait7_inv as EOS_INV, tait7_inv_odd as EOS_ODD  # noqa: E402, F401, E501
DIM = 2
GRADIENT = SYMMETRIC
MONAGHAN = True
LAMINAR = False
PSE = False
NEAR = False
BUOYANCY = False
CONTINUITY = False
DIFFUSION = NO_DIFFUSION
PX = False
PY = False
PZ = False
# --- end bindings ---

# error_model="numpy": numba's default Python error model guards every division with a
# ZeroDivisionError branch, which stops LLVM from vectorising pair loops (measured 1.6x on
# a force loop). Pair loops are written branch-free (selects) for the same reason.
_inline = nb.njit(cache=True, inline="always", fastmath=True, error_model="numpy")
_par = nb.njit(cache=True, parallel=True, fastmath=True, error_model="numpy")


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
