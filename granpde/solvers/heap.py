"""Keep the C heap from shrinking and growing at every step (glibc's malloc thresholds).

A Rosenbrock step at N = 4096 allocates and frees a few MB of temporaries
(the compiled right-hand side's arrays, the Jacobian's and the solves'
work arrays; numba allocates through ``malloc``).  With glibc's dynamic
thresholds the top of the heap was given back to the kernel (``brk``) after
most steps and faulted back in at the next: on the long plug-train tube
(800 D, N = 4096) ~190 ``brk`` calls and ~85,000 page faults per second,
1.7 M faults and 3.6 s of system time in the first 20 s of physical time
(of 39 s CPU; docs/benchmarks.md, issue 17 session 4, long tube).
:func:`keep_heap` fixes both thresholds once per process:
allocations below 32 MB come from the heap, and up to 64 MB of free heap
stay mapped.  No effect (and no error) off glibc.
"""

from __future__ import annotations

import ctypes
import ctypes.util

__all__ = ["keep_heap"]

#: mallopt parameters (glibc's malloc.h)
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
#: free heap kept mapped, and the size from which malloc maps memory of its own (glibc's maximum)
TRIM_BYTES, MMAP_BYTES = 64 << 20, 32 << 20

_done: list[bool] = []


def keep_heap() -> bool:
    """Set glibc's trim and mmap thresholds (once per process); True when they are set."""
    if _done:
        return _done[0]
    ok = False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc
        mallopt = None
    if mallopt is not None:
        mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
        ok = bool(mallopt(M_MMAP_THRESHOLD, MMAP_BYTES)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_BYTES))
    _done.append(ok)
    return ok
