"""Where a cold first run's compilation goes: numba's compile events, per function.

Usage::

    rm -rf /tmp/cold && mkdir /tmp/cold && find granpde -name '*.nb[ic]' -delete
    GRANPDE_CACHE_DIR=/tmp/cold/g NUMBA_CACHE_DIR=/tmp/cold/n \\
        python benchmarks/compile_profile.py run cases/default.toml -o /tmp/cold/o.nc --overwrite -q

The arguments are those of ``granpde`` (run in this process).  A listener on
``numba:compile`` events (``numba.core.event``) records, for every function
numba compiles, the wall time of its compilation with and without that of the
callees it compiles on the way ("inclusive", "exclusive") and the function that
called it; printed: the import time, the total, the 40 largest exclusive times
(summed over a function's signatures) and the top-level compilations in order.
"""

from __future__ import annotations

import sys
import time

T0 = time.perf_counter()

from numba.core import event

_stack: list = []
_rows: list = []


def _name(ev) -> str:
    d = ev.data.get("dispatcher")
    f = getattr(d, "py_func", None)
    return f"{f.__module__}.{f.__qualname__}" if f else str(d)


class _Listener(event.Listener):
    def on_start(self, ev):
        _stack.append([time.perf_counter(), 0.0, _name(ev)])

    def on_end(self, ev):
        t0, child, me = _stack.pop()
        dt = time.perf_counter() - t0
        if _stack:
            _stack[-1][1] += dt
        _rows.append((me, _stack[-1][2] if _stack else "", dt - child, dt, time.perf_counter() - T0))


def main(argv) -> int:
    listener = _Listener()
    event.register("numba:compile", listener)
    try:
        from granpde.cli import main as granpde_main

        t1 = time.perf_counter()
        print(f"imports {t1 - T0:.2f} s", flush=True)
        code = granpde_main(argv)
        t2 = time.perf_counter()
    finally:  # a caller's process (a test) keeps no listener
        event.unregister("numba:compile", listener)
    print(f"granpde {t2 - t1:.2f} s, of it compiling {sum(r[2] for r in _rows):.2f} s ({len(_rows)} compilations)")
    agg: dict = {}
    for me, parent, excl, incl, _ in _rows:
        a = agg.setdefault(me, [0.0, 0.0, 0, set()])
        a[0] += excl
        a[1] += incl
        a[2] += 1
        a[3].add(parent.rsplit(".", 1)[-1])
    print("exclusive inclusive count function <- callers")
    for me, (excl, incl, n, parents) in sorted(agg.items(), key=lambda kv: -kv[1][0])[:40]:
        print(f"{excl:6.2f} {incl:6.2f} x{n} {me[-70:]}  <- {','.join(sorted(parents))[:60]}")
    print("top level (inclusive, finished at):")
    for me, parent, _, incl, t in _rows:
        if not parent:
            print(f"  {incl:6.2f} s at {t:6.2f} s  {me}")
    return code


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
