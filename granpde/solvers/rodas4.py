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
equation that depends on means over the whole domain.  ``J_loc`` is
computed by forward (default) or central differences of the compiled
``rhs_local`` with coloured columns (one evaluation, or a pair, per colour:
18-20 colours for the plug train's band, however large N is); the forcing contributes the rank-one term ``e_v g^T`` with
``g = J_loc^T a + b`` from the closure's ``forcing_gradient`` (a = dF/df,
b = dF/du).  The systems ``(M0 - e_v g^T) x = r``, ``M0 = I/(h gamma) -
J_loc``, are solved by one sparse LU of M0 per step (SuperLU) and the
Sherman-Morrison formula, so the held flow rate costs one extra solve per
step, not a dense matrix.  The LU is done on the cell-major ordering (all
fields of one cell together), where the periodic band is narrow.

Notes
-----
RODAS4 (Hairer & Wanner): 6 stages, order 4, embedded order 3, L-stable and
stiffly accurate (u_new is the last stage value), coefficients in the
transformed form of ``rodas.f``.  Step control: ``err = ||K_6 / (atol + rtol
max(|u|, |u_new|))||_rms``, ``h_new = h min(6, max(0.2, 0.9 err^(-1/4)))``,
no growth right after a rejection.  A stage or a step that leaves the
physical states (non-finite, P <= 0, c outside [0, c_max)) is rejected and
the step cut by 4; below ``1e-14 (1 + |t|)`` the run stops with the last good
state (:class:`granpde.solvers.checks.NonPhysicalState`).

