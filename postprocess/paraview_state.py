#!/usr/bin/env pvpython
"""Open a sphcli run in ParaView: particles, free surface and bodies, sensibly coloured.

    pvpython postprocess/paraview_state.py RUN_DIR                  # writes RUN_DIR/sphcli.pvsm
    pvpython --force-offscreen-rendering postprocess/paraview_state.py RUN_DIR --png view.png
    paraview --state=RUN_DIR/sphcli.pvsm                            # then open it in the GUI

(or, in ParaView's GUI: View > Python Shell > Run Script, with RUN_DIR set below.)

What it loads, each when the run directory has it:

- the particles: particles.vtkhdf (ParaView >= 5.12), else particles.pvd (VTU frames, any
  ParaView; `sphcli export RUN_DIR` writes RUN_DIR/export/particles.pvd), the fluid alone
  (a Threshold on kind = 0) as points coloured by speed, the boundary particles (kind 1) as
  small grey points;
- the free surface: surface.vtkhdf (from `sphcli surface RUN_DIR` or output.surface), else
  surface.pvd (`sphcli surface RUN_DIR --format vtu`), as a light blue see-through surface
  (2D: a line);
- the bodies: bodies/<body>.pvd, each a grey see-through surface with its edges;
- the static geometry of the blocks: geometry/block_N.vtu, as an outline.

ParaView 5.11 and older cannot read VTKHDF PolyData; the script then falls back to the .pvd
files (and says so). Only paraview.simple is used.
"""
from __future__ import annotations

import argparse
import os
import sys


def first_file(run_dir, names):
    for name in names:
        path = os.path.join(run_dir, name)
        if os.path.isfile(path):
            return path
    return None


def can_read_vtkhdf(simple) -> bool:
    """ParaView 5.12 (VTK 9.3) and newer read VTKHDF PolyData."""
    major, minor = simple.GetParaViewVersion().major, simple.GetParaViewVersion().minor
    return (major, minor) >= (5, 12)


def open_reader(simple, run_dir, stem, vtkhdf_ok):
    """The reader of RUN_DIR/<stem>.vtkhdf if this ParaView reads it, else of <stem>.pvd
    (RUN_DIR's or RUN_DIR/export's)."""
    names = ([f"{stem}.vtkhdf"] if vtkhdf_ok else []) + [f"{stem}.pvd",
                                                         os.path.join("export", f"{stem}.pvd")]
    path = first_file(run_dir, names)
    if path is None:
        if not vtkhdf_ok and os.path.isfile(os.path.join(run_dir, f"{stem}.vtkhdf")):
            print(f"paraview_state: {stem}.vtkhdf needs ParaView >= 5.12; for this one write "
                  f"VTU: sphcli {'export' if stem == 'particles' else 'surface --format vtu'} "
                  f"{run_dir}", file=sys.stderr)
        return None, None
    reader = simple.OpenDataFile(path)
    simple.RenameSource(os.path.basename(path), reader)
    return reader, path


def show_particles(simple, view, reader, dim):
    reader.UpdatePipelineInformation()
    fluid = simple.Threshold(registrationName="fluid (kind 0)", Input=reader)
    _threshold(fluid, "kind", 0.0, 0.0)
    d = simple.Show(fluid, view)
    d.SetRepresentationType("Points")
    d.PointSize = 3.0 if dim == 3 else 2.0
    d.RenderPointsAsSpheres = dim == 3
    simple.ColorBy(d, ("POINTS", "velocity", "Magnitude"))
    lut = simple.GetColorTransferFunction("velocity")
    lut.ApplyPreset("Viridis (matplotlib)", True)
    d.SetScalarBarVisibility(view, True)
    walls = simple.Threshold(registrationName="boundary (kind 1)", Input=reader)
    _threshold(walls, "kind", 1.0, 1.0)
    w = simple.Show(walls, view)
    w.SetRepresentationType("Points")
    w.PointSize = 1.0
    _solid(w, [0.55, 0.55, 0.55])
    simple.Hide(reader, view)
    return fluid


def _threshold(f, array, lo, hi):
    f.Scalars = ["POINTS", array]
    if hasattr(f, "LowerThreshold"):  # ParaView 5.10+
        f.LowerThreshold, f.UpperThreshold = lo, hi
        if hasattr(f, "ThresholdMethod"):
            f.ThresholdMethod = "Between"
    else:  # older: ThresholdRange
        f.ThresholdRange = [lo, hi]


def _solid(display, rgb):
    """One colour, no colouring array (ColorBy(d, None) fails in ParaView 5.11)."""
    display.ColorArrayName = ["POINTS", ""]
    display.AmbientColor = display.DiffuseColor = rgb


def show_surface(simple, view, reader, dim):
    d = simple.Show(reader, view)
    _solid(d, [0.23, 0.48, 0.84])
    if dim == 3:
        d.SetRepresentationType("Surface")
        d.Opacity = 0.6
        d.Specular = 0.4
    else:
        d.SetRepresentationType("Wireframe")
        d.LineWidth = 2.0


