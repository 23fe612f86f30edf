"""The mesh inside test against trimesh's (docs/geometry.md quotes the figures): 1e5
random points around an icosphere of 1280 triangles. trimesh is no dependency of sphcli:
run this in an environment that has trimesh and rtree (its `contains` needs rtree).

    python postprocess/geometry_trimesh_compare.py   # in a venv with trimesh, rtree, sphcli
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from sphcli.geometry.mesh import load_mesh, winding_number


def main() -> None:
    m = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    m.apply_translation([1.0, 1.0, 1.0])
    path = Path(tempfile.mkdtemp()) / "ico.stl"
    m.export(path)
    x = np.random.default_rng(0).uniform(0.4, 1.6, size=(100_000, 3))
    t = time.perf_counter()
    theirs = m.contains(x)
    t_theirs = time.perf_counter() - t
    ours_mesh = load_mesh(path)
    winding_number(ours_mesh, x[:5].T)  # compiled first
    t = time.perf_counter()
    w = winding_number(ours_mesh, x.T)
    t_ours = time.perf_counter() - t
    differ = np.nonzero((w > 0.5) != theirs)[0]
    print(f"trimesh {trimesh.__version__} contains: {t_theirs:.2f} s; sphcli winding number: "
          f"{t_ours:.2f} s; inside {int(theirs.sum())} / {int((w > 0.5).sum())}; they differ "
          f"at {differ.size} points: winding numbers {np.round(w[differ], 6).tolist()}, "
          f"distance from the centre {np.round(np.linalg.norm(x[differ] - 1.0, axis=1), 5)}")


if __name__ == "__main__":
    main()
