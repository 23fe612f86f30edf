"""Free-surface reconstruction of a run's frames (`sphcli surface`, `output.surface`)."""
from .reconstruct import (
    DEFAULT_CUBE,
    DEFAULT_ISO,
    DEFAULT_SMOOTHING,
    SurfaceMesh,
    SurfaceParams,
    SurfaceParamsError,
    reconstruct,
)
from .run import SURFACE_FORMATS, SurfaceError, SurfaceResult, params_for, surface_run

__all__ = ["DEFAULT_CUBE", "DEFAULT_ISO", "DEFAULT_SMOOTHING", "SURFACE_FORMATS", "SurfaceError",
           "SurfaceMesh", "SurfaceParams", "SurfaceParamsError", "SurfaceResult", "params_for",
           "reconstruct", "surface_run"]