References
----------
E. Hairer and G. Wanner, "Solving Ordinary Differential Equations II",
2nd ed., Springer (1996), section IV.7 (RODAS4).
"""

from __future__ import annotations

import numpy as np
from pde.solvers.base import SolverBase

from .checks import NonPhysicalState, describe_problem, state_summary
from .sparsity import SparseJacobian

__all__ = ["RODAS4", "RosenbrockSolver"]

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

SAFETY, FAC_MIN, FAC_MAX, FAC_BAD = 0.9, 0.2, 6.0, 0.25


# ------------------------------------------------------------ integrator
class RosenbrockSolver(SolverBase):
    """Adaptive RODAS4 with the sparse Jacobian of the current state.

    Parameters
    ----------
    pde : GranularFlowPDE
    rtol, atol : float
        Tolerances of the step control (relative; absolute in state units).
    jacobian : {"forward", "central"}
        Differences for the Jacobian (:class:`SparseJacobian`).  Forward
        ones cost half and were seen to change the error of the saturated
        plug-train benchmark by < 10 % at rtol >= 1e-7.
    adaptive : bool
        Step control (default); ``False``: fixed steps of the ``dt`` given to
        :meth:`make_stepper` (for convergence studies), the last one shortened
        to hit each output time.

    Notes
    -----
    See the module docstring for the scheme, the Jacobian and the step
    control.  ``info`` counts ``steps`` (accepted), ``rejected``,
    ``jacobians`` and ``factorisations``.
    """

    name = "rodas4"

    def __init__(self, pde, rtol: float = 1e-6, atol: float = 1e-9, adaptive: bool = True,
                 jacobian: str = "forward", **kwargs):
        super().__init__(pde, backend="numba")
        if jacobian not in ("forward", "central"):
            raise ValueError(f"jacobian must be 'forward' or 'central', not {jacobian!r}")
        self.rtol, self.atol = float(rtol), float(atol)
        self.jacobian = jacobian
        self.adaptive = bool(adaptive)
        self.tableau = RODAS4

    def make_stepper(self, state, dt=None):
        model = self.pde
        jac = SparseJacobian(model, central=self.jacobian == "central")
        tab = self.tableau
        A, C, Mw, E, gam = tab["A"], tab["C"], tab["M"], tab["E"], tab["gamma"]
        s = len(Mw)
        expo = 1.0 / (min(tab["order"], tab["error_order"]) + 1)
        kern = model.kernels
        prm, mult, dz = model.prm, model.mult, model.dz
        shape = jac.shape
        rtol, atol = self.rtol, self.atol
        self.info.update(steps=0, rejected=0, jacobians=0, factorisations=0, dt_adaptive=True, stochastic=False,
                         method="rodas4", rtol=rtol, atol=atol, jacobian=self.jacobian, jacobian_colours=jac.n_colours)
        adaptive = self.adaptive
        if not adaptive and dt is None:
            raise ValueError("RosenbrockSolver(adaptive=False) needs a time step")
        self.info["dt_adaptive"] = adaptive
        memory = {"h": None if dt is None else float(dt)}

        def f(x):
            return kern.rhs(x.reshape(shape), prm, mult, dz).ravel()

        def initial_step(u, f0, span):
            scale = atol + rtol * np.abs(u)
            d0 = np.sqrt(np.mean((u / scale) ** 2))
            d1 = np.sqrt(np.mean((f0 / scale) ** 2))
            h = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
            return min(h, span)

        def stepper(state, t_start, t_end):
            t = t_start
            u = np.ascontiguousarray(state.data, dtype=float).ravel().copy()
            K = np.empty((s, u.size))
            # (a remainder of a few ulps left by summing steps is not a step)
            while t_end - t > 1e-12 * abs(t_end):
                f0, f_loc = kern.rhs_split(u.reshape(shape), prm, mult, dz)
                f0 = f0.ravel()
                J = jac.local(u.reshape(shape))
                g = jac.forcing_row(u, J, f_loc)
                self.info["jacobians"] += 1
                h = memory["h"] or initial_step(u, f0, t_end - t)
                rejected, u_bad = False, None
                while True:
                    h_try = min(h, t_end - t)
                    if h_try < 1e-14 * (1.0 + abs(t)):
                        if u_bad is not None:
                            code = kern.problem_code(u_bad.reshape(shape), prm) or 1
                            why = "the last step tried left the physical states: " + describe_problem(model, u_bad.reshape(shape), code, t)
                        else:
                            why = "the error test fails at every step size"
                        raise NonPhysicalState(
                            f"rodas4: step size fell below {1e-14 * (1 + abs(t)):.3g} s at t = {t:.6g} s ({why}); "
                            f"last good state: {state_summary(model, u.reshape(shape))}",
                            t, u.reshape(shape).copy(),
                        )
                    lu_solve = jac.factor(1.0 / (h_try * gam))
                    self.info["factorisations"] += 1
                    if g is not None:
                        y = lu_solve(jac.e_v)
                        denom = 1.0 - g @ y

                    def solve(r):
                        x = lu_solve(r)
                        if g is not None:
                            x += y * ((g @ x) / denom)
                        return x

                    u_bad, ok = None, True
                    for i in range(s):
                        if i == 0:
                            fi = f0
                        else:
                            Y = u + A[i, :i] @ K[:i]
                            fi = f(Y)
                            if not np.all(np.isfinite(fi)) or kern.problem_code(Y.reshape(shape), prm):
                                u_bad, ok = Y, False
                                break
                        r = fi + (C[i, :i] / h_try) @ K[:i] if i else fi
                        K[i] = solve(r)
                    if ok:
                        u_new = u + Mw @ K
                        scale = atol + rtol * np.maximum(np.abs(u), np.abs(u_new))
                        err = float(np.sqrt(np.mean(((E @ K) / scale) ** 2)))
                        if not np.isfinite(err) or kern.problem_code(u_new.reshape(shape), prm):
                            u_bad, ok = u_new, False
                    if not ok and not adaptive:
                        code = kern.problem_code(u_bad.reshape(shape), prm) or 1
                        raise NonPhysicalState(describe_problem(model, u_bad.reshape(shape), code, t + h_try), t,
                                               u.reshape(shape).copy())
                    if not ok:
                        self.info["rejected"] += 1
                        h = FAC_BAD * h_try
                        rejected = True
                        continue
                    fac = SAFETY * err**-expo if err > 0 else FAC_MAX
                    if err <= 1.0 or not adaptive:
                        grow = 1.0 if rejected else FAC_MAX
                        h_next = h_try * min(grow, max(FAC_MIN, fac)) if adaptive else h
                        # a step shortened to hit t_end does not shrink the next one
                        memory["h"] = max(h_next, h) if h_try < h else h_next
                        t += h_try
                        u = u_new
                        self.info["steps"] += 1
                        break
                    self.info["rejected"] += 1
                    h = h_try * max(FAC_MIN, fac)
                    rejected = True
            state.data[:] = u.reshape(shape)
            return t_end

        return stepper