def show_bodies(simple, view, run_dir):
    folder = os.path.join(run_dir, "bodies")
    if not os.path.isdir(folder):
        return []
    shown = []
    for name in sorted(os.listdir(folder)):
        if name.endswith(".pvd"):
            r = simple.OpenDataFile(os.path.join(folder, name))
            simple.RenameSource(f"body {name[:-4]}", r)
            d = simple.Show(r, view)
            d.SetRepresentationType("Surface With Edges")
            _solid(d, [0.6, 0.6, 0.6])
            d.Opacity = 0.35
            shown.append(name[:-4])
    return shown


def show_geometry(simple, view, run_dir):
    folder = os.path.join(run_dir, "geometry")
    if not os.path.isdir(folder):
        return
    for name in sorted(os.listdir(folder)):
        if name.endswith(".vtu"):
            r = simple.OpenDataFile(os.path.join(folder, name))
            simple.RenameSource(f"geometry {name[:-4]}", r)
            d = simple.Show(r, view)
            d.SetRepresentationType("Outline")
            _solid(d, [0.3, 0.3, 0.3])


def run_dimension(run_dir) -> int:
    import json

    try:
        with open(os.path.join(run_dir, "run.json"), encoding="utf-8") as f:
            return int(json.load(f).get("dimension") or 3)
    except (OSError, ValueError):
        return 3


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Load a sphcli run (particles, free surface, "
                                             "bodies) into ParaView and save the state.")
    ap.add_argument("run", metavar="RUN_DIR")
    ap.add_argument("--state", help="state file to write (default RUN_DIR/sphcli.pvsm)")
    ap.add_argument("--png", help="also render the last frame to this PNG")
    ap.add_argument("--size", default="1280x720", help="--png size WIDTHxHEIGHT")
    args = ap.parse_args(argv)
    run_dir = os.path.abspath(args.run)
    if not os.path.isdir(run_dir):
        print(f"paraview_state: {run_dir}: no such run directory", file=sys.stderr)
        return 2

    import paraview.simple as simple

    vtkhdf_ok = can_read_vtkhdf(simple)
    dim = run_dimension(run_dir)
    view = simple.GetActiveViewOrCreate("RenderView")
    view.Background = [1.0, 1.0, 1.0]
    if hasattr(view, "UseColorPaletteForBackground"):
        view.UseColorPaletteForBackground = 0
    loaded = []
    particles, path = open_reader(simple, run_dir, "particles", vtkhdf_ok)
    if particles is not None:
        fluid = show_particles(simple, view, particles, dim)
        fluid.UpdatePipeline()
        loaded.append(f"{path} ({fluid.GetDataInformation().GetNumberOfPoints()} fluid "
                      f"particles in the first frame)")
    surface, path = open_reader(simple, run_dir, "surface", vtkhdf_ok)
    if surface is not None:
        show_surface(simple, view, surface, dim)
        surface.UpdatePipeline()
        info = surface.GetDataInformation()
        loaded.append(f"{path} ({info.GetNumberOfCells()} cells in the first frame)")
    loaded += [f"body {b}" for b in show_bodies(simple, view, run_dir)]
    show_geometry(simple, view, run_dir)
    if not loaded:
        print(f"paraview_state: {run_dir}: no particles, surface or bodies to load",
              file=sys.stderr)
        return 2
    if dim == 2:
        view.InteractionMode = "2D"
        view.CameraPosition = [0.0, 0.0, 10.0]
        view.CameraViewUp = [0.0, 1.0, 0.0]
    else:
        view.CameraPosition = [0.35, -1.0, 0.45]
        view.CameraViewUp = [0.0, 0.0, 1.0]
    view.CameraFocalPoint = [0.0, 0.0, 0.0]
    scene = simple.GetAnimationScene()
    scene.UpdateAnimationUsingDataTimeSteps()
    scene.AnimationTime = scene.EndTime  # the last frame: the fluid spread out
    simple.ResetCamera(view)
    if particles is not None:  # one speed range: the last frame's (the first is at rest)
        fluid_display = simple.GetDisplayProperties(fluid, view)
        fluid_display.RescaleTransferFunctionToDataRange(False, True)
    state = args.state or os.path.join(run_dir, "sphcli.pvsm")
    simple.SaveState(state)
    print(f"loaded {', '.join(loaded)} -> {state}")
    if args.png:
        w, h = (int(v) for v in args.size.lower().split("x"))
        simple.SaveScreenshot(args.png, view, ImageResolution=[w, h])
        print(args.png)
    return 0


if __name__ == "__main__":
    rc = main()
    sys.stdout.flush()
    sys.stderr.flush()
    # ParaView 5.11's pvpython can crash while tearing its render window down after the work
    # is done (seen under xvfb-run); the exit status is the script's.
    os._exit(rc)
