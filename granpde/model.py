"""The PDE: a py-pde ``PDEBase`` whose right-hand side is compiled from the terms.

The right-hand side is generated as Python source listing exactly the terms
the case switches on (a switched-off term is absent from the compiled code),
written to an on-disk module named by the hash of its text and of the physics
and stencil sources, and compiled by numba with ``cache=True``: a second run of
the same scene loads machine code from disk instead of compiling it.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
from pathlib import Path

import numpy as np
import pde
from pde.pdes.base import PDEBase

from . import closures, stencils
from .closures import V

__all__ = ["GranularFlowPDE", "cache_dir"]

_HERE = Path(__file__).parent


def cache_dir() -> Path:
    """Where generated kernels live (``$GRANPDE_CACHE_DIR`` or ``~/.cache/granpde``)."""
    root = os.environ.get("GRANPDE_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "granpde"
    )
    path = Path(root)
    path.mkdir(parents=True, exist_ok=True)
    return path


def _rhs_source(family: closures.Family, scheme: str) -> str:
    """Source of ``rhs(state, prm, mult, dz)`` for the family's enabled terms."""
    nf = len(family.fields)
    needs = sorted({need for term in family.terms for need in term.needs})
    lines = [
        "import numpy as np",
        "from numba import njit",
        "from granpde import closures as _c, stencils as _s",
        "",
        "",
        "@njit(cache=True)",
        "def rhs_local(u, prm, mult, dz):",
        '    """du/dt without the forcing (the forcing may couple the whole domain)."""',
        f"    n = u.shape[1]",
        f"    out = np.zeros(({nf}, n))",
    ]
    for arr in ("d1", "du", "d2"):
        if any(a == arr for a, _ in needs):
            lines.append(f"    {arr} = np.zeros(({nf}, n))")
        else:
            lines.append(f"    {arr} = out  # unused by the enabled terms")
    if scheme == "spectral":
        # one forward transform per field read, one inverse per distinct
        # derivative (spectrally the advective and centred d1 coincide)
        for row in sorted({row for _, row in needs}):
            lines.append(f"    uh{row} = np.fft.rfft(u[{row}])")
    done = {}
    for arr, row in needs:
        if scheme == "spectral":
            kind = "d2" if arr == "d2" else "d1"
            if (kind, row) in done:
                lines.append(f"    {arr}[{row}] = {done[kind, row]}[{row}]")
                continue
            done[kind, row] = arr
            op = "_s.spectral_d2_hat" if kind == "d2" else "_s.spectral_d1_hat"
            lines.append(f"    {arr}[{row}] = {op}(uh{row}, n, dz)")
        elif arr == "d1" or (arr == "du" and scheme == "centred"):
            lines.append(f"    {arr}[{row}] = _s.d1_centred(u[{row}], dz)")
        elif arr == "du":
            lines.append(f"    {arr}[{row}] = _s.d1_{scheme}(u[{row}], u[{V}], dz)")
        else:
            lines.append(f"    {arr}[{row}] = _s.d2_centred(u[{row}], dz)")
    for term in family.terms:
        expr = f"_c.{term.kernel.__name__}(u, d1, du, d2, prm)"
        if term.filtered:
            expr = f"_s.apply_multiplier({expr}, mult)"
        if term.weight is not None:
            expr = f"_c.{term.weight.__name__}(u, prm) * {expr}"
        lines.append(f"    out[{term.field}] += {expr}  # {term.name}")
    if family.flux_terms:
        lines.extend(_flux_source(family))
    lines.append("    return out")
    force = f"    _c.{family.forcing.__name__}(u, out, prm)" if family.forcing is not None else "    pass"
    lines += ["", "", "@njit(cache=True)", "def rhs(u, prm, mult, dz):", "    out = rhs_local(u, prm, mult, dz)",
              force, "    return out",
              "", "", "@njit(cache=True)", "def rhs_split(u, prm, mult, dz):",
              '    """(du/dt, rhs_local): both, for solvers that also need the unforced tendency."""',
              "    local = rhs_local(u, prm, mult, dz)", "    out = local.copy()", force, "    return out, local"]
    return "\n".join(lines) + "\n"


