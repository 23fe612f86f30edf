"""sphcli: weakly compressible SPH for liquids, from the command line."""

__version__ = "0.1.0"

# Before any jitted module is imported: numba's cache=True decorators raise at import time
# when they find no writable cache folder (an unwritable HOME); point them at a temporary
# one instead (sphcli.cachedirs).
from sphcli import cachedirs as _cachedirs  # noqa: E402

_cachedirs.configure_numba()
