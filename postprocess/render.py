#!/usr/bin/env python3
"""Render the frames of a sphcli run off-screen with pyvista: a PNG per frame, and an
animated GIF and/or MP4.

    python postprocess/render.py RUN_DIR -o frames/ --field velocity --fluid-only --gif
    python postprocess/render.py RUN_DIR -o frames/ --field pressure --mp4 --size 1280x720
    python postprocess/render.py RUN_DIR -o frames/ --surface --gif        # the free surface
    python postprocess/render.py RUN_DIR -o frames/ --surface --particles  # both

--surface draws the run's free surface (RUN_DIR/surface.vtkhdf, from `sphcli surface RUN_DIR`
or output.surface = true) instead of the particles: in 3D a shaded mesh, in 2D its curve;
--particles keeps the particles as well (then coloured by --field, the surface see-through
in 3D).

Particles are drawn as points the size of their spacing dx (in 3D as sprites shaded as
spheres, 1.2 dx across, so that round sprites leave no gaps), coloured by the field
(velocity: the speed |v|; kind: 0 fluid, 1 boundary) with one colour range for the whole
run (from the lowest frame's 0.5th to the highest frame's 99.5th percentile of the field,
or --clim), inside the outline of the domain. 2D runs are seen from the front with a
parallel projection; 3D runs in perspective from the front, the right and above. The
camera is fixed over the run.

Writes DIR/frame_NNNN.png, DIR/FIELD.gif (--gif, with Pillow) and DIR/FIELD.mp4 (--mp4,
H.264 through the ffmpeg binary of the imageio-ffmpeg package).

No display is needed: VTK renders through EGL (or OSMesa) when there is no X server, which
needs Mesa's EGL on the machine (Debian: libegl1 libegl-mesa0 libgl1-mesa-dri; see
docs/postprocessing.md).
With no rendering backend at all VTK crashes the process, so this script first renders a
tiny scene in a child process and stops with a message if that fails (--check-backend does
only that).
"""
from __future__ import annotations

import argparse
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

from _runio import Run, RunError, field_values, parse_vector, run_main

FIELDS = {  # --field -> colour-bar title
    "pressure": "pressure [Pa]",
    "velocity": "speed [m/s]",
    "density": "density [kg/m^3]",
    "kind": "kind",  # annotated fluid (0) and boundary (1)
}
SPRITE_DX = {2: 1.0, 3: 1.2}  # particle size in spacings dx: 2D squares tile at 1 dx; 3D
# sprites are shaded as spheres, and round ones of one dx leave gaps between them
RIGHT_MARGIN = 0.16  # share of the window width kept for the colour bar
CLIP_PERCENT = 0.5  # of each frame's values left out at either end of the colour range
TOP_MARGIN = 0.08  # share of the domain's height added above it for the time label (2D)
SURFACE_COLOUR = "#3a7bd5"  # the free surface: water blue

_PROBE = """
import numpy as np, pyvista as pv
pl = pv.Plotter(off_screen=True, window_size=(64, 48))
pl.add_points(np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 0.0]]), color="red", point_size=20)
img = pl.screenshot(return_img=True)
assert img.shape[:2] == (48, 64) and img.std() > 0, "blank image"
print(pl.render_window.GetClassName())
pl.close()
"""


def headless_env() -> dict:
    """The environment for rendering: without an X display, go straight to EGL (VTK would
    try X first and log a warning)."""
    env = dict(os.environ)
    if not env.get("DISPLAY") and not env.get("WAYLAND_DISPLAY"):
        env.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    return env


def check_backend(timeout: float = 120.0) -> tuple[bool, str]:
    """Render a tiny scene in a child process: (works, render window class or the reason)."""
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True,
                              timeout=timeout, env=headless_env())
    except subprocess.TimeoutExpired:
        return False, f"the rendering probe hung for {timeout:g} s"
    if proc.returncode == 0:
        return True, proc.stdout.strip().splitlines()[-1]
    tail = re.sub(r"\x1b\[[0-9;]*m", "", (proc.stderr.strip().splitlines() or [""])[-1])
    return False, (f"off-screen rendering failed (exit {proc.returncode}"
                   f"{', a crash: no OpenGL backend' if proc.returncode < 0 else ''}): {tail} "
                   f"-- install EGL/Mesa (Debian: apt-get install libegl1 libegl-mesa0 "
                   f"libgl1-mesa-dri)")


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise RunError(f"--size {text!r}: expected WIDTHxHEIGHT, e.g. 960x540") from None
    if w < 16 or h < 16:
        raise RunError(f"--size {text!r}: at least 16x16")
    return w, h


