"""The adaptive Rosenbrock loop (Jacobian, forcing row, tries, step control, hold) in compiled code.

Template: :func:`granpde.kernels.template` uses the text after the marker line, prefixed
(:func:`granpde.solvers.rodas4.compiled_loop_module`) with the imports of ``rodas4_try`` from its
compiled try (``templates/rodas4.py``), ``rhs_split_jacobian`` (the kernel module's ``rhs_split`` and
``jacobian_local`` in one pass, the same bits) from its analytic-Jacobian module, the closure's
``forcing_gradient`` and the
loops of :mod:`granpde.solvers.sparsity`.  The lines above the marker only name, for linters and
editors, what the generated module provides.

The loop is that of :meth:`granpde.solvers.rodas4.RosenbrockSolver.make_stepper` (the reference, in
Python, kept for the other configurations) with the same operations in the same order, so the same
states to the bit: at N = 256 the Python glue between two tries (the Jacobian's and the forcing
row's calls, the tolerances, the controller, the hold) was ~0.13 ms of a 0.62 ms step.
"""

from numba import njit

rhs_split_jacobian = rodas4_try = forcing_gradient = None  # generated: the imports named above
_csc_rmatvec = _held_shift = perturbation_rms = None

# --- template ---
@njit(cache=True)
def rodas_advance(u, t, t_end, h, max_steps, expo, safety, fac_min, fac_max, fac_bad, pert, atol, rtol, S, state_abs,
                  A, C, Mw, E, gam, prm, mult, dz, src, rest, block, data, indptr, indices,
                  pos, kind, ab, ipiv, E_val, F_val, G, Z, Sinv, E_row, E_col, F_row, F_col, kl, ku, band_index,
                  sep_index, ev, K, u_new, Zr, Lc, Uc, fptr, frow, fval, plo, sgrp, v_lo, v_hi, counts, outside):
    """Accepted steps from (u, t) towards t_end, at most ``max_steps`` of them; u (n_fields, N) in place.

    ``h``: the next step to try (the controller's).  Returns ``(status, t, h)``: 0 t_end reached,
    3 ``max_steps`` taken, 1 the step fell below 1e-14 (1 + |t|) (``counts[4]`` = 1 when the last try
    left the physical states, whose state is then in u_new), 2 a zero pivot.  ``counts`` += accepted
    steps, rejected tries, Jacobians, factorisations; ``outside[0]``: the largest Jacobian entry met
    outside the pattern.  ``max_steps < 0``: no step, f(u) into u_new (status 4; for the initial
    step-size guess, which would otherwise load the kernel module's ``rhs_split`` for one call).
    """
    nf, n = u.shape
    m = nf * n
    x = u.reshape(m)
    if max_steps < 0:
        f0, f_loc, got = rhs_split_jacobian(u, prm, mult, dz, src, rest, block, data)
        un, f0m = u_new.reshape(m), f0.reshape(m)
        for q in range(m):  # element loops: a slice assignment compiles a shape-error path (string formatting)
            un[q] = f0m[q]
        return 4, t, h
    abs_f = state_abs.copy()
    rel = rtol
    done = 0
    while t_end - t > 1e-12 * abs(t_end):
        if done >= max_steps:
            return 3, t, h
        f0, f_loc, got = rhs_split_jacobian(u, prm, mult, dz, src, rest, block, data)  # rhs_split, jacobian_local
        outside[0] = max(outside[0], abs(got))
        a, b = forcing_gradient(u, f_loc.reshape(nf, n), prm)
        g = _csc_rmatvec(indptr, indices, data, a.reshape(m)) + b.reshape(m)
        counts[2] += 1
        rejected = False
        if pert:
            amp = perturbation_rms(u, S)
            for f in range(nf):
                abs_f[f] = S[f] * (atol + rtol * amp)
            rel = 0.0
        f0r = f0.reshape(m)
        while True:
            h_try = min(h, t_end - t)
            if h_try < 1e-14 * (1.0 + abs(t)):
                return 1, t, h
            counts[3] += 1
            status, err = rodas4_try(u, f0r, h_try, A, C, Mw, E, gam, rel, abs_f, data, pos, kind, ab, ipiv, E_val,
                                     F_val, G, Z, Sinv, E_row, E_col, F_row, F_col, kl, ku, band_index, sep_index, g,
                                     ev, K, u_new, prm, mult, dz, Zr, Lc, Uc, fptr, frow, fval, plo, sgrp)
            if status == 2:
                return 2, t, h
            if status == 1:
                counts[4] = 1
                h = fac_bad * h_try
                rejected = True
            else:
                counts[4] = 0
                fac = safety * err ** -expo if err > 0 else fac_max
                if err <= 1.0:
                    h_next = h_try * min(1.0 if rejected else fac_max, max(fac_min, fac))
                    # a step shortened to hit t_end does not shrink the next one
                    h = max(h_next, h) if h_try < h else h_next
                    t += h_try
                    # the hold (SparseJacobian.hold): back onto the forcing's held mean
                    y = u_new.reshape(m)
                    mid = (0.5 * (x + y)).reshape(nf, n)
                    a2, _ = forcing_gradient(mid, mid, prm)
                    d = _held_shift(a2.reshape(m), x, y, ev)
                    if d != 0.0:
                        for q in range(v_lo, v_hi):
                            y[q] += d
                    for q in range(m):
                        x[q] = y[q]
                    counts[0] += 1
                    break
                h = h_try * max(fac_min, fac)
                rejected = True
            counts[1] += 1
        done += 1
    return 0, t, h
