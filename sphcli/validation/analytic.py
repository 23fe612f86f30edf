"""Reference solutions the validation suite and the tests compare with.

Analytic solutions from sphcli/data/reference/analytic.md (series solutions of start-up
Poiseuille and Couette flow, Morris, Fox & Zhu 1997; the 2D Taylor-Green vortex; the
hydrostatic tank of Adami, Hu & Adams 2012), and the dam-break experiment of Martin, J. C.
& Moyce, W. J. (1952), "An experimental study of the collapse of liquid columns on a rigid
horizontal plane", Phil. Trans. R. Soc. A 244, 312-324, doi:10.1098/rsta.1952.0006,
Tables 2 and 6 (n^2 = 2). Both ship inside the package, in sphcli/data/reference/ (its
README.md gives the sources).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sphcli import data
from sphcli.analysis import read_csv_columns
from sphcli.model import DEFAULT_G

G = DEFAULT_G  # gravity of the shipped dam breaks: sphcli's default (m/s^2)

# --- dam break: Martin & Moyce (1952) --------------------------------------------------------
FRONT_CSV = "martin_moyce_1952_n2_2_front.csv"
HEIGHT_CSV = "martin_moyce_1952_n2_2_height.csv"
MARTIN_MOYCE = ("Martin & Moyce (1952), Phil. Trans. R. Soc. A 244, 312-324, "
                "Tables 2 and 6 (n^2 = 2)")


def reference_dir() -> Path:
    """The reference data shipped in the package (sphcli/data/reference/)."""
    return data.reference_dir()


def _table(name: str, columns: tuple[str, str], folder: Path | None):
    """The two named columns of a reference CSV; a missing file raises MissingDataError
    (a FileNotFoundError): the validation never quietly goes without its reference."""
    path = (folder / name) if folder is not None else data.reference_file(name)
    if not path.is_file():
        raise data.MissingDataError(f"{path}: reference data not found")
    c = read_csv_columns(path)
    return c[columns[0]], c[columns[1]]


def martin_moyce_front(folder: Path | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(T, Z) of the surge front, T = t sqrt(2 g / a), Z = x_front / a."""
    return _table(FRONT_CSV, ("T", "Z"), folder)


def martin_moyce_height(folder: Path | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(tau, H) of the residual column, tau = t sqrt(g / a), H = eta / (2 a)."""
    return _table(HEIGHT_CSV, ("tau", "H"), folder)


def front_time(t, a: float = 1.0, g: float = G):
    """Martin & Moyce's time of the front table: T = t sqrt(2 g / a) (n = sqrt 2)."""
    return np.asarray(t) * math.sqrt(2.0 * g / a)


def height_time(t, a: float = 1.0, g: float = G):
    """Martin & Moyce's time of the height table: tau = t sqrt(g / a) (no factor n)."""
    return np.asarray(t) * math.sqrt(g / a)


def ritter_front(T):
    """Shallow-water (Ritter) bound on the front, Z < 1 + 2 T: a front ahead of it is
    unphysical."""
    return 1.0 + 2.0 * np.asarray(T)


# --- start-up channel flows (Morris, Fox & Zhu 1997) -----------------------------------------
CHANNEL_L, CHANNEL_NU = 1.0e-3, 1.0e-6  # plate gap and viscosity of the shipped cases
POISEUILLE_F = 1.0e-4  # body force (m/s^2)
COUETTE_V0 = 1.25e-5  # speed of the upper plate (m/s)


def poiseuille(y, t, F=POISEUILLE_F, L=CHANNEL_L, nu=CHANNEL_NU, terms=200):
    """Body-force-driven plane Poiseuille flow from rest, plates at y = 0 and y = L."""
    y = np.asarray(y, dtype=np.float64)
    u = F / (2 * nu) * y * (L - y)
    for n in range(terms):
        k = 2 * n + 1
        u = u - (4 * F * L * L / (nu * math.pi**3 * k**3) * np.sin(k * math.pi * y / L)
                 * math.exp(-k * k * math.pi**2 * nu * t / L**2))
    return u


def poiseuille_umax(F=POISEUILLE_F, L=CHANNEL_L, nu=CHANNEL_NU) -> float:
    """Steady centre-line speed F L^2 / (8 nu)."""
    return F * L * L / (8 * nu)


def couette(y, t, V0=COUETTE_V0, L=CHANNEL_L, nu=CHANNEL_NU, terms=200):
    """Start-up Couette flow: lower plate at rest, upper plate (y = L) at V0 from t = 0."""
    y = np.asarray(y, dtype=np.float64)
    u = V0 * y / L
    for n in range(1, terms):
        u = u + (2 * V0 / (n * math.pi) * (-1) ** n * np.sin(n * math.pi * y / L)
                 * math.exp(-nu * n * n * math.pi**2 * t / L**2))
    return u


# --- Taylor-Green vortex (periodic unit square) ----------------------------------------------
def taylor_green_amplitude(t, nu: float, U: float = 1.0):
    """max |v| = U e^{bt}, b = -8 pi^2 nu."""
    return U * np.exp(-8.0 * math.pi**2 * nu * np.asarray(t))


def taylor_green_decay_rate(nu: float) -> float:
    """KE(t) / KE(0) = exp(-16 pi^2 nu t): the decay rate 16 pi^2 nu."""
    return 16.0 * math.pi**2 * nu


def taylor_green_velocity(x, y, t: float, nu: float, U: float = 1.0) -> np.ndarray:
    """(u, v) at the points, shape (N, 2)."""
    b = taylor_green_amplitude(t, nu, U)
    u = -b * np.cos(2 * np.pi * x) * np.sin(2 * np.pi * y)
    v = b * np.sin(2 * np.pi * x) * np.cos(2 * np.pi * y)
    return np.column_stack([u, v])


# --- hydrostatic tank ------------------------------------------------------------------------
def hydrostatic_pressure(y, depth: float, rho0: float, g: float):
    """p(y) = rho0 g (depth - y)."""
    return rho0 * g * (depth - np.asarray(y))
