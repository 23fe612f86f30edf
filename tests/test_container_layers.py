"""Walls of boundary particles for the [container] box (container.boundary_layers, slip).

The container's layers are the same particles a [[bodies]] box container with as many
boundary_layers places on a domain grown to hold them: the two spellings of one tank must
give the same particles and, run for a few steps, the same state. The neighbour grid grows
by the layers (they lie outside the domain); the refusals name the key.
"""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from sphcli.case import load_case_text
from sphcli.case.load import CaseError
from sphcli.io import read_vtkhdf
from sphcli.model import derive
from sphcli.state import BOUNDARY, initial_particles
from timeouts import scaled

DX = 0.05
LAYERS = 3

BASE = """
[domain]
dimension = 2
lower = [{lo}, {lo}]
upper = [{hx}, {hy}]

[particles]
dx = 0.05
h_over_dx = 3.0
density = "continuity"

[density_diffusion]
enabled = true

[forces]
gravity = [0.0, -9.81]

[time]
end = 1.0
max_steps = 40

[output]
every = 1.0
formats = ["vtkhdf"]

[[blocks]]
lower = [0.0, 0.0]
upper = [0.6, 0.3]
velocity = [0.3, 0.0]
"""

CONTAINER = BASE.format(lo=0.0, hx=1.0, hy=0.5) + f"""
[container]
boundary_layers = {LAYERS}
slip = "free"
"""

PAD = LAYERS * DX
BODY = BASE.format(lo=-PAD, hx=1.0 + PAD, hy=0.5 + PAD) + f"""
[container]
enabled = false

[[bodies]]
name = "tank"
shape = "box"
lower = [0.0, 0.0]
upper = [1.0, 0.5]
boundary_layers = {LAYERS}
slip = "free"
"""


def _sorted_boundary(case):
    pos, _, kind = initial_particles(case)
    b = pos[:, kind == BOUNDARY]
    return b[:, np.lexsort(b[::-1])], int((kind != BOUNDARY).sum())


def test_container_layers_are_a_body_containers_layers():
    a, fluid_a = _sorted_boundary(load_case_text(CONTAINER))
    b, fluid_b = _sorted_boundary(load_case_text(BODY))
    assert fluid_a == fluid_b == 12 * 6
    assert a.shape == b.shape and np.allclose(a, b, atol=1e-12)
    # Outside the box, within LAYERS spacings of it, and lining all four walls.
    out = (a[0] < 0) | (a[0] > 1.0) | (a[1] < 0) | (a[1] > 0.5)
    assert out.all()
    assert a.min() > -PAD and a[0].max() < 1.0 + PAD and a[1].max() < 0.5 + PAD
    floor = (a[1] < 0) & (a[0] > 0) & (a[0] < 1.0)
    assert floor.sum() == LAYERS * 20  # 20 sites along the floor, LAYERS deep


def test_the_grid_grows_by_the_layers():
    grid = derive(load_case_text(CONTAINER)).grid
    assert np.allclose(grid.lower[:2], [-PAD, -PAD])
    assert np.allclose(grid.lower[:2] + grid.length[:2], [1.0 + PAD, 0.5 + PAD])
    plain = derive(load_case_text(BASE.format(lo=0.0, hx=1.0, hy=0.5))).grid
    assert np.allclose(plain.lower[:2], [0.0, 0.0])


def _run(tmp_path, name, text):
    case = tmp_path / f"{name}.toml"
    case.write_text(text)
    out = tmp_path / name
    proc = subprocess.run([sys.executable, "-m", "sphcli", "run", str(case), "-o", str(out),
                           "--threads", "1", "-q"], capture_output=True, text=True,
                          timeout=scaled(300))
    assert proc.returncode == 0, proc.stderr
    run = read_vtkhdf(out / "particles.vtkhdf")
    pts, fields = run.frame(run.n_frames - 1)
    fluid = fields["kind"] == 0  # frames are in particle-id order, the fluid's ids first
    return pts[fluid], fields["velocity"][fluid]


def test_a_run_with_container_layers_is_the_body_tanks_run(tmp_path):
    """40 steps of a sloshing block: the same fluid state either way (up to round-off:
    the particles are summed in another cell order when the domain differs)."""
    xa, va = _run(tmp_path, "container", CONTAINER)
    xb, vb = _run(tmp_path, "body", BODY)
    assert np.abs(xa - xb).max() < 1e-9 * DX
    assert np.abs(va - vb).max() < 1e-9
    assert np.abs(va).max() > 0.1  # it moved: the comparison is not of two frames at rest


@pytest.mark.parametrize("extra, key, words", [
    ('[container]\nslip = "free"\n', "container.slip",
     "free slip is a condition of the boundary particles"),
    ("[container]\nenabled = false\nboundary_layers = 2\n", "container.boundary_layers",
     "the container is off"),
    ("[container]\nboundary_layers = 9\n", "container.boundary_layers", "0 <= value <= 8"),
])
def test_refusals_name_the_key(extra, key, words):
    with pytest.raises(CaseError) as e:
        load_case_text(BASE.format(lo=0.0, hx=1.0, hy=0.5) + extra)
    assert e.value.key == key and words in str(e.value)


def test_periodic_axes_refuse_container_layers():
    text = BASE.format(lo=0.0, hx=1.0, hy=0.5).replace(
        "upper = [1.0, 0.5]", "upper = [1.0, 0.5]\nperiodic = [true, false]")
    with pytest.raises(CaseError) as e:
        load_case_text(text + "[container]\nboundary_layers = 2\n")
    assert e.value.key == "container.boundary_layers"
    assert "a periodic axis has none" in str(e.value)
