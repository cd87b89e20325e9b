"""granpde: density waves in the gravity flow of fine grains through vertical pipes."""

from ._version import __version__
from .case import Case, CaseError, load_case

__all__ = ["Case", "CaseError", "__version__", "load_case", "simulate"]


def simulate(case, **kwargs):
    """Run a case and return its output as an :class:`xarray.Dataset` (see :func:`granpde.run.simulate`)."""
    from .run import simulate as _simulate  # lazily: "import granpde" stays light (no numba, py-pde)

    return _simulate(case, **kwargs)