def frame_list(text: str | None, n: int) -> list[int]:
    """'START:STOP[:STEP]' (Python slice, frame indices) -> indices; all frames if None."""
    if not text:
        return list(range(n))
    try:
        parts = [int(p) if p else None for p in text.split(":")]
        idx = list(range(n))[slice(*parts)] if len(parts) > 1 else [list(range(n))[parts[0]]]
    except (ValueError, IndexError, TypeError):
        raise RunError(f"--frames {text!r}: expected START:STOP[:STEP] or one index "
                       f"(the run has {n} frames)") from None
    if not idx:
        raise RunError(f"--frames {text!r} selects no frame (the run has {n} frames)")
    return idx


def colour_range(run: Run, frames: list[int], field: str, fluid_only: bool) -> tuple[float, float]:
    """One range for all frames: from the lowest frame's CLIP_PERCENT percentile to the
    highest frame's 100 - CLIP_PERCENT percentile (a few pressure spikes would otherwise
    leave every other particle the colour of zero); kind is always 0 .. 1."""
    if field == "kind":
        return 0.0, 1.0
    lo, hi = np.inf, -np.inf
    for k in frames:
        fr = run.frame(k)
        v = field_values(fr.fluid() if fluid_only else fr, field)
        if v.size:
            a, b = np.percentile(v, [CLIP_PERCENT, 100.0 - CLIP_PERCENT])
            lo, hi = min(lo, float(a)), max(hi, float(b))
    if not np.isfinite(lo):
        lo, hi = 0.0, 1.0
    if hi <= lo:
        hi = lo + (abs(lo) * 1e-6 or 1.0)
    return lo, hi


