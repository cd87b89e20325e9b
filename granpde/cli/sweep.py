"""``granpde sweep SWEEP.toml``: a parameter sweep on dask.distributed (:mod:`granpde.sweep`, docs/sweeps.md).

Exit status: 0 every point complete, 1 some point stopped, failed or was
invalid (each recorded with its message), 2 a bad sweep file or option,
130 interrupted (every finished run stays on disk: ``--resume``).
"""

from __future__ import annotations

import math
import signal
import sys
from pathlib import Path

from ..parameters import CaseError
from .common import add_json_argument, check_seconds, print_json

#: printed as a table up to this many points
_TABLE_MAX = 60


def _sigterm(signum, frame):
    raise KeyboardInterrupt("SIGTERM")


def _table(ds, columns: list[str]) -> str:
    """One line per point: the sweep coordinates, status and the chosen diagnostics."""
    import numpy as np

    dims = list(ds["status"].dims)
    coords = []
    for d in dims:
        names = [c for c in ds.coords if ds[c].dims == (d,)]
        coords += [n for n in names if n != d] or [d]
    head = coords + ["status"] + columns
    rows = [head]
    for idx in np.ndindex(*ds["status"].shape):
        sel = dict(zip(dims, idx))
        point = ds.isel(sel)
        row = []
        for c in coords:
            v = point[c].values.item()
            row.append(f"{v:.4g}" if isinstance(v, float) else str(v))
        row.append(str(point["status"].values.item()))
        for c in columns:
            v = float(point[c].values)
            row.append("-" if math.isnan(v) else f"{v:.4g}")
        rows.append(row)
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    return "\n".join("  ".join(cell.rjust(w) for cell, w in zip(r, widths)) for r in rows)


def cmd_sweep(args) -> int:
    from ..sweep import linear_sweep, load_sweep, run_sweep

    spec = load_sweep(args.sweep)
    out = Path(args.output) if args.output else Path(f"{spec.name}_{'linear' if args.linear else 'sweep'}")
    if args.workers is not None and args.workers < 1:
        raise CaseError(f"--workers: must be >= 1, got {args.workers}")
    check_seconds("--progress-interval", args.progress_interval)
    previous = signal.signal(signal.SIGTERM, _sigterm)
    try:
        if args.linear:
            if args.resume:
                raise CaseError("--resume: a --linear sweep takes seconds; run it again")
            client = cluster = None
            if args.scheduler or args.workers:
                from ..sweep import open_client

                client, cluster = open_client(args.scheduler, args.workers, spec.retries)
            try:
                ds = linear_sweep(spec, out, client=client)
            finally:
                if client is not None:
                    client.close()
                if cluster is not None:
                    cluster.close()
            counts = {s: int(ds.attrs[f"n_{s}"]) for s in ("complete", "failed", "invalid")}
            columns = ["wavelength_over_D", "growth_rate", "celerity", "band_kD_low", "band_kD_high"]
            summary = {"sweep": str(args.sweep), "mode": "linear", "points": spec.size, "counts": counts,
                       "wall_s": float(ds.attrs["wall_time_s"]), "output": str(out / "sweep.nc")}
        else:
            res = run_sweep(spec, out, scheduler=args.scheduler, workers=args.workers, resume=args.resume,
                            overwrite=args.overwrite, progress=not args.quiet, interval=args.progress_interval)
            ds, counts = res.dataset, res.counts
            columns = ["wavelength_over_D", "celerity", "saturated", "amplitude", "growth_rate",
                       "linear_wavelength_over_D"]
            setup = [float(r["timing"].get("setup_s", math.nan)) for r in (res.records[i] for i in res.computed)]
            runs = [float(r["timing"].get("run_s", math.nan)) for r in (res.records[i] for i in res.computed)]
            summary = {"sweep": str(args.sweep), "mode": "full", "points": spec.size, "counts": counts,
                       "computed": len(res.computed), "skipped": len(res.skipped), "wall_s": res.wall_s,
                       "warmup_s": [w["compile_s"] for w in res.warmup],
                       "worker_load_s": [w["compile_s"] for w in res.loads],
                       "setup_s_max": max(setup, default=math.nan), "run_s_mean": sum(runs) / len(runs) if runs else math.nan,
                       "output": str(res.path)}
    except KeyboardInterrupt:
        print(f"granpde: sweep interrupted; finished runs are in {out / 'runs'} (continue with --resume)",
              file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    if args.json:
        print_json(summary, indent=1, default=float)
    else:
        if spec.size <= _TABLE_MAX:
            print(_table(ds, columns))
        line = ", ".join(f"{n} {s}" for s, n in counts.items() if n)
        extra = f"; {summary['computed']} computed, {summary['skipped']} already done" if not args.linear else ""
        print(f"{spec.size} points: {line}{extra}; {summary['wall_s']:.1f} s; wrote {summary['output']}")
    bad = sum(n for s, n in counts.items() if s != "complete")
    return 1 if bad else 0


def add_parser(sub):
    p = sub.add_parser("sweep", help="a parameter sweep: every point a run (dask), results in DIR/sweep.nc")
    p.add_argument("sweep", help="TOML sweep file (docs/sweeps.md)")
    p.add_argument("-o", "--output", metavar="DIR", help="sweep directory (default: SWEEP_sweep or SWEEP_linear)")
    p.add_argument("--workers", type=int, help="LocalCluster worker processes (default: the machine's cores)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="an existing dask scheduler: tcp://host:port or its scheduler file")
    # the two contradict each other (keep what is done / discard it): argparse refuses them together
    again = p.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true", help="skip the runs already done in DIR, run the rest")
    again.add_argument("--overwrite", action="store_true", help="discard an earlier sweep in DIR")
    p.add_argument("--linear", action="store_true", help="linear theory only (unstable band, fastest mode)")
    add_json_argument(p, "print a JSON summary")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    p.add_argument("--progress-interval", type=float, default=10.0, metavar="S",
                   help="seconds between progress lines when stderr is not a terminal (default 10)")
    p.set_defaults(func=cmd_sweep)