def _flux_source(family: closures.Family) -> list[str]:
    """Lines of the flux-form terms: face states, fluxes, conservative differences.

    Face j + 1/2: rows in ``family.upwind_faces`` are reconstructed upwind of
    the face-averaged grain speed (:func:`granpde.stencils.face_upwind3`), the
    others averaged; ``gf`` holds the face gradients.  Each distinct flux is
    evaluated and differenced once.
    """
    nf = len(family.fields)
    lines = [f"    uf = np.empty(({nf}, n))", f"    gf = np.empty(({nf}, n))"]
    for row in range(nf):
        if row not in family.upwind_faces:
            lines.append(f"    uf[{row}] = _s.face_average(u[{row}])")
    for row in family.upwind_faces:
        lines.append(f"    uf[{row}] = _s.face_upwind3(u[{row}], uf[{V}])")
    for row in range(nf):
        lines.append(f"    gf[{row}] = _s.face_gradient(u[{row}], dz)")
    done = set()
    for term in family.flux_terms:
        name = term.flux.__name__
        if name not in done:
            lines.append(f"    div_{name} = _s.face_divergence(_c.{name}(uf, gf, prm), dz)")
            done.add(name)
        expr = f"div_{name}"
        if term.weight is not None:
            expr = f"_c.{term.weight.__name__}(u, prm) * {expr}"
        lines.append(f"    out[{term.field}] -= {expr}  # {term.name} (flux form)")
    return lines


def _source_hash() -> str:
    h = hashlib.sha1()
    for mod in ("closures.py", "stencils.py", "model.py", "integrators.py"):
        h.update((_HERE / mod).read_bytes())
    return h.hexdigest()[:12]


_LOADED: dict[str, object] = {}


def load_generated(name: str, src: str):
    """Import generated source as module ``name`` from the kernel cache directory.

    The file is (re)written atomically when missing or different, so that
    numba's ``cache=True`` finds its machine code next to it on the next run;
    modules are kept per process.
    """
    if name in _LOADED:
        return _LOADED[name]
    path = cache_dir() / f"{name}.py"
    if not path.exists() or path.read_text() != src:
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(src)
        os.replace(tmp, path)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    _LOADED[name] = module
    return module


def load_companion(model, prefix: str, names: str, source: str):
    """A generated module that imports ``names`` from the model's kernel module.

    For solver loops that call the compiled right-hand side (numba cannot
    cache a function that receives it as an argument): the source is
    prefixed with the imports and loaded by :func:`load_generated` under a
    name made of ``prefix``, the kernel module's hash and the source's.
    """
    kernel = model.kernels.__name__
    src = f"import numpy as np\nfrom numba import njit\nfrom {kernel} import {names}\n" + source
    key = hashlib.sha1(src.encode()).hexdigest()[:12]
    return load_generated(f"{prefix}_{kernel.rsplit('_', 1)[-1]}_{key}", src)


def compile_kernels(family: closures.Family, scheme: str):
    """The generated kernel module of a family: ``rhs(u, prm, mult, dz)`` and
    the steppers of :mod:`granpde.integrators`, compiled once and cached on disk."""
    from .integrators import STEPPER_SOURCE

    src = _rhs_source(family, scheme) + STEPPER_SOURCE
    key = hashlib.sha1((src + _source_hash()).encode()).hexdigest()[:16]
    return load_generated(f"granpde_rhs_{key}", src)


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
        self.grid = pde.CartesianGrid([(0.0, case.length)], [case.domain.points], periodic=True)
        self.dz = case.dz
        k = stencils.grid_wavenumbers(case.domain.points, self.dz)
        self.mult = np.exp(-case.physics.plug_length_a * k)
        self.kernels = compile_kernels(self.family, self.scheme)
        self.rhs_kernel = self.kernels.rhs
        self.prm = closures.constants(case)
        if case.forcing.mode == "balanced":
            u0 = self.uniform_state()
            self.prm[closures.K_FORCE] = -self.rhs_kernel(u0, self.prm, self.mult, self.dz)[V].mean()

    # ------------------------------------------------------------- states
    @property
    def fields(self) -> tuple[str, ...]:
        return self.family.fields

    def uniform_state(self) -> np.ndarray:
        """Basic state on the grid, shape (n_fields, N)."""
        base = self.family.basic_state(self.case)
        return np.repeat(base[:, None], self.case.domain.points, axis=1)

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
                from .parameters import CaseError

                raise CaseError(f"initial.modes: field {mode['field']!r} is not a field of closure.model = {case.closure.model!r}")
            k = 2.0 * np.pi * mode["n"] / case.length
            u[row] += mode["amplitude"] * scale[row] * np.cos(k * z + mode["phase"])
        amp = case.initial.noise_amplitude
        if amp > 0:
            rng = np.random.default_rng(case.initial.noise_seed)
            u += amp * scale[:, None] * rng.standard_normal(u.shape)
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
