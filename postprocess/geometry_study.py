"""Fluid regions (sphcli.geometry): the filled volume (particles x dx^dim) against the exact
volume of each shape at 20, 30 and 50 particles across (the default fill = "volume"), its
largest error over every resolution from 20 to 60 across with fill = "volume" and with
fill = "corner" (the lattice of the bounding box's corner, every shape's before the fit),
and the speed of the inside tests on 1e5 random points (docs/geometry.md quotes its
output).

    python postprocess/geometry_study.py          # writes nothing; prints three tables
"""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import meshio
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from sphcli.case.schema import Block, Region  # noqa: E402
from sphcli.geometry import block_sites, solid_of  # noqa: E402
from sphcli.geometry.mesh import winding_number  # noqa: E402
from test_shapes import L_POLYGON, icosphere, prism  # noqa: E402 - the tests' meshes


def fraction(region: Region, dim: int, dx: float, fill: str = "volume") -> tuple[int, float]:
    fields = {k: getattr(region, k) for k in Region.__dataclass_fields__}
    n = block_sites(Block(**fields, fill=fill), dim, dx).shape[1]
    return n, n * dx ** dim / solid_of(region, dim).volume - 1.0


def main() -> None:
    tmp = Path(tempfile.mkdtemp())
    pts, tri = icosphere(0.5, (1.0, 1.0, 1.0), levels=3)
    meshio.write(str(tmp / "ball.stl"), meshio.Mesh(pts, [("triangle", tri)]))
    lp, lt = prism(L_POLYGON * 0.5, 0.5, fan_from=3)
    meshio.write(str(tmp / "l.stl"), meshio.Mesh(lp, [("triangle", lt)]))
    shapes = [
        ("circle r = 0.5", Region(shape="circle", centre=(0.7, 0.9), radius=0.5), 2, 1.0),
        ("polygon (L, area 0.75)", Region(shape="polygon", vertices=tuple(
            map(tuple, L_POLYGON * 0.5 + 0.013))), 2, 1.0),
        ("sphere r = 0.5", Region(shape="sphere", centre=(1.0, 1.0, 1.0), radius=0.5), 3, 1.0),
        ("cylinder r = 0.5, L = 1, along z", Region(shape="cylinder", axis=(
            (0.31, 0.27, 0.1), (0.31, 0.27, 1.1)), radius=0.5), 3, 1.0),
        ("cylinder r = 0.5, L = 1.2, oblique", Region(shape="cylinder", axis=(
            (0.1, 0.2, 0.3), (0.9, 0.7, 1.1)), radius=0.5), 3, 1.0),
        ("mesh: icosphere r = 0.5, 1280 triangles", Region(shape="mesh",
                                                           file=str(tmp / "ball.stl")), 3, 1.0),
        ("mesh: L prism, 20 triangles", Region(shape="mesh", file=str(tmp / "l.stl")), 3, 1.0),
    ]
    print("| region | exact volume | 20 across | 30 across | 50 across |")
    print("|---|---|---|---|---|")
    for name, region, dim, across in shapes:
        cells = []
        for n_across in (20, 30, 50):
            dx = across / n_across
            t = time.perf_counter()
            n, rel = fraction(region, dim, dx)
            cells.append(f"{rel * 100:+.2f} % ({n} particles, {time.perf_counter() - t:.2f} s)")
        print(f"| {name} | {solid_of(region, 3 if dim == 3 else 2).volume:.6g} | "
              + " | ".join(cells) + " |")
    print("\n| region | fill | largest error, 20 to 60 across (each integer) | mean absolute "
          "error | time for the 41 fillings |")
    print("|---|---|---|---|---|")
    for name, region, dim, across in shapes:
        for fill in ("volume", "corner"):
            t = time.perf_counter()
            errs = [fraction(region, dim, across / n, fill)[1] for n in range(20, 61)]
            dt = time.perf_counter() - t
            k = int(np.argmax(np.abs(errs)))
            print(f"| {name} | {fill} | {errs[k] * 100:+.2f} % (at {20 + k} across) | "
                  f"{np.mean(np.abs(errs)) * 100:.2f} % | {dt:.2f} s |")
    rng = np.random.default_rng(0)
    x3 = rng.uniform(0.4, 1.6, size=(3, 100_000))
    x2 = rng.uniform(-0.1, 0.6, size=(2, 100_000))
    poly = solid_of(shapes[1][1], 2)
    ball = solid_of(shapes[5][1], 3)
    poly.inside(x2[:, :10])
    winding_number(ball.mesh, x3[:, :10])  # compiled (or loaded from the cache) first
    print("\n| inside test, 1e5 random points | time |")
    print("|---|---|")
    t = time.perf_counter()
    inside = poly.inside(x2)
    print(f"| polygon, 6 vertices (crossing number) | {time.perf_counter() - t:.4f} s |")
    t = time.perf_counter()
    w = winding_number(ball.mesh, x3)
    dt = time.perf_counter() - t
    exact = np.linalg.norm(x3 - 1.0, axis=0) < 0.5
    print(f"| mesh, 1280 triangles (winding number) | {dt:.3f} s "
          f"({1e5 * 1280 / dt / 1e6:.0f} M point-triangle pairs/s); disagrees with the "
          f"sphere at {np.sum((w > 0.5) != exact)} points (those between the sphere and its "
          f"inscribed mesh) |")
    big, big_tri = icosphere(0.5, (1.0, 1.0, 1.0), levels=5)
    meshio.write(str(tmp / "big.stl"), meshio.Mesh(big, [("triangle", big_tri)]))
    region = Region(shape="mesh", file=str(tmp / "big.stl"))
    solid_of(region, 3)
    for fill in ("volume", "corner"):
        t = time.perf_counter()
        n, rel = fraction(region, 3, 0.01, fill)
        print(f"| filling a mesh of {big_tri.shape[0]} triangles at 100 across (10^6 sites in "
              f"its bounding box), fill = {fill} | {time.perf_counter() - t:.2f} s: {n} "
              f"particles, {rel * 100:+.3f} % |")
    sphere = Region(shape="sphere", centre=(1.0, 1.0, 1.0), radius=0.5)
    for fill in ("volume", "corner"):
        t = time.perf_counter()
        n, rel = fraction(sphere, 3, 0.005, fill)
        print(f"| filling a sphere at 200 across (8 10^6 sites in its bounding box), fill = "
              f"{fill} | {time.perf_counter() - t:.2f} s: {n} particles, {rel * 100:+.3f} % |")
    del inside


if __name__ == "__main__":
    main()
