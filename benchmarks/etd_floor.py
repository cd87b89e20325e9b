"""The floor of one ETDRK4 step: the transforms and block arithmetic it cannot avoid (benchmarks/work_precision.py)."""
import numpy as np
from numba import njit


@njit(cache=True)
def floor_step(wh, E2, Q, n_inverse, n_forward):
    """The transforms and block arithmetic one ETDRK4 step cannot avoid:
    per stage, n_inverse irffts (stage state and the derivatives the terms
    read), n_forward rffts (the nonlinear tendency) and one block update
    E2 w + Q N.  (The inputs are not fed back, so no values drift.)"""
    nf, nk = wh.shape
    n = 2 * (nk - 1)
    out = np.empty_like(wh)
    acc = 0.0
    for _stage in range(4):
        for i in range(n_inverse):
            x = np.fft.irfft(wh[i % nf], n)
            acc += x[0]
        for _ in range(n_forward):
            y = np.fft.rfft(x)
            acc += y[1].real
        for k in range(nk):
            for i in range(nf):
                s = 0j
                for j in range(nf):
                    s += E2[k, i, j] * wh[j, k] + Q[k, i, j] * y[k]
                out[i, k] = s
        acc += out[0, 1].real
    return acc
