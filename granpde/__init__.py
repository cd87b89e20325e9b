"""granpde: density waves in the gravity flow of fine grains through vertical pipes."""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("granpde")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0+unknown"

from .case import Case, CaseError, load_case  # noqa: E402

__all__ = ["Case", "CaseError", "load_case", "simulate", "__version__"]


def simulate(case, **kwargs):
    """Run a case and return its output as an :class:`xarray.Dataset` (see :func:`granpde.run.simulate`)."""
    from .run import simulate as _simulate

    return _simulate(case, **kwargs)
