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
"""

from __future__ import annotations

from scipy.integrate import BDF

__all__ = ["ZeroStartBDF"]


class ZeroStartBDF(BDF):
    """:class:`scipy.integrate.BDF` with the rows of its difference array ``D`` that it leaves unwritten
    (2 and above) set to zero: no read of uninitialised memory, the same solution to the bit.

    Passed to ``solve_ivp`` as ``method`` (an ``OdeSolver`` subclass), with every keyword of ``BDF``."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.D[2:] = 0.0