class Renderer:
    """One off-screen pyvista plotter with a camera fixed to the domain of the run."""

    def __init__(self, run: Run, size: tuple[int, int], clim, field: str, cmap: str,
                 point_size: float | None, surface=None, particles: bool = True):
        import pyvista as pv

        self.pv = pv
        self.run, self.field, self.clim, self.cmap = run, field, clim, cmap
        self.surface = surface  # sphcli.surface.writer.SurfaceFile, or None
        self.particles = particles
        self.size = size
        self.pl = pv.Plotter(off_screen=True, window_size=list(size))
        self.pl.set_background("white")
        lo, hi = run.bounds()
        self.pl.add_mesh(pv.Box(bounds=(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2])),
                         style="wireframe", color="grey", line_width=1)
        w, h = size
        if run.dim == 2:
            self._camera_2d(lo, hi, w, h)
            px_per_m = h / (2.0 * self.pl.camera.parallel_scale)
        else:
            self._camera_3d(lo, hi)
            cam = self.pl.camera
            dist = np.linalg.norm(np.subtract(cam.position, cam.focal_point))
            px_per_m = h / (2.0 * dist * np.tan(np.radians(cam.view_angle) / 2.0))
        # Under a surface the particles are drawn half as large: the surface lies about dx/2
        # outside the outer particles' centres, and full-size sprites would poke through it.
        across = SPRITE_DX[run.dim] * (0.5 if surface is not None and run.dim == 3 else 1.0)
        self.point_size = point_size or max(2.0, math.ceil(across * run.dx * px_per_m))
        # Bodies (containers, obstacles) of the run: their surface per frame, bodies/*.pvd.
        from sphcli.io import read_pvd

        self.bodies = {f.stem: [path for _, path in read_pvd(f)]
                       for f in sorted((run.path / "bodies").glob("*.pvd"))}

    def _camera_2d(self, lo, hi, w, h):
        """Front view, parallel projection, the domain left of the colour bar."""
        cam = self.pl.camera
        span = hi - lo
        aspect = (1.0 - RIGHT_MARGIN) * w / h
        scale = 0.5 * max(span[1] * (1.0 + TOP_MARGIN), span[0] / aspect) * 1.04
        centre = 0.5 * (lo + hi)
        centre[1] += 0.5 * TOP_MARGIN * span[1]  # room for the time label above the domain
        view_w = 2.0 * scale * w / h
        # The domain's centre sits at the middle of the part of the window left of the bar.
        centre[0] += view_w * (0.5 - 0.5 * (1.0 - RIGHT_MARGIN))
        cam.parallel_projection = True
        cam.focal_point = tuple(centre)
        cam.position = (centre[0], centre[1], centre[2] + 10.0 * max(span))
        cam.up = (0.0, 1.0, 0.0)
        cam.parallel_scale = scale
        cam.clipping_range = (1e-3, 100.0 * max(span))

    def _camera_3d(self, lo, hi):
        """From the front (the side along the second horizontal axis), a little from the
        right and above, the vertical axis up."""
        up = self.run.up
        a, b = [ax for ax in range(3) if ax != up]
        direction = np.zeros(3)
        direction[a], direction[b], direction[up] = 0.35, -1.0, 0.45
        centre = 0.5 * (lo + hi)
        cam = self.pl.camera
        cam.focal_point = tuple(centre)
        cam.position = tuple(centre + direction * 4.0 * np.max(hi - lo))
        cam.up = tuple(np.eye(3)[up])
        self.pl.reset_camera(bounds=(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]))

    def _draw_surface(self, t: float) -> None:
        k = self.surface.index_at(t, 1e-9 * max(1.0, abs(t)))
        if k is None:
            raise RunError(f"{self.surface.path}: no surface at t = {t:g} s (reconstruct "
                           f"that frame: sphcli surface {self.run.path})")
        mesh = self.surface.mesh(k)
        self.pl.remove_actor("surface")
        if not len(mesh.cells):
            return
        kind = 3 if mesh.dim == 3 else 2
        cells = np.column_stack([np.full(len(mesh.cells), kind), mesh.cells]).ravel()
        if mesh.dim == 3:
            poly = self.pv.PolyData(mesh.points, faces=cells).compute_normals(
                auto_orient_normals=False, split_vertices=False)
            self.pl.add_mesh(poly, color=SURFACE_COLOUR, smooth_shading=True, specular=0.4,
                             opacity=0.45 if self.particles else 1.0, name="surface")
        else:
            pts = mesh.points.copy()
            lo, hi = self.run.bounds()
            pts[:, 2] = 1e-3 * float(np.max(hi - lo))  # in front of the particles (z = 0)
            poly = self.pv.PolyData(pts, lines=cells)
            self.pl.add_mesh(poly, color="black" if self.particles else SURFACE_COLOUR,
                             line_width=2, name="surface")

    def render(self, k: int, fluid_only: bool) -> np.ndarray:
        fr = self.run.frame(k)
        if self.surface is not None:
            self._draw_surface(fr.time)
        if self.particles:
            self._draw_particles(fr, fluid_only)
        self._draw_bodies(k)
        self.pl.add_text(f"{self.run.name}   t = {fr.time:.3f} s", position="upper_left",
                         font_size=10, color="black", name="time")
        return self.pl.screenshot(return_img=True)

    def _draw_particles(self, fr, fluid_only: bool) -> None:
        if fluid_only:
            fr = fr.fluid()
        cloud = self.pv.PolyData(fr.points)
        cloud[self.field] = field_values(fr, self.field)
        kw = {}
        if self.field == "kind":
            kw = dict(n_colors=2, annotations={0.0: "fluid", 1.0: "boundary"})
        self.pl.add_mesh(cloud, scalars=self.field, clim=self.clim, cmap=self.cmap,
                         render_points_as_spheres=self.run.dim == 3,
                         point_size=self.point_size,
                         name="particles", show_scalar_bar=False, **kw)
        if not getattr(self, "_bar", False):
            bar = self.pl.add_scalar_bar(title=FIELDS[self.field], vertical=True,
                                         color="black", position_x=1.0 - RIGHT_MARGIN + 0.04,
                                         position_y=0.08, width=0.05, height=0.78,
                                         title_font_size=14, label_font_size=12, fmt="%.3g",
                                         n_labels=0 if self.field == "kind" else 5)
            bar.SetVerticalTitleSeparation(12)
            self._bar = True

    def _draw_bodies(self, k: int) -> None:
        for name, files in self.bodies.items():
            if k < len(files):
                surface = self.pv.read(files[k])
                if self.run.dim == 2:
                    self.pl.add_mesh(surface.extract_all_edges(), color="black", line_width=2,
                                     name=f"body_{name}")
                else:
                    self.pl.add_mesh(surface, color="grey", opacity=0.2, show_edges=True,
                                     edge_color="black", name=f"body_{name}")

    def close(self):
        self.pl.close()


def write_gif(path: Path, pngs: list[Path], fps: float) -> None:
    from PIL import Image

    def frames():
        for p in pngs[1:]:
            with Image.open(p) as im:
                yield im.convert("RGB").quantize(colors=128)

    with Image.open(pngs[0]) as first:
        first.convert("RGB").quantize(colors=128).save(
            path, save_all=True, append_images=list(frames()), duration=int(1000 / fps),
            loop=0, optimize=True)


