"""The PDE: a py-pde ``PDEBase`` whose right-hand side is compiled from the terms.

The compiled kernels come from :mod:`granpde.kernels` (generated from the
enabled terms of :mod:`granpde.closures`, cached on disk).
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import re
import sys
from pathlib import Path

import numpy as np
import pde
from pde.pdes.base import PDEBase

from . import boundary, closures, kernels, stencils
from .closures import I_V
from .parameters import CaseError

__all__ = ["GranularFlowPDE", "kernel_module"]

_HERE = Path(__file__).parent


# ------------------------------------------- the kernel module's name remembered across processes
class _NoKey(Exception):
    """A family value without a canonical description: no memo key."""


def _describe(value, modules: set):
    """A canonical, process-independent description of a family's value (for :func:`_memo_key`).  A
    function is its module and qualified name (the module added to ``modules``); a dataclass its class
    and fields; lists and tuples their items; anything else raises :class:`_NoKey`."""
    if value is None or type(value) in (bool, int, float, str):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return tuple(_describe(v, modules) for v in value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return (type(value).__module__, type(value).__qualname__,
                tuple((f.name, _describe(getattr(value, f.name), modules)) for f in dataclasses.fields(value)))
    func = getattr(value, "py_func", value)
    if inspect.isfunction(func) and "<" not in func.__qualname__:  # not a lambda nor a function in a function
        modules.add(func.__module__)
        return ("function", func.__module__, func.__qualname__)
    raise _NoKey(repr(value))


#: the memo's own format (a change here that changes what a key means: another number)
_MEMO_FORMAT = "1"


def _memo_key(family: closures.Family, scheme: str, boundary: str, parallel: bool) -> str | None:
    """The key under which :func:`kernel_module` remembers the name of a family's kernel module, so that a
    later process loads it without generating its source again (~50 ms of every ``granpde run``: the AST
    passes of :func:`granpde.kernels._rhs_source`).

    A hash of everything the source depends on: the family described by :func:`_describe` (fields,
    terms, functions by module and name, switches), the scheme, the boundary and ``parallel``; the text
    of every module of the ``granpde`` package directory (the generator, the physics whose function
    sources it inlines, the constants their globals name: more than the source reads) and of the kernel
    templates; the Python version (``ast.unparse``).  None (no memo: the source is generated) when the
    family refers to anything else: a function outside the package's top-level modules, a lambda or a
    local function, an object without a canonical description.
    """
    modules: set = set()
    try:
        desc = _describe(family, modules)
    except _NoKey:
        return None
    if any(not m.startswith("granpde.") or m.count(".") != 1 or not (_HERE / f"{m.split('.')[1]}.py").exists()
           for m in modules):
        return None
    h = hashlib.sha1(repr((_MEMO_FORMAT, sys.version, desc, scheme, boundary, bool(parallel))).encode())
    try:
        # the package's modules: not an editor's hidden files (a lock file ``.#closures.py`` is a dangling link)
        for path in sorted(p for p in _HERE.glob("*.py") if not p.name.startswith(".") and p.is_file()):
            h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
        for name in kernels.KERNEL_TEMPLATES:
            h.update(kernels.template(name).encode())
    except OSError:  # no key, no memo: the source is generated as before
        return None
    return h.hexdigest()[:24]


def _memo_path(key: str) -> Path:
    return kernels.cache_dir() / f"granpde_rhs_memo_{key}.txt"


def _remembered(key: str | None):
    """``(name, source)`` of the kernel module remembered under ``key``, or None.  The module's file must
    still be the source its name is the hash of (as :func:`granpde.kernels.compile_kernels` names it)."""
    if key is None:
        return None
    try:
        name = _memo_path(key).read_text().strip()
        if not re.fullmatch(r"granpde_rhs_[0-9a-f]{16}", name):
            return None
        src = (kernels.cache_dir() / f"{name}.py").read_text()
    except OSError:
        return None
    if name != f"granpde_rhs_{hashlib.sha1((src + kernels._source_hash()).encode()).hexdigest()[:16]}":
        return None
    return name, src


def kernel_module(family: closures.Family, scheme: str, boundary: str = "periodic", parallel: bool = False):
    """:func:`granpde.kernels.compile_kernels`, with the module's name remembered under :func:`_memo_key`
    (a file in the kernel cache directory): a process that finds it loads the module without generating
    its source again.  The same module either way."""
    memo = _memo_key(family, scheme, boundary, parallel)
    found = _remembered(memo)
    if found is not None:
        return kernels.load_generated(*found)
    module = kernels.compile_kernels(family, scheme, boundary, parallel=parallel)
    if memo is not None:
        try:
            kernels.write_atomic(_memo_path(memo), module.__name__ + "\n")
        except OSError:  # a cache that can be read but not written: the memo only saves time
            pass
    return module


class GranularFlowPDE(PDEBase):
    """Air pressure and grain momentum in a vertical tube, periodic in z.

    The equations are the terms of the case's closure family
    (:mod:`granpde.closures` states them); this class assembles their sum on
    a periodic :class:`pde.CartesianGrid` and hands it to py-pde.

    Parameters
    ----------
    case : granpde.Case
        The scene.

    Notes
    -----
    State: a :class:`pde.FieldCollection` of scalar fields ``p`` (P/P_0 - 1),
    ``v`` (m/s) [, ``c``].  ``rhs(u)`` returns du/dt with shape
    ``(n_fields, N)``.  Spatial scheme from ``numerics.scheme``
    (:mod:`granpde.stencils`).
    """

    check_implementation = False  # the numpy and numba paths are the same kernel

    def __init__(self, case):
        super().__init__()
        self.case = case
        self.family = closures.family(case)
        self.scheme = case.numerics.scheme
        self.boundary = case.domain.boundary
        self.dz = case.dz
        n = case.domain.points
        #: cells, and columns of the state (the open tube adds its boundary-flux integrals)
        self.n_cells = n
        self.n_state = n + (boundary.N_EXTRA if self.boundary == "open" else 0)
        if self.boundary == "open":
            # the extra columns ride on the grid as two points past z = L; only the cells are output
            self.grid = pde.CartesianGrid([(0.0, case.length + boundary.N_EXTRA * self.dz)], [self.n_state], periodic=False)
        else:
            self.grid = pde.CartesianGrid([(0.0, case.length)], [n], periodic=True)
        #: cell centres, m
        self.z = self.grid.axes_coords[0][:n]
        self.mult = stencils.decay_multiplier(case.physics.plug_length_a, n, self.dz)
        self.kernels = kernel_module(self.family, self.scheme, self.boundary)
        self.rhs_kernel = self.kernels.rhs
        self.prm = closures.constants(case)
        if self.boundary == "open":
            self.prm = np.concatenate([self.prm, boundary.constants(case)])
        if case.forcing.mode == "balanced":
            u0 = self.uniform_state()
            f = self.rhs_kernel(u0, self.prm, self.mult, self.dz)[I_V]
            # open: the middle cell, away from the boundary layers
            self.prm[closures.K_FORCE] = -(f.mean() if self.boundary == "periodic" else f[n // 2])

    # ------------------------------------------------------------- states
    @property
    def fields(self) -> tuple[str, ...]:
        return self.family.fields

    def uniform_state(self) -> np.ndarray:
        """Basic state on the grid, shape (n_fields, n_state) (open: flux integrals and clock 0)."""
        base = self.family.basic_state(self.case)
        u = np.zeros((base.size, self.n_state))
        u[:, : self.n_cells] = base[:, None]
        return u

    def cells(self, u: np.ndarray) -> np.ndarray:
        """The cells of a state (n_fields, n_state): (n_fields, N)."""
        return u[:, : self.n_cells]

    def boundary_record(self, u: np.ndarray) -> dict:
        """The open tube's :data:`granpde.io.BOUNDARY_VARIABLES` at state ``u`` (n_fields, n_state)."""
        n = self.n_cells
        f = self.rhs(u)
        area = np.pi * self.case.D**2 / 4.0
        rho = self.case.physics.grain_density
        P, V, C = closures.I_P, closures.I_V, closures.I_C
        return {
            "air_in": float(u[P, n]), "air_out": float(u[P, n + 1]),
            "grain_in": float(u[C, n]), "grain_out": float(u[C, n + 1]),
            "inlet_clock": float(u[V, n]),
            "grain_flux_in": rho * area * float(f[C, n]), "grain_flux_out": rho * area * float(f[C, n + 1]),
            "air_flux_in": area * float(f[P, n]), "air_flux_out": area * float(f[P, n + 1]),
            "P_outlet": self.case.P0 * (1.0 + float(boundary.outlet_pressure(np.ascontiguousarray(u), n, self.prm, self.dz))),
        }

    @staticmethod
    def with_boundary_columns(cells: np.ndarray, record: dict) -> np.ndarray:
        """A state (n_fields, N + 2) from the cells and a boundary record (for resume)."""
        P, V, C = closures.I_P, closures.I_V, closures.I_C
        nf, n = cells.shape
        u = np.zeros((nf, n + boundary.N_EXTRA))
        u[:, :n] = cells
        u[P, n], u[P, n + 1] = record["air_in"], record["air_out"]
        u[C, n], u[C, n + 1] = record["grain_in"], record["grain_out"]
        u[V, n] = record["inlet_clock"]
        return u

    def basic_state_scale(self) -> np.ndarray:
        """Scale of each field for relative amplitudes: 1 for p, v_0, c_0."""
        scale = {"p": 1.0, "v": self.case.v0, "c": self.case.physics.compactness}
        return np.array([scale[f] for f in self.fields])

    def initial_data(self) -> np.ndarray:
        """Basic state plus the case's modes and noise, shape (n_fields, N)."""
        case = self.case
        u = self.uniform_state()
        z = self.grid.axes_coords[0]
        scale = self.basic_state_scale()
        for mode in case.initial.modes:
            row = self.fields.index(mode["field"]) if mode["field"] in self.fields else None
            if row is None:
                raise CaseError(f"initial.modes: field {mode['field']!r} is not a field of closure.model = {case.closure.model!r}")
            k = 2.0 * np.pi * mode["n"] / case.length
            u[row] += mode["amplitude"] * scale[row] * np.cos(k * z + mode["phase"])
        amp = case.initial.noise_amplitude
        if amp > 0:
            rng = np.random.default_rng(case.initial.noise_seed)
            n = self.n_cells
            u[:, :n] += amp * scale[:, None] * rng.standard_normal((u.shape[0], n))
        return u

    def state_from_data(self, data: np.ndarray) -> pde.FieldCollection:
        fields = [pde.ScalarField(self.grid, data[i], label=name) for i, name in enumerate(self.fields)]
        return pde.FieldCollection(fields)

    def initial_state(self) -> pde.FieldCollection:
        return self.state_from_data(self.initial_data())

    # ------------------------------------------------------- right-hand side
    def rhs(self, data: np.ndarray) -> np.ndarray:
        """du/dt of a state array of shape (n_fields, N)."""
        return self.rhs_kernel(np.ascontiguousarray(data, dtype=float), self.prm, self.mult, self.dz)

    def evolution_rate(self, state, t: float = 0):
        result = state.copy()
        result.data[:] = self.rhs(state.data)
        return result

    def make_evolution_rate(self, state, backend):
        kernel, prm, mult, dz = self.rhs_kernel, self.prm.copy(), self.mult.copy(), self.dz

        def pde_rhs(state_data, t=0.0):
            return kernel(state_data, prm, mult, dz)

        return pde_rhs
