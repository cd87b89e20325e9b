"""scipy's BDF with its whole difference array initialised: the ``scipy-bdf`` entry of the registry.

:class:`scipy.integrate.BDF` (scipy 1.17.1, ``_ivp/bdf.py`` line 249) allocates its backward differences
``D`` with ``np.empty`` and writes rows 0 and 1 only; the first accepted step then computes
``D[order + 2] = d - D[order + 1]`` (line 416, order 1: ``D[3] = d - D[2]``) from the unwritten row 2.
The value is inert -- the step returns before the order selection reads ``D[3]``, and the next step
rewrites it -- so the solution does not depend on it; but when the recycled heap block behind ``np.empty``
happens to hold a signalling-NaN bit pattern, the subtraction raises IEEE invalid and numpy warns
"invalid value encountered in subtract" from scipy's line, now and then (the heap's history: the slow
test of ``table1/run07.toml`` and others between sessions).  Zeroing the rows removes the read of
uninitialised memory; zero is also their right initial content (the higher differences of a solution known
at one point vanish), and the steps are the same to the bit.

This reaches into scipy's private state, so it is done only when ``D`` is laid out as in scipy 1.17.1 (read;
the older releases that pyproject.toml allows, >= 1.13, not checked)
(:func:`zero_unwritten_rows`): on a scipy that stores it otherwise the solver is scipy's BDF unchanged,
never one with part of its state zeroed (tests/test_solvers.py says when scipy's own BDF stops reading the
row, so that this class can be dropped).
"""

from __future__ import annotations

import sys

import numpy as np
from scipy.integrate import BDF

__all__ = ["ZeroStartBDF", "zero_unwritten_rows"]


def zero_unwritten_rows(D, y) -> bool:
    """Set rows 2 and above of BDF's difference array ``D`` to zero if it has scipy 1.17.1's layout.

    That layout: an ndarray of shape (MAX_ORDER + 3, n) whose row 0 is the initial state ``y`` (n values).
    Anything else (a renamed, reshaped or transposed array) is left alone: zeroing "rows 2 and above" of
    another layout would zero part of the state.  Returns whether the rows were zeroed.
    """
    # scipy's private module-level MAX_ORDER, looked up where BDF lives (no import of a private path to break)
    max_order = getattr(sys.modules.get(BDF.__module__), "MAX_ORDER", None)
    y = np.asarray(y)
    if not isinstance(max_order, int) or not isinstance(D, np.ndarray) or y.ndim != 1:
        return False
    if not (D.shape == (max_order + 3, y.size) and np.array_equal(D[0], y)):
        return False
    D[2:] = 0.0
    return True


class ZeroStartBDF(BDF):
    """:class:`scipy.integrate.BDF` with the rows of its difference array ``D`` that it leaves unwritten
    (2 and above) set to zero: no read of uninitialised memory, the same solution to the bit.

    Passed to ``solve_ivp`` as ``method`` (an ``OdeSolver`` subclass), with every keyword of ``BDF``.
    On a scipy whose ``D`` is not laid out as :func:`zero_unwritten_rows` expects, plain BDF."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        zero_unwritten_rows(getattr(self, "D", None), self.y)