def write_mp4(path: Path, pngs: list[Path], fps: float) -> None:
    import imageio_ffmpeg
    from PIL import Image

    with Image.open(pngs[0]) as im:
        w, h = im.size
    w2, h2 = w - w % 2, h - h % 2  # H.264 in yuv420p needs even sizes
    writer = imageio_ffmpeg.write_frames(str(path), (w2, h2), fps=fps, codec="libx264",
                                         pix_fmt_out="yuv420p", macro_block_size=1,
                                         quality=7)
    writer.send(None)
    for p in pngs:
        with Image.open(p) as im:
            writer.send(np.ascontiguousarray(np.asarray(im.convert("RGB"))[:h2, :w2]))
    writer.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description="Render each frame of a sphcli run off-screen (pyvista, no display) to "
                    "PNG, coloured by a field with one colour range over the run; optionally "
                    "an animated GIF and an MP4.")
    ap.add_argument("run", metavar="RUN_DIR", nargs="?", help="sphcli run directory")
    ap.add_argument("-o", "--out", metavar="DIR", help="output folder (created)")
    ap.add_argument("--field", choices=list(FIELDS), default="velocity",
                    help="colour by this field (velocity: the speed); default velocity")
    ap.add_argument("--fluid-only", action="store_true", help="leave out boundary particles")
    ap.add_argument("--gif", action="store_true",
                    help="also write DIR/FIELD.gif (DIR/surface.gif with --surface alone)")
    ap.add_argument("--mp4", action="store_true",
                    help="also write DIR/FIELD.mp4 (needs the imageio-ffmpeg package)")
    ap.add_argument("--size", default="960x540", help="image size WIDTHxHEIGHT (default 960x540)")
    ap.add_argument("--frames", metavar="START:STOP[:STEP]",
                    help="frame indices to render, as a Python slice (default all)")
    ap.add_argument("--clim", metavar="LO,HI",
                    help="colour range (default: the field's 0.5th to 99.5th percentile, "
                         "widened over the frames)")
    ap.add_argument("--cmap", default="viridis", help="matplotlib colour map (default viridis)")
    ap.add_argument("--point-size", type=float,
                    help="particle size in pixels (default: dx at the view's scale, 1.2 dx in 3D)")
    ap.add_argument("--fps", type=float, default=10.0, help="animation frame rate (default 10)")
    ap.add_argument("--surface", action="store_true",
                    help="draw the free surface (RUN_DIR/surface.vtkhdf: run `sphcli surface "
                         "RUN_DIR` first) instead of the particles")
    ap.add_argument("--particles", action="store_true",
                    help="with --surface, draw the particles too")
    ap.add_argument("--check-backend", action="store_true",
                    help="only check that off-screen rendering works here, and say how")
    args = ap.parse_args(argv)

    if args.check_backend:
        ok, how = check_backend()
        print(how if ok else f"render: {how}", file=sys.stdout if ok else sys.stderr)
        return 0 if ok else 1
    if not args.run or not args.out:
        raise RunError("RUN_DIR and -o DIR are required (or --check-backend)")
    if args.fps <= 0:
        raise RunError("--fps must be positive")
    if args.mp4:
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise RunError("--mp4 needs the imageio-ffmpeg package (pip install "
                           "imageio-ffmpeg, or the 'post' extra of sphcli)") from None
    if args.particles and not args.surface:
        raise RunError("--particles goes with --surface (particles are drawn by default)")
    size = parse_size(args.size)
    run = Run(args.run)
    surface = None
    if args.surface:
        from sphcli.surface.writer import VTKHDF_NAME, SurfaceFile

        path = run.path / VTKHDF_NAME
        if not path.is_file():
            raise RunError(f"{path}: no surface file (reconstruct it first: sphcli surface "
                           f"{run.path})")
        surface = SurfaceFile(path)
    show_particles = surface is None or args.particles
    frames = frame_list(args.frames, run.n_frames)
    if args.clim:
        clim = tuple(parse_vector(args.clim, 2, "--clim"))
    elif not show_particles:  # the surface alone has one colour
        clim = (0.0, 1.0)
    else:
        clim = colour_range(run, frames, args.field, args.fluid_only)
    ok, how = check_backend()
    if not ok:
        print(f"render: {how}", file=sys.stderr)
        return 1
    os.environ.update(headless_env())

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from PIL import Image

    r = Renderer(run, size, clim, args.field, args.cmap, args.point_size, surface,
                 show_particles)
    pngs = []
    try:
        for k in frames:
            path = out / f"frame_{k:04d}.png"
            Image.fromarray(r.render(k, args.fluid_only)).save(path, optimize=True)
            pngs.append(path)
    finally:
        r.close()
    shown = (f"colour range {clim[0]:.4g} .. {clim[1]:.4g}" if show_particles
             else "the free surface")
    print(f"{len(pngs)} frames -> {out}/frame_NNNN.png ({shown}, {how})")
    stem = "surface" if not show_particles else args.field
    if args.gif:
        write_gif(out / f"{stem}.gif", pngs, args.fps)
        print(out / f"{stem}.gif")
    if args.mp4:
        write_mp4(out / f"{stem}.mp4", pngs, args.fps)
        print(out / f"{stem}.mp4")
    return 0


if __name__ == "__main__":
    sys.exit(run_main("render", main))
