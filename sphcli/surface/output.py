"""`output.surface = true`: the run reconstructs each frame's surface as it writes the frame,
appending it to RUN_DIR/surface.vtkhdf (sphcli.surface.writer.SurfaceVTKHDF)."""
from __future__ import annotations

from pathlib import Path

from sphcli.simulation import Output

from .reconstruct import SurfaceParams
from .run import frame_surface
from .writer import SurfaceVTKHDF


class SurfaceOutput(Output):
    """One surface mesh per frame, from the fluid particles of the state being written."""

    def __init__(self, run_dir: Path, model, attrs: dict[str, str], threads: int,
                 resume_frames: int | None = None):
        self.params = SurfaceParams(dim=model.dim, dx=model.dx, H=model.H, rho0=model.rho0,
                                    threads=threads)
        if model.dim == 2:  # fail before the run starts, not at its first frame
            from .colour2d import require_pyvista

            try:
                require_pyvista()
            except ImportError as e:  # a ValueError: `sphcli run` exits 2 with the line
                raise ValueError(f"output.surface = true: {e}") from None
        self.writer = SurfaceVTKHDF(run_dir, model.dim, attrs, resume_frames)

    def on_frame(self, sim):
        s = sim.solver
        mesh = frame_surface(s.pos.T, s.kind, self.params)
        self.writer.write(s.t, s.steps, mesh)
