"""Linearly implicit Rosenbrock integration (RODAS4) with a sparse Jacobian.

For the periodic problem ``du/dt = f(u)`` every stage solves one linear
system with the Jacobian of the *current* state,

    (I/(h gamma) - J) K_i = f(u + sum_j a_ij K_j) + sum_j (c_ij/h) K_j,
    u_new = u + sum_j m_j K_j,      error estimate K_6,

so everything the state makes stiff (the Darcy diffusion with the local
permeability K(c), the grain viscosity eta/(rho_s c), the compactness
fronts of a saturated plug train) is treated implicitly, not only what is
stiff at the uniform basic state (compare :mod:`granpde.solvers.etdrk4`, whose linear
part is frozen at the basic state).  The step is chosen from the embedded
third-order estimate (rtol, atol as in scipy's ``solve_ivp``).

The Jacobian
------------
``f = f_loc + e_v F(u, f_loc)``: the local terms (a band of half-width two
cells per field pair for the finite-difference and finite-volume schemes)
plus, when the flow rate is held, a uniform force F in the momentum
equation that depends on means over the whole domain.  ``J_loc`` comes
from the kernels' symbolic derivatives (:mod:`granpde.jacobian`, exact to
rounding; the default wherever it exists) or from forward or central
differences of the compiled ``rhs_local`` with coloured columns (one
evaluation, or a pair, per colour: 13 colours for the plug train's band,
however large N is); the forcing contributes the rank-one term ``e_v g^T`` with
``g = J_loc^T a + b`` from the closure's ``forcing_gradient`` (a = dF/df,
b = dF/du).  The systems ``(M0 - e_v g^T) x = r``, ``M0 = I/(h gamma) -
J_loc``, are solved by one LU of M0 per step and the Sherman-Morrison
formula, so the held flow rate costs one extra solve per step, not a dense
matrix.  The LU (:mod:`granpde.solvers.banded`) works on the cell-major
ordering (all fields of one cell together), where the stencil is a band of
half-width 8 for three fields; the periodic corners are a bordered block of
the first two cells (Schur complement: 6 extra solves per factorisation).
Patterns that are not narrow bands (spectral schemes) use SuperLU.

Notes
-----
One step is :func:`rodas4_step` (new state and its error vector); the step
size is :class:`StepController`'s; :class:`RosenbrockSolver` drives both.
On the banded systems a try is one compiled call instead
(:class:`CompiledStep`, ``granpde/templates/rodas4.py``: factorisation, the
six stages, Sherman-Morrison and the error norm): at N = 256 the Python
glue of :func:`rodas4_step` (about 40 calls into numpy and compiled code per
step) cost ~20 % of the step (docs/benchmarks.md); ``compiled=False`` keeps
the Python step (tests compare the two).  Where it applies (the plug trains:
analytic Jacobian, held forcing, periodic; any ``threads``) :class:`CompiledLoop`
compiles the whole adaptive loop around the tries as well
(``templates/rodas_loop.py``; ``compiled_loop=False``: the Python loop).
RODAS4 (Hairer & Wanner): 6 stages, order 4, embedded order 3, L-stable and
stiffly accurate (u_new is the last stage value), coefficients in the
transformed form of ``rodas.f``.  Rodas5P (Steinebach 2023, :data:`RODAS5P`,
``method="rodas5p"``): 8 stages, order 5, embedded order 4, same structure
and driver.  Step control: ``err = ||K_s / scale||_rms`` with the state's
scale ``atol + rtol max(|u|, |u_new|)`` or the perturbation's
(:class:`StepController`, ``solver.error_norm``), ``h_new = h min(6,
max(0.2, 0.9 err^(-1/(q+1))))`` (q the embedded order), no growth right after
a rejection.  An accepted step is moved back onto the forcing's held mean
(:meth:`SparseJacobian.hold`).  A stage or a step that leaves the
physical states (non-finite, P <= 0, c outside [0, c_max)) is rejected and
the step cut by 4; below ``1e-14 (1 + |t|)`` the run stops with the last good
state (:class:`granpde.solvers.checks.NonPhysicalState`).

References
----------
E. Hairer and G. Wanner, "Solving Ordinary Differential Equations II",
2nd ed., Springer (1996), section IV.7 (RODAS4).
G. Steinebach, "Construction of Rosenbrock-Wanner method Rodas5P and
numerical benchmarks within the Julia Differential Equations package",
BIT Numer. Math. 63, 27 (2023) (Rodas5P).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
from pde.solvers.base import SolverBase

from ..kernels import load_generated, template
from ..model import kernel_module
from ..parameters import ERROR_NORMS
from . import control as run_control
from .checks import NonPhysicalState, StalledRun, describe_problem, state_summary
from .heap import keep_heap
from .sparsity import SparseJacobian, perturbation_rms

__all__ = ["RODAS4", "CompiledLoop", "CompiledStep", "RosenbrockSolver", "StepController", "compiled_loop_module",
           "compiled_step_module", "rodas4_step"]

#: RODAS4 in the transformed form (Hairer & Wanner, ``rodas.f``): stage
#: matrices A and C (strictly lower), weights M, error weights E, gamma.
RODAS4 = {
    "gamma": 0.25,
    "A": np.array(
        [
            [0, 0, 0, 0, 0, 0],
            [1.544, 0, 0, 0, 0, 0],
            [0.9466785280815826, 0.2557011698983284, 0, 0, 0, 0],
            [3.314825187068521, 2.896124015972201, 0.9986419139977817, 0, 0, 0],
            [1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950, 0, 0],
            [1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950, 1.0, 0],
        ]
    ),
    "C": np.array(
        [
            [0, 0, 0, 0, 0, 0],
            [-5.6688, 0, 0, 0, 0, 0],
            [-2.430093356833875, -0.2063599157091915, 0, 0, 0, 0],
            [-0.1073529058151375, -9.594562251023355, -20.47028614809616, 0, 0, 0],
            [7.496443313967647, -10.24680431464352, -33.99990352819905, 11.70890893206160, 0, 0],
            [8.083246795921522, -7.981132988064893, -31.52159432874371, 16.31930543123136, -6.058818238834054, 0],
        ]
    ),
    "M": np.array([1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950, 1.0, 1.0]),
    "E": np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0]),
    "order": 4,
    "error_order": 3,
}



def _stiffly_accurate(gamma, a, C, order, error_order):
    """A Rodas-type tableau in the transformed form from its lower-triangle rows.

    ``a``: the rows of A up to the last stage that is not a repeat, each of
    length i (stage i + 1); the method is stiffly accurate: every later stage
    starts from the previous stage's result (its A row is the last ``a`` row
    followed by ones), ``u_new`` is the last stage value and the error estimate
    the last increment.  ``C``: every row i = 1 .. s - 1, each of length i.
    """
    s = len(C) + 1
    A = np.zeros((s, s))
    for i, row in enumerate(a):
        A[i + 1, : len(row)] = row
    last = len(a)
    for i in range(last + 1, s):
        A[i, :last] = a[-1]
        A[i, last:i] = 1.0
    Cm = np.zeros((s, s))
    for i, row in enumerate(C):
        Cm[i + 1, : len(row)] = row
    M = np.concatenate([a[-1], np.ones(s - last)])
    E = np.zeros(s)
    E[-1] = 1.0
    return {"gamma": gamma, "A": A, "C": Cm, "M": M, "E": E, "order": order, "error_order": error_order}


#: Rodas5P (Steinebach 2023, BIT Numer. Math. 63:27; the coefficients of
#: Julia's OrdinaryDiffEq ``Rodas5PTableau``): 8 stages, order 5, embedded
#: order 4, stiffly accurate, built to keep its order on the Prothero-Robinson
#: problem (where RODAS4's embedded estimate loses order: docs/benchmarks.md).
RODAS5P = _stiffly_accurate(
    0.21193756319429014,
    [
        [3.0],
        [2.849394379747939, 0.45842242204463923],
        [-6.954028509809101, 2.489845061869568, -10.358996098473584],
        [2.8029986275628964, 0.5072464736228206, -0.3988312541770524, -0.04721187230404641],
        [-7.502846399306121, 2.561846144803919, -11.627539656261098, -0.18268767659942256, 0.030198172008377946],
    ],
    [
        [-14.155112264123755],
        [-17.97296035885952, -2.859693295451294],
        [147.12150275711716, -1.41221402718213, 71.68940251302358],
        [165.43517024871676, -0.4592823456491126, 42.90938336958603, -5.961986721573306],
        [24.854864614690072, -3.0009227002832186, 47.4931110020768, 5.5814197821558125, -0.6610691825249471],
        [30.91273214028599, -3.1208243349937974, 77.79954646070892, 34.28646028294783, -19.097331116725623,
         -28.087943162872662],
        [37.80277123390563, -3.2571969029072276, 112.26918849496327, 66.9347231244047, -40.06618937091002,
         -54.66780262877968, -9.48861652309627],
    ],
    order=5,
    error_order=4,
)

#: the Rosenbrock methods by name (``RosenbrockSolver(method=...)``; registry entries ``rodas4``, ``rodas5p``)
TABLEAUS = {"rodas4": RODAS4, "rodas5p": RODAS5P}

SAFETY, FAC_MIN, FAC_MAX, FAC_BAD = 0.9, 0.2, 6.0, 0.25


# ------------------------------------------------------------ one step
def rodas4_step(rhs, solve, u, f0, h, tab, K, inadmissible):
    """One RODAS4 step of size h from u (flat), given f0 = f(u) and ``solve`` = (I/(h gamma) - J)^{-1}.

    Parameters
    ----------
    rhs : callable
        f(x) for a flat state x.
    solve : callable
        r -> (I/(h gamma) - J)^{-1} r, J the Jacobian used for this step.
    u, f0 : ndarray (m,)
    h : float
    tab : dict
        The tableau (:data:`RODAS4`).
    K : ndarray (stages, m)
        Work array for the stage increments.
    inadmissible : callable
        x -> True when x is not a physical state.

    Returns
    -------
    (u_new, err, bad)
        The new state and the embedded error vector ``E K`` (not yet
        normalised); or ``(None, None, x)`` with the first inadmissible
        stage value or result x.
    """
    A, C, Mw, E = tab["A"], tab["C"], tab["M"], tab["E"]
    for i in range(len(Mw)):
        if i == 0:
            r = f0
        else:
            Y = u + A[i, :i] @ K[:i]
            fi = rhs(Y)
            if not np.all(np.isfinite(fi)) or inadmissible(Y):
                return None, None, Y
            r = fi + (C[i, :i] / h) @ K[:i]
        K[i] = solve(r)
    u_new = u + Mw @ K
    err = E @ K
    if not (np.all(np.isfinite(u_new)) and np.all(np.isfinite(err))) or inadmissible(u_new):
        return None, None, u_new
    return u_new, err, None


def parallel_kernels(model):
    """The model's kernel module with the fused rhs on numba's threads (:func:`granpde.model.kernel_module`)."""
    return kernel_module(model.family, model.scheme, model.boundary, parallel=True)


_HERE = Path(__file__).parent
_TEMPLATES = _HERE.parent / "templates"
#: the generated modules of :func:`banded_module`, :func:`compiled_step_module` and :func:`compiled_loop_module`
#: already built in this process: key -> (the files' stamps, module)
_MODULES: dict = {}


def _kept(key, files, make):
    """``make()`` once per process for ``key`` while the files it reads keep their stamps (modification time
    in ns, size, inode: what Python's own import checks, and more): reading and hashing banded.py,
    sparsity.py and the templates again was ~1 ms of every ``make_stepper`` (a sweep's, the benchmark's
    solves).  A changed file builds the module's source again (then a new name, as before)."""
    stamp = tuple((st.st_mtime_ns, st.st_size, st.st_ino) for st in map(os.stat, files))
    hit = _MODULES.get(key)
    if hit is not None and hit[0] == stamp:
        return hit[1]
    module = make()
    _MODULES[key] = (stamp, module)
    return module


def banded_module(kl: int, ku: int):
    """A copy of :mod:`granpde.solvers.banded` for one band, its half-widths as constants (``KL``, ``KU``).

    numba then compiles the LU's and the solves' inner loops over kl and ku with constant trip counts
    (unrolled and vectorised); the same operations in the same order, so the same bits.  Generated
    (:func:`granpde.kernels.load_generated`), named by the widths and a hash of ``banded.py``.
    """
    return _kept(("band", int(kl), int(ku)), (_HERE / "banded.py",), lambda: _banded_module(kl, ku))


def _banded_module(kl: int, ku: int):
    text = (_HERE / "banded.py").read_text()
    generic = "KL = 0\nKU = 0\n"
    if text.count(generic) != 1:
        raise RuntimeError("banded.py: the line pair 'KL = 0', 'KU = 0' that banded_module replaces is missing")
    src = text.replace(generic, f"KL = {int(kl)}\nKU = {int(ku)}\n")
    key = hashlib.sha1(src.encode()).hexdigest()[:12]
    return load_generated(f"granpde_band_{int(kl)}_{int(ku)}_{key}", src)


def compiled_step_module(model, threads: int = 1, band: tuple[int, int] | None = None):
    """The cached module of ``templates/rodas4.py`` (``rodas4_try``) for a model's kernel module.

    Like :func:`granpde.kernels.load_companion`, with the banded system's
    compiled factorisation and solve imported next to the kernels.
    ``threads > 1``: the parallel variant (the parallel kernel module's rhs,
    :func:`granpde.solvers.banded.factor_parts` and ``solve_parts``, the
    stage sums in ``prange`` loops), a module of its own.  ``band = (kl, ku)``: the
    try calls the copy of the banded functions for that band
    (:func:`banded_module`), whose loops numba compiles with constant trip counts.
    """
    kernel = (parallel_kernels(model) if threads > 1 else model.kernels).__name__
    files = (_HERE / "banded.py", _TEMPLATES / "rodas4.py")
    return _kept(("step", kernel, threads > 1, band), files, lambda: _compiled_step_module(kernel, threads, band))


def _compiled_step_module(kernel: str, threads: int, band):
    # the banded functions of the copy for this band (banded_module), when it is given
    where = "granpde.solvers.banded" if band is None else banded_module(*band).__name__
    if threads > 1:
        head = ("import numpy as np\nfrom numba import njit, prange\nPARALLEL = True\n"
                f"from {kernel} import rhs, problem_code\n"
                f"from {where} import factor_parts as factor_system, solve_parts as solve_system\n")
    else:
        head = ("import numpy as np\nfrom numba import njit\nPARALLEL = False\nprange = range\n"
                f"from {kernel} import rhs, problem_code\n"
                f"from {where} import factor_system, solve_system\n")
    src = head + template("rodas4")
    # numba does not see a change of the banded functions it calls from another file: hash their source too
    banded_src = (_HERE / "banded.py").read_bytes()
    key = hashlib.sha1(src.encode() + banded_src).hexdigest()[:12]
    return load_generated(f"granpde_ros_{kernel.rsplit('_', 1)[-1]}_{key}", src)


class CompiledStep:
    """:func:`rodas4_step` and the controller's error norm as one compiled call (banded systems only).

    ``step(u, f0, h, g, tol) -> (u_new, err, u_bad)``: as :func:`rodas4_step`
    but with ``err`` already the norm of :meth:`StepController.error_norm`
    (``tol`` = :meth:`StepController.tolerances` at u), and the factorisation
    of ``I/(h gamma) - J`` inside (J: the last :meth:`SparseJacobian.evaluate`).
    """

    def __init__(self, model, jac: SparseJacobian, tab: dict):
        if jac.banded is None:
            raise ValueError("the compiled RODAS4 step needs the banded linear system")
        # a banded system in parts (solver.threads > 1): the parallel try
        self.fn = compiled_step_module(model, jac.banded.parts, band=(jac.banded.kl, jac.banded.ku)).rodas4_try
        self.model, self.jac, self.tab = model, jac, tab
        self.K = np.empty((len(tab["M"]), int(np.prod(jac.shape))))
        self.empty = np.zeros(0)

    def __call__(self, u, f0, h, g, tol):
        b, m, tab, jac = self.jac.banded, self.model, self.tab, self.jac
        u2 = u.reshape(jac.shape)
        u_new = np.empty(jac.shape)
        if g is None:
            g_arr = ev = self.empty
        else:
            g_arr, ev = g, jac.e_v
        abs_f, rel = tol
        status, err = self.fn(
            u2, f0, float(h), tab["A"], tab["C"], tab["M"], tab["E"], tab["gamma"], float(rel), abs_f, jac.data,
            b.pos, b.kind, b.ab, b.ipiv, b.E_val, b.F_val, b.G, b.Z, b.Sinv, b.E_row, b.E_col, b.F_row, b.F_col,
            b.kl, b.ku, b.band_index, b.sep_index, g_arr, ev, self.K, u_new, m.prm, m.mult, m.dz, b.Zr,
            b.Lc, b.Uc, b.fptr, b.frow, b.fval, b.plo, b.sgrp,
        )
        if status == 2:
            raise np.linalg.LinAlgError("singular matrix: zero pivot in the banded LU of I/(h gamma) - J")
        if status == 1:
            return None, None, u_new.ravel()
        return u_new.ravel(), err, None


def compiled_loop_module(model, jac: SparseJacobian):
    """The cached module of ``templates/rodas_loop.py`` (``rodas_advance``) for a model and its Jacobian.

    It imports ``rodas4_try`` from :func:`compiled_step_module`, ``rhs_split_jacobian`` (the rhs and the
    Jacobian in one pass) from the analytic-Jacobian module (``jac.module``), the closure's forcing gradient
    and the loops of :mod:`granpde.solvers.sparsity`; each is loaded (in ``sys.modules``) before.  With the banded system in parts (``solver.threads > 1``) the parallel kernel module and try.
    """
    parts = jac.banded.parts  # > 1 (solver.threads): the parallel modules
    kernel = (parallel_kernels(model) if parts > 1 else model.kernels).__name__
    grad = jac.gradient
    key = ("loop", kernel, parts > 1, jac.banded.kl, jac.banded.ku, jac.module.__name__, grad.__module__, grad.__name__)
    files = (_HERE / "banded.py", _HERE / "sparsity.py", _TEMPLATES / "rodas4.py", _TEMPLATES / "rodas_loop.py")
    return _kept(key, files, lambda: _compiled_loop_module(model, jac, kernel))


def _compiled_loop_module(model, jac: SparseJacobian, kernel: str):
    parts = jac.banded.parts
    ros = compiled_step_module(model, parts, band=(jac.banded.kl, jac.banded.ku)).__name__
    grad = jac.gradient
    src = ("import numpy as np\nfrom numba import njit\n"
           f"from {ros} import rodas4_try\n"
           f"from {jac.module.__name__} import rhs_split_jacobian\n"
           f"from {grad.__module__} import {grad.__name__} as forcing_gradient\n"
           + ("from granpde.solvers.sparsity import _csc_rmatvec_parallel as _csc_rmatvec\n" if parts > 1 else
              "from granpde.solvers.sparsity import _csc_rmatvec\n")
           + "from granpde.solvers.sparsity import _held_shift, perturbation_rms\n"
           + template("rodas_loop"))
    # numba does not see a change of the functions it calls from another file: hash sparsity.py too (the
    # other imports' module names carry their sources' hashes)
    key = hashlib.sha1(src.encode() + (_HERE / "sparsity.py").read_bytes()).hexdigest()[:12]
    return load_generated(f"granpde_rosloop_{kernel.rsplit('_', 1)[-1]}_{key}", src)


class CompiledLoop:
    """The adaptive loop of :meth:`RosenbrockSolver.make_stepper` as one compiled call per chunk of steps.

    For the configuration of the shipped plug train: the compiled try (banded systems), the analytic
    Jacobian, a held forcing and the periodic state (the hold applies), adaptive steps.  ``advance(u,
    t, t_end, h, max_steps) -> (status, t, h)`` (``templates/rodas_loop.py``), u (n_fields, N) changed
    in place; the counters of :attr:`counts` (steps, rejected, Jacobians, factorisations, last try
    non-physical) and ``jac.outside`` are updated.
    """

    def __init__(self, model, jac: SparseJacobian, step: CompiledStep, control: StepController):
        self.fn = compiled_loop_module(model, jac).rodas_advance
        self.model, self.jac, self.step, self.control = model, jac, step, control
        self.counts = np.zeros(5, dtype=np.int64)
        self.outside = np.zeros(1)
        self.u_new = np.empty(jac.shape)
        pert = control.norm == "perturbation"
        self.S = control.field_scale if pert else np.ones(jac.shape[0])
        self.pert = pert
        self.v_lo, self.v_hi = jac.v_rows.start, jac.v_rows.stop

    @staticmethod
    def applies(jac: SparseJacobian, step, adaptive: bool) -> bool:
        """Whether the compiled loop covers this configuration (else the Python loop runs)."""
        return (step is not None and adaptive and jac.method == "analytic" and jac.gradient is not None
                and jac.shape[1] == jac.model.case.domain.points and hasattr(jac.module, "rhs_split_jacobian"))

    def rhs(self, u):
        """f(u) (n_fields, N), from the loop's own ``rhs_split_jacobian`` (the kernel module's ``rhs_split``
        to the bit): the initial step-size guess then loads no other compiled function (~30 ms of start-up)."""
        status, _, _ = self.advance(u, 0.0, 0.0, 0.0, -1)
        if status != 4:
            raise RuntimeError(f"rodas_advance: f(u) only, but status {status}")
        return self.u_new.copy()

    def advance(self, u, t, t_end, h, max_steps):
        b, m, tab, jac, c = self.jac.banded, self.model, self.step.tab, self.jac, self.control
        self.outside[0] = jac.outside
        status, t, h = self.fn(
            u, float(t), float(t_end), float(h), int(max_steps), c.expo, SAFETY, FAC_MIN, FAC_MAX, FAC_BAD, self.pert,
            c.atol, c.rtol, self.S, c._state_abs, tab["A"], tab["C"], tab["M"], tab["E"], tab["gamma"], m.prm, m.mult,
            m.dz, jac.src, jac.rest, jac.block, jac.data, jac.pattern.indptr, jac.pattern.indices,
            b.pos, b.kind, b.ab, b.ipiv, b.E_val, b.F_val, b.G, b.Z, b.Sinv, b.E_row, b.E_col, b.F_row, b.F_col,
            b.kl, b.ku, b.band_index, b.sep_index, jac.e_v, self.step.K, self.u_new, b.Zr, b.Lc, b.Uc, b.fptr,
            b.frow, b.fval, b.plo, b.sgrp, self.v_lo, self.v_hi, self.counts, self.outside,
        )
        jac.outside = float(self.outside[0])
        if status == 2:
            raise np.linalg.LinAlgError("singular matrix: zero pivot in the banded LU of I/(h gamma) - J")
        return status, t, h


# ------------------------------------------------------- step-size control
class StepController:
    """Step-size selection from the embedded error (as scipy's ``RungeKutta._step_impl``).

    ``err = ||e / scale||_rms``; accept when ``err <= 1``; next step ``h min(6,
    max(0.2, 0.9 err^(-1/(q+1))))`` with q the lower of the two orders, no
    growth right after a rejection; a step whose stages left the physical
    states is cut by 4.  ``adaptive=False``: every step of the fixed size
    ``h`` is accepted.

    The error scale (``norm``):

    - ``"state"``: ``atol + rtol max(|u|, |u_new|)`` per component (scipy's);
    - ``"perturbation"``: ``S_f (atol + rtol A)`` for every component of field f,
      with ``A = rms((u_f - <u_f>)/S_f)`` over all fields and cells at the
      step's start and ``S_f`` the fields' scales (``field_scale``: 1 for p,
      v_0, c_0); atol is then in units of the field scales (with atol in
      state units, 1e-9 m/s was 1e-5 of v's perturbation in the noise and
      left 3.5x the error of the shipped plug train).  The error is then relative to the size of the pattern, not
      of the state: an instability that grows from noise of 1e-3 of the state
      is resolved to rtol of its own amplitude from the start (the state norm
      resolves it only to rtol/1e-3 there, and the growth carries that error
      to the end: docs/benchmarks.md, issue 17 session 4).  Needs ``shape``.
    """

    def __init__(self, rtol: float, atol: float, order: int, adaptive: bool = True, h: float | None = None,
                 norm: str = "state", shape: tuple[int, int] | None = None, field_scale=None):
        if norm not in ERROR_NORMS:
            raise ValueError(f"error norm must be one of {', '.join(ERROR_NORMS)}, not {norm!r}")
        self.rtol, self.atol = float(rtol), float(atol)
        self.expo = 1.0 / (order + 1)
        self.adaptive = bool(adaptive)
        self.h = None if h is None else float(h)  # the next step to try
        self.rejected = False
        self.norm = norm
        self.shape = shape
        if norm == "perturbation":
            if shape is None or field_scale is None:
                raise ValueError("the perturbation norm needs the state's shape and the fields' scales")
            self.field_scale = np.asarray(field_scale, dtype=float).reshape(-1)
        nf = 1 if shape is None else shape[0]
        self._state_abs = np.full(nf, self.atol)

    def tolerances(self, u):
        """``(abs_f, rel)``: the error scale at the step from u is ``abs_f + rel max(|u|, |u_new|)``, abs_f per field
        (restated in ``templates/rodas_loop.py``)."""
        if self.norm == "state":
            return self._state_abs, self.rtol
        S = self.field_scale
        amp = perturbation_rms(u.reshape(self.shape), S)
        return S * (self.atol + self.rtol * amp), 0.0

    def initial(self, u, f0, span):
        """First step: 1 % of |u|/|f(u)| in the error norm (Hairer-Norsett-Wanner), at most ``span``."""
        scale = self.atol + self.rtol * np.abs(u)
        d0 = np.sqrt(np.mean((u / scale) ** 2))
        d1 = np.sqrt(np.mean((f0 / scale) ** 2))
        h = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
        return min(h, span)

    def error_norm(self, u, u_new, err) -> float:
        """``||err / scale||_rms`` with the scale of :meth:`tolerances` (u, u_new, err flat)."""
        if self.norm == "state":
            scale = self.atol + self.rtol * np.maximum(np.abs(u), np.abs(u_new))
        else:
            ab, _ = self.tolerances(u)
            scale = np.repeat(ab, u.size // ab.size)
        return float(np.sqrt(np.mean((err / scale) ** 2)))

    def new_step(self):
        """Call before the first try of a step."""
        self.rejected = False

    def judge(self, h_try: float, err: float) -> bool:
        """Accept or reject a try of size ``h_try`` with error norm ``err``; sets :attr:`h`.

        Restated in ``templates/rodas_loop.py`` (the compiled loop cannot call this object); a change
        here is a change there, guarded by ``test_compiled_loop_is_the_python_loop``.
        """
        if not self.adaptive:
            return True
        fac = SAFETY * err**-self.expo if err > 0 else FAC_MAX
        if err <= 1.0:
            h_next = h_try * min(1.0 if self.rejected else FAC_MAX, max(FAC_MIN, fac))
            # a step shortened to hit t_end does not shrink the next one
            self.h = max(h_next, self.h) if h_try < self.h else h_next
            return True
        self.h = h_try * max(FAC_MIN, fac)
        self.rejected = True
        return False

    def failed(self, h_try: float):
        """The try left the physical states: cut the step (restated in ``templates/rodas_loop.py``,
        guarded by ``test_compiled_loop_rejects_a_non_physical_try_as_the_python_loop``)."""
        self.h = FAC_BAD * h_try
        self.rejected = True


# ------------------------------------------------------------ integrator
class RosenbrockSolver(SolverBase):
    """Adaptive RODAS4 (or Rodas5P) with the sparse Jacobian of the current state.

    Parameters
    ----------
    pde : GranularFlowPDE
    rtol, atol : float
        Tolerances of the step control (relative; absolute in state units).
    method : {"rodas4", "rodas5p"}
        The tableau (:data:`TABLEAUS`): RODAS4 (6 stages, order 4(3)) or
        Rodas5P (8 stages, order 5(4)).
    error_norm : {"state", "perturbation"}
        The error scale of :class:`StepController`: relative to the state
        (scipy's, default) or to the size of the perturbation of the uniform
        state (the pattern's amplitude).
    jacobian : {"auto", "analytic", "forward", "central"}
        How J_loc is computed (:class:`SparseJacobian`): from the kernels'
        symbolic derivatives (``analytic``, :mod:`granpde.jacobian`), or by
        coloured forward or central differences; ``auto`` (default):
        analytic where :func:`granpde.jacobian.supported`, else forward.
        Forward differences were seen to change the error of the saturated
        plug-train benchmark by < 10 % at rtol >= 1e-7.
    adaptive : bool
        Step control (default); ``False``: fixed steps of the ``dt`` given to
        :meth:`make_stepper` (for convergence studies), the last one shortened
        to hit each output time.
    threads : int
        numba threads inside one run (``solver.threads``; default 1: the
        serial code, nothing parallel compiled).  ``> 1``: the banded system
        in as many independent parts (:class:`granpde.solvers.banded.BandedSystem`),
        factored and solved in parallel, the fused rhs's loops and the stage
        sums on the threads.  The results differ from one thread's in the
        rounding (another separator), not with the number of threads numba
        actually runs.

    Notes
    -----
    See the module docstring for the scheme, the Jacobian and the step
    control.  One step is :func:`rodas4_step`, the step size
    :class:`StepController`; this class drives them.  An accepted step is
    moved back onto the forcing's held mean (:meth:`SparseJacobian.hold`:
    the grain flux <c v> of the plug train, which a Rosenbrock step does not
    keep, being quadratic; its drift changed the train's celerity and the
    phase error grew like t^2).  ``info`` counts ``steps`` (accepted),
    ``rejected``, ``jacobians`` and ``factorisations``.
    """

    name = "rodas4"

    def __init__(self, pde, rtol: float = 1e-6, atol: float = 1e-9, adaptive: bool = True,
                 jacobian: str = "auto", compiled: bool = True, method: str = "rodas4", error_norm: str = "state",
                 threads: int = 1, compiled_loop: bool = True, **kwargs):
        super().__init__(pde, backend="numba")
        if jacobian not in ("auto", "analytic", "forward", "central"):
            raise ValueError(f"jacobian must be 'auto', 'analytic', 'forward' or 'central', not {jacobian!r}")
        if method not in TABLEAUS:
            raise ValueError(f"method must be one of {', '.join(TABLEAUS)}, not {method!r}")
        if error_norm not in ERROR_NORMS:
            raise ValueError(f"error_norm must be one of {', '.join(ERROR_NORMS)}, not {error_norm!r}")
        self.rtol, self.atol = float(rtol), float(atol)
        self.jacobian = jacobian
        self.adaptive = bool(adaptive)
        self.compiled = bool(compiled)
        self.compiled_loop = bool(compiled_loop)
        self.method = method
        self.name = method
        self.error_norm = error_norm
        self.tableau = TABLEAUS[method]
        self.threads = int(threads)
        if self.threads < 1:
            raise ValueError(f"threads must be >= 1, not {threads!r}")
        #: the adaptive controller's first step for the next :meth:`make_stepper`, s (None: its initial
        #: guess); a resumed run sets the step the interrupted run's controller proposed at that time
        #: (:func:`granpde.solvers.resume_step`), so the step sequence continues exactly
        self.first_step: float | None = None
        self._control: StepController | None = None

    @property
    def proposed_step(self) -> float | None:
        """The step the controller tries next, s (None before the first stepper call, and for fixed steps).

        At an output time this is the controller's whole state that carries over to the next output
        interval: ``rejected`` is reset at every step, the Jacobian and the factorisation are made
        afresh at every step, and a last step shortened to hit the output time does not shrink it
        (:meth:`StepController.judge`); the compiled loop hands it back at every chunk.
        """
        c = self._control
        return None if c is None or not c.adaptive or c.h is None else float(c.h)

    def _jacobian(self):
        """The SparseJacobian, in ``threads`` parts; sets numba's thread count for ``threads > 1``
        (the kernels to call: the parallel module then)."""
        model = self.pde
        if self.threads == 1:
            return SparseJacobian(model, method=self.jacobian), model.kernels
        import os

        import numba

        # numba's OpenMP workers spin a bounded while between parallel regions, then sleep (set before numba
        # loads its thread pool, unless OMP_WAIT_POLICY or GOMP_SPINCOUNT is given).  At N = 4096 and load ~1:
        # 5.0 ms wall per step against 7.3 ms for one thread; sleeping workers (passive) 10-11 ms, slower than
        # one thread; on a busy machine (load 5-6) spinning ones were 4-14x slower than one thread
        # (docs/benchmarks.md, issue 17 session 5): threads are for a run that has the machine to itself
        jac = SparseJacobian(model, method=self.jacobian, parts=self.threads)
        if jac.banded is None or jac.banded.parts == 1:
            import warnings

            warnings.warn(f"solver.threads = {self.threads}: the {jac.shape[1]}-point system is not banded (SuperLU) "
                          f"or too short to split into {self.threads} parts (each needs more cells than the band "
                          "reaches); running on one thread", RuntimeWarning, stacklevel=2)
            return jac, model.kernels
        # libgomp reads the policy once, when numba's pool loads it (set_num_threads launches the pool): set
        # for that moment only, so that neither this process's later children (sweep workers) nor another
        # OpenMP library inherit it
        spin = "OMP_WAIT_POLICY" not in os.environ and "GOMP_SPINCOUNT" not in os.environ
        if spin:
            os.environ["GOMP_SPINCOUNT"] = "100000"
        try:
            numba.set_num_threads(min(self.threads, numba.config.NUMBA_NUM_THREADS))
        finally:
            if spin:  # (pop: another thread starting a threaded run may have removed it already)
                os.environ.pop("GOMP_SPINCOUNT", None)
        return jac, parallel_kernels(model)

    def _controller(self, shape, dt=None):
        tab = self.tableau
        return StepController(self.rtol, self.atol, min(tab["order"], tab["error_order"]), self.adaptive,
                              None if dt is None else dt, norm=self.error_norm, shape=shape,
                              field_scale=self.pde.basic_state_scale())

    def warm_up(self, data, dt) -> None:
        """Compile (or load from numba's cache) what a step calls: the right-hand sides, the
        Jacobian kernel and the linear solver (for the run layer's set-up, :mod:`granpde.solvers.control`)."""
        model = self.pde
        u = np.ascontiguousarray(data, dtype=float)
        jac, kern = self._jacobian()
        if self.compiled and self.compiled_loop and jac.banded is not None:
            step = CompiledStep(model, jac, self.tableau)
            if CompiledLoop.applies(jac, step, self.adaptive):
                # the loop's machine code holds what it calls (numba links the callees in): loading the
                # Jacobian, the try and the banded functions on their own as well cost ~0.1-0.3 s of start-up
                CompiledLoop(model, jac, step, self._controller(jac.shape)).advance(u.copy(), 0.0, 1e-9, 1e-9, 1)
                return
        f0, f_loc = kern.rhs_split(u, model.prm, model.mult, model.dz)
        jac.evaluate(u)
        g = jac.forcing_row(u.ravel(), None, f_loc)
        jac.solver(1.0 / (1e-6 * self.tableau["gamma"]), g)(np.asarray(f0, dtype=float).ravel())
        kern.problem_code(u, model.prm)
        if self.compiled and jac.banded is not None:
            tol = self._controller(jac.shape).tolerances(u.ravel())
            CompiledStep(model, jac, self.tableau)(u.ravel(), np.asarray(f0).ravel(), 1e-9, g, tol)

    def make_stepper(self, state, dt=None):
        model = self.pde
        keep_heap()  # the step's temporaries would otherwise be trimmed from the heap and faulted back in
        jac, kern = self._jacobian()
        tab = self.tableau
        gam = tab["gamma"]
        prm, mult, dz = model.prm, model.mult, model.dz
        shape = jac.shape
        self.info.update(steps=0, rejected=0, jacobians=0, factorisations=0, dt_adaptive=self.adaptive,
                         stochastic=False, method=self.method, rtol=self.rtol, atol=self.atol, jacobian=jac.method,
                         jacobian_colours=jac.n_colours, linear_solver="banded" if jac.banded is not None else "superlu",
                         threads=self.threads, banded_parts=jac.banded.parts if jac.banded is not None else 0)
        # the compiled try (factorisation, stages, error norm in one call) where the system is banded
        fast = CompiledStep(model, jac, tab) if self.compiled and jac.banded is not None else None
        self.info["compiled_step"] = fast is not None
        if not self.adaptive and dt is None:
            raise ValueError("RosenbrockSolver(adaptive=False) needs a time step")
        control = self._controller(shape, dt)
        if self.adaptive and self.first_step is not None:
            control.h = float(self.first_step)
        self._control = control
        info = self.info
        self.info["error_norm"] = self.error_norm
        # the whole adaptive loop compiled, where it covers the configuration (the shipped plug train)
        loop = (CompiledLoop(model, jac, fast, control)
                if self.compiled_loop and CompiledLoop.applies(jac, fast, self.adaptive) else None)
        self.info["compiled_loop"] = loop is not None
        # where the compiled loop applies, the Python loop (its reference, compiled_loop=False) takes f(u) and J_loc
        # from the loop's one pass (rhs_split_jacobian) too: that pass and rhs_split + jacobian_local differ
        # in the last bit of some Jacobian entries at some states (4.5e-13 of entries ~1e3, seen on the plug
        # train after one step), so with the two calls the loops' bit-for-bit comparison depended on them
        one_pass = CompiledLoop.applies(jac, fast, self.adaptive)
        method = self.method

        def rhs(x):
            return kern.rhs(x.reshape(shape), prm, mult, dz).ravel()

        def inadmissible(x):
            return bool(kern.problem_code(x.reshape(shape), prm))

        def stop(t, u, u_bad):
            if u_bad is not None:
                code = kern.problem_code(u_bad.reshape(shape), prm) or 1
                why = "the last step tried left the physical states: " + describe_problem(model, u_bad.reshape(shape), code, t)
            else:
                why = "the error test fails at every step size"
            return NonPhysicalState(
                f"{method}: step size fell below {1e-14 * (1 + abs(t)):.3g} s at t = {t:.6g} s ({why}); "
                f"last good state: {state_summary(model, u.reshape(shape))}",
                t, u.reshape(shape).copy(),
            )

        def stalled(err, t, u):
            # the guard's message with the last step size it refers to ("{method}: stalled: ...; last step ...")
            return StalledRun.at(model, f"{err}; last step size {control.h:.3g} s", t, u.reshape(shape),
                                 prefix=f"{method}: ")

        def compiled_stepper(state, t_start, t_end):
            t = t_start
            u = np.ascontiguousarray(state.data, dtype=float).copy()
            ctl = run_control.current()
            if control.h is None and t_end - t > 1e-12 * abs(t_end):
                control.h = control.initial(u.ravel(), loop.rhs(u).ravel(), t_end - t)
            counts = loop.counts
            # chunks of compiled steps of ~CHUNK_SECONDS each, the run control polled in between
            for k in ctl.chunks(1 << 62):
                before = counts.copy()
                status, t, control.h = loop.advance(u, t, t_end, control.h, k)
                info["steps"] += int(counts[0] - before[0])
                info["rejected"] += int(counts[1] - before[1])
                info["jacobians"] += int(counts[2] - before[2])
                info["factorisations"] += int(counts[3] - before[3])
                if status == 1:
                    raise stop(t, u.ravel(), loop.u_new.ravel().copy() if counts[4] else None)
                if status == 0:  # t_end reached: no poll, which could discard the finished interval
                    break
                try:
                    ctl.poll(t)
                except run_control.Stalled as err:
                    raise stalled(err, t, u) from None
            state.data[:] = u
            return t_end

        def stepper(state, t_start, t_end):
            t = t_start
            u = np.ascontiguousarray(state.data, dtype=float).ravel().copy()
            K = np.empty((len(tab["M"]), u.size))
            ctl = run_control.current()
            # (a remainder of a few ulps left by summing steps is not a step)
            while t_end - t > 1e-12 * abs(t_end):
                try:
                    ctl.poll(t)  # a stop request (signal), the stall guard or progress, once per step
                except run_control.Stalled as err:
                    raise stalled(err, t, u) from None
                # a fresh Jacobian every step: RODAS4 is not a W-method (with one
                # kept over 3 steps it took 8x the steps: docs/benchmarks.md)
                if one_pass:
                    f0, f_loc, got = jac.module.rhs_split_jacobian(u.reshape(shape), prm, mult, dz, jac.src, jac.rest,
                                                                   jac.block, jac.data)
                    jac.outside = max(jac.outside, abs(got))
                else:
                    f0, f_loc = kern.rhs_split(u.reshape(shape), prm, mult, dz)
                    jac.evaluate(u.reshape(shape))
                f0 = f0.ravel()
                g = jac.forcing_row(u, None, f_loc)
                info["jacobians"] += 1
                if control.h is None:
                    control.h = control.initial(u, f0, t_end - t)
                control.new_step()
                tol = control.tolerances(u)
                u_bad = None
                while True:
                    h_try = min(control.h, t_end - t)
                    if h_try < 1e-14 * (1.0 + abs(t)):
                        raise stop(t, u, u_bad)
                    info["factorisations"] += 1
                    if fast is not None:
                        u_new, err, u_bad = fast(u, f0, h_try, g, tol)
                    else:
                        solve = jac.solver(1.0 / (h_try * gam), g)
                        u_new, err, u_bad = rodas4_step(rhs, solve, u, f0, h_try, tab, K, inadmissible)
                        if u_new is not None:
                            err = control.error_norm(u, u_new, err)
                    if u_new is None:
                        if not self.adaptive:
                            code = kern.problem_code(u_bad.reshape(shape), prm) or 1
                            raise NonPhysicalState(describe_problem(model, u_bad.reshape(shape), code, t + h_try), t,
                                                   u.reshape(shape).copy())
                        control.failed(h_try)
                    elif control.judge(h_try, err):
                        t += h_try
                        u = jac.hold(u, u_new)
                        info["steps"] += 1
                        break
                    info["rejected"] += 1
            state.data[:] = u.reshape(shape)
            return t_end

        return compiled_stepper if loop is not None else stepper
