"""Code generation and the on-disk kernel cache.

The right-hand side is generated as Python source listing exactly the terms
the case switches on (a switched-off term is absent from the compiled code),
written to an on-disk module named by the hash of its text and of the physics
and stencil sources, and compiled by numba with ``cache=True``: a second run of
the same scene loads machine code from disk instead of compiling it.

Only the right-hand side is generated; the solver loops that must call it
(numba cannot cache a function that receives a dispatcher) are static
templates, real Python files in :mod:`granpde.templates`, appended to the
generated kernel module (:data:`KERNEL_TEMPLATES`) or loaded next to it by
:func:`load_companion`.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
from importlib import resources
from pathlib import Path

from . import closures
from .closures import I_V

__all__ = ["cache_dir", "compile_kernels", "load_companion", "load_generated", "template"]

_HERE = Path(__file__).parent


def cache_dir() -> Path:
    """Where generated kernels live (``$GRANPDE_CACHE_DIR`` or ``~/.cache/granpde``)."""
    root = os.environ.get("GRANPDE_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "granpde"
    )
    path = Path(root)
    path.mkdir(parents=True, exist_ok=True)
    return path


def _rhs_source(family: closures.Family, scheme: str, boundary: str = "periodic") -> str:
    """Source of ``rhs(state, prm, mult, dz)`` for the family's enabled terms.

    ``boundary = "open"``: the periodic body becomes ``_cells`` (evaluated on
    the state padded with ghost cells, :mod:`granpde.boundary`, and returning
    the face fluxes too) and ``rhs_local`` crops it to the cells and adds the
    time derivatives of the boundary-flux integrals (:func:`_open_source`).
    """
    nf = len(family.fields)
    is_open = boundary == "open"
    needs = sorted({need for term in family.terms for need in term.needs})
    lines = [
        "import numpy as np",
        "from numba import njit",
        "from granpde import closures as _c, stencils as _s" + (", boundary as _b" if is_open else ""),
        "",
        f"N_EXTRA = {2 if is_open else 0}  # state columns after the cells (granpde.boundary)",
        "",
        "",
        "@njit(cache=True)",
        "def _cells(u, prm, mult, dz):" if is_open else "def rhs_local(u, prm, mult, dz):",
        '    """du/dt without the forcing (the forcing may couple the whole domain)."""',
        "    n = u.shape[1]",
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
                lines.append(f"    _s.row_set({arr}, {row}, {done[kind, row]}[{row}])")
                continue
            done[kind, row] = arr
            op = "_s.spectral_d2_hat" if kind == "d2" else "_s.spectral_d1_hat"
            lines.append(f"    _s.row_set({arr}, {row}, {op}(uh{row}, n, dz))")
        elif arr == "d1" or (arr == "du" and scheme == "centred"):
            lines.append(f"    _s.row_set({arr}, {row}, _s.d1_centred(u[{row}], dz))")
        elif arr == "du":
            lines.append(f"    _s.row_set({arr}, {row}, _s.d1_{scheme}(u[{row}], u[{I_V}], dz))")
        else:
            lines.append(f"    _s.row_set({arr}, {row}, _s.d2_centred(u[{row}], dz))")
    for term in family.terms:
        expr = f"_c.{term.kernel.__name__}(u, d1, du, d2, prm)"
        if term.filtered:
            expr = f"_s.apply_multiplier({expr}, mult)"
        if term.weight is not None:
            expr = f"_c.{term.weight.__name__}(u, prm) * {expr}"
        lines.append(f"    _s.row_add(out, {term.field}, {expr}, 1.0)  # {term.name}")
    if family.flux_terms:
        lines.extend(_flux_source(family, is_open))
    if is_open:
        lines.extend(_open_source(family))
        force = f"    _c.{family.forcing.__name__}(u[:, :n], out[:, :n], prm)" if family.forcing is not None else "    pass"
        force = "    n = u.shape[1] - N_EXTRA\n" + force
    else:
        lines.append("    return out")
        force = f"    _c.{family.forcing.__name__}(u, out, prm)" if family.forcing is not None else "    pass"
    lines += ["", "", "@njit(cache=True)", "def rhs(u, prm, mult, dz):", "    out = rhs_local(u, prm, mult, dz)",
              force, "    return out",
              "", "", "@njit(cache=True)", "def rhs_split(u, prm, mult, dz):",
              '    """(du/dt, rhs_local): both, for solvers that also need the unforced tendency."""',
              "    local = rhs_local(u, prm, mult, dz)", "    out = local.copy()", force, "    return out, local"]
    return "\n".join(lines) + "\n"


def _flux_source(family: closures.Family, is_open: bool = False) -> list[str]:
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
            lines.append(f"    _s.row_set(uf, {row}, _s.face_average(u[{row}]))")
    for row in family.upwind_faces:
        lines.append(f"    _s.row_set(uf, {row}, _s.face_upwind3(u[{row}], uf[{I_V}]))")
    if is_open and family.upwind_faces:
        lines.append(f"    _b.outlet_faces(uf, u, prm, {tuple(family.upwind_faces)!r})")
    for row in range(nf):
        lines.append(f"    _s.row_set(gf, {row}, _s.face_gradient(u[{row}], dz))")
    done = set()
    for term in family.flux_terms:
        name = term.flux.__name__
        if name not in done:
            lines.append(f"    F_{name} = _c.{name}(uf, gf, prm)")
            lines.append(f"    div_{name} = _s.face_divergence(F_{name}, dz)")
            done.add(name)
        expr = f"div_{name}"
        if term.weight is not None:
            expr = f"_c.{term.weight.__name__}(u, prm) * {expr}"
        lines.append(f"    _s.row_add(out, {term.field}, {expr}, -1.0)  # {term.name} (flux form)")
    return lines


def _open_source(family: closures.Family) -> list[str]:
    """Lines closing ``_cells`` and the open tube's ``rhs_local``.

    ``rhs_local`` pads the cells with the ghosts of :func:`granpde.boundary.pad_open`,
    evaluates ``_cells`` there, keeps the cells, and sets the derivatives of
    the extra columns: the air-mass and grain fluxes on the inlet face (padded
    face 1) and the outlet face (padded face N + 1), and d tau/dt = 1.
    """
    from . import boundary

    air, grain = boundary.conserved_fluxes(family)
    names = list(dict.fromkeys(air + grain))
    zero = "np.zeros(u.shape[1])"
    lines = ["    return out, (" + ", ".join([f"F_{name}" for name in names] or [zero]) + ("," if len(names) <= 1 else "") + ")"]
    lines += [
        "",
        "",
        "@njit(cache=True)",
        "def rhs_local(u, prm, mult, dz):",
        '    """du/dt of the cells and of the boundary-flux integrals, without the forcing."""',
        "    n = u.shape[1] - N_EXTRA",
        "    w = _b.pad_open(u, prm, dz)",
        "    cells, fluxes = _cells(w, prm, mult, dz)",
        "    out = np.zeros(u.shape)",
        "    out[:, :n] = cells[:, 2 : n + 2]",
        f"    out[{closures.I_V}, n] = 1.0  # the inlet clock",
    ]
    for row, group in ((closures.I_P, air), (closures.I_C, grain)):
        for j, name in enumerate(names):
            if name in group:
                lines.append(f"    out[{row}, n] += fluxes[{j}][1]  # {name}, inlet face")
                lines.append(f"    out[{row}, n + 1] += fluxes[{j}][n + 1]  # {name}, outlet face")
    lines.append("    return out")
    return lines


#: template line after which a template's text is used (above it: names for linters)
TEMPLATE_MARKER = "# --- template ---"
#: templates appended to every generated kernel module
KERNEL_TEMPLATES = ("stepper",)


def template(name: str) -> str:
    """The text of ``granpde/templates/NAME.py`` after its marker line."""
    text = resources.files("granpde.templates").joinpath(f"{name}.py").read_text()
    return "\n\n" + text.split(TEMPLATE_MARKER + "\n", 1)[1].lstrip("\n")


def _source_hash() -> str:
    h = hashlib.sha1()
    for mod in ("closures.py", "stencils.py", "kernels.py", "boundary.py"):
        h.update((_HERE / mod).read_bytes())
    for name in KERNEL_TEMPLATES:
        h.update(template(name).encode())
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


def load_companion(model, prefix: str, names: str, name: str):
    """Template ``name`` loaded as a module that imports ``names`` from the model's kernel module.

    For solver loops that call the compiled right-hand side (numba cannot
    cache a function that receives it as an argument): the template's text is
    prefixed with the imports and loaded by :func:`load_generated` under a
    name made of ``prefix``, the kernel module's hash and the source's.
    """
    kernel = model.kernels.__name__
    src = f"import numpy as np\nfrom numba import njit\nfrom {kernel} import {names}\n" + template(name)
    key = hashlib.sha1(src.encode()).hexdigest()[:12]
    return load_generated(f"{prefix}_{kernel.rsplit('_', 1)[-1]}_{key}", src)


def compile_kernels(family: closures.Family, scheme: str, boundary: str = "periodic"):
    """The generated kernel module of a family: ``rhs(u, prm, mult, dz)`` and
    the fixed-step loops and the admissibility check of ``templates/stepper.py``,
    compiled once and cached on disk.  ``boundary``: ``domain.boundary``."""
    src = _rhs_source(family, scheme, boundary) + "".join(template(name) for name in KERNEL_TEMPLATES)
    key = hashlib.sha1((src + _source_hash()).encode()).hexdigest()[:16]
    return load_generated(f"granpde_rhs_{key}", src)
