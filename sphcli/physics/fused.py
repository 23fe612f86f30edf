"""The default model combination's compiled passes (2D, Wendland C2, Tait; the bindings
of sphcli/physics/terms/base.py, ``sphcli.compile.DEFAULT``), and the layout of the arrays
they share.

The passes live in a module generated from sphcli/physics/terms/ (see sphcli.compile);
this module loads it on first use of a pass (``fused.forces_half``), so importing it for
the layout (``fused.PassParams``, ``fused.AUX_P``) compiles and writes nothing.
"""
from sphcli.physics.layout import *  # noqa: F403  (the layout constants, re-exported)


def __getattr__(name: str):
    # Called only for names not defined here: the generated module's functions.
    from sphcli import compile as compiler

    try:
        return getattr(compiler.load(compiler.DEFAULT), name)
    except AttributeError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
