"""Running a sweep on dask.distributed: one task per run, each record written at once.

Layout of a sweep directory ``DIR``::

    DIR/sweep.nc           the results Dataset (granpde.sweep.results), rewritten at the end
    DIR/runs/ID.json       one record per finished run (status, message, diagnostics, timings; strict JSON,
                           a NaN diagnostic written as null and read back as NaN: read_records)
    DIR/runs/ID.nc         the run file itself when ``keep.runs = true``

``ID`` is :func:`granpde.sweep.spec.run_hash` of the run's validated case:
``--resume`` skips every run whose record says ``complete`` or ``stopped``
(a physical outcome that a rerun would repeat) and runs the rest, including
``failed`` ones (an exception or a worker that died too often).

The client writes the records (workers only need a shared file system when
run files are kept).  A run's task catches everything the run can raise and
returns a record, so dask's own retry budget is spent only on workers that
die: the scheduler reschedules the run of a lost worker up to
``distributed.scheduler.allowed-failures`` times (``[run] retries`` on the
LocalCluster this module starts) and the record counts those retries.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..jsonio import nan_for_null, read_json, write_json
from ..parameters import CaseError
from .spec import SweepSpec

__all__ = ["run_sweep", "run_task", "warm_task", "open_client", "SweepRun", "DONE", "read_records"]

#: statuses of a record that --resume does not recompute
DONE = ("complete", "stopped")
#: the sections whose values shape the compiled code (one warm-up per distinct combination)
_STRUCTURE = ("closure", "terms", "numerics", "forcing")


#: HDF5 (under netCDF4) is not thread-safe: one run file written at a time per process
_NETCDF_LOCK = threading.Lock()


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


# ----------------------------------------------------------------- the tasks
def _case(payload):
    from ..case import Case

    case = Case(payload["values"], text=payload["text"], name=payload["name"])
    # the overrides it was made with ([set], the point's values): the run file's ``overrides`` attribute
    case.overrides = dict(payload.get("overrides") or {})
    return case


def _payload(case) -> dict:
    """What a task needs to rebuild ``case`` in a worker (:func:`_case`), and the command that runs the sweep
    (the ``history`` of a kept run file)."""
    from .._version import command_line

    return {"values": case.as_dict(), "text": case.text, "name": case.name, "overrides": dict(case.overrides),
            "command": command_line()}


def _prime(case) -> None:
    """One step of ``case``: numba compiles lazily, at the first call, so this is
    what loads the kernels and solver loops (or compiles them on a cold cache)."""
    from ..run import RunStopped, simulate

    tau = 1e-9 * case.output.t_end
    try:
        simulate(case.with_overrides({"output.t_end": tau, "output.interval": tau}))
    except RunStopped:  # a first step that fails is the real run's business
        pass


def warm_task(payload: dict) -> dict:
    """Compile (or load from the on-disk numba cache) what every run of this
    structure uses; returns the time it took and the worker's process id."""
    start = time.perf_counter()
    _prime(_case(payload))
    return {"compile_s": time.perf_counter() - start, "pid": os.getpid()}


def _linear_prediction(case, kD, discrete) -> dict:
    from .. import linear

    k = kD / case.D
    best = linear.fastest_mode(case, k, discrete)
    bands = linear.unstable_band(case, k, discrete)
    out = {
        "linear_growth_rate": best["growth"],
        "linear_wavelength_over_D": best["wavelength"] / case.D,
        "linear_celerity": best["celerity"],
        "linear_at_long_wave_end": bool(best["at_long_wave_end"]),
        "band_kD_low": bands[0][0] * case.D if bands else float("nan"),
        "band_kD_high": bands[-1][1] * case.D if bands else float("nan"),
        "n_bands": len(bands),
    }
    return out


def run_diagnostics(ds, last: float) -> dict:
    """The per-run diagnostics of a run Dataset (plug statistics and growth)."""
    import numpy as np

    from ..analysis import plugs

    s = plugs.summary(ds, last=last)
    out = {key: s[key] for key in ("wavelength_over_D", "celerity", "amplitude", "n_plugs", "t_final")}
    out["saturated"] = bool(s["saturated"])
    out["celerity_over_v0"] = s.get("celerity_over_v0", float("nan"))
    out["pattern"] = bool(s["pattern"])
    if not out["pattern"]:
        # as granpde plugs: without a pattern no wavelength or celerity (they were inf and 0, of a flat profile)
        for key in ("wavelength_over_D", "celerity", "celerity_over_v0"):
            out[key] = float("nan")
    out["growth_rate"] = plugs.growth_rate(ds)
    try:  # the strongest Fourier mode's own exponential fit, in the linear regime
        # (an exactly uniform run has a zero amplitude: its log is -inf and the fit NaN, recorded as such)
        with np.errstate(divide="ignore", invalid="ignore"):
            dominant = plugs.mode_growth(ds, modes=1)["modes"][0]
    except ValueError:  # fewer than 4 stored times
        return out
    out["dominant_mode"] = dominant["m"]
    out["dominant_mode_growth_rate"] = dominant["growth"]
    out["dominant_mode_celerity"] = dominant["celerity"]
    out["dominant_mode_linear_growth_rate"] = dominant.get("growth_semidiscrete", float("nan"))
    return out


def run_task(payload: dict) -> dict:
    """One run of a sweep (a dask task): simulate, analyse, return the record.

    Parameters
    ----------
    payload : dict
        ``values``, ``text``, ``name`` of the validated case, ``run_id``,
        ``run_file`` (path or None), ``last`` (diagnostics window), ``kD``,
        ``discrete`` (linear prediction).

    Returns
    -------
    dict
        ``status`` (complete / stopped / failed / interrupted), ``message``,
        ``diagnostics``, ``timing`` (``setup_s``: one step of the case, i.e.
        kernel compile or cache load on a worker's first run; ``run_s``: the
        run; ``diagnostics_s``), ``worker``.
    """
    import socket
    import traceback

    import numpy as np

    t0 = time.perf_counter()
    rec: dict[str, Any] = {"run_id": payload["run_id"], "started": _now(), "t_started": time.time(), "pid": os.getpid(),
                           "host": socket.gethostname(), "diagnostics": {}, "timing": {}}
    try:
        from distributed import get_worker

        rec["worker"] = get_worker().address
    except (ImportError, ValueError):
        rec["worker"] = None
    try:
        from .._version import use_command_line
        from ..run import RunStopped, simulate

        if payload.get("command"):  # a worker of an existing cluster: its own argv is "dask worker ..."
            use_command_line(payload["command"])
        case = _case(payload)
        _prime(case)  # compile or load the kernels: timed apart from the run
        t1 = time.perf_counter()
        rec["timing"]["setup_s"] = t1 - t0
        run_file = payload.get("run_file")
        try:
            # a worker with several threads would otherwise write two files at once
            with _NETCDF_LOCK if run_file else contextlib.nullcontext():
                ds = simulate(case, output=run_file, overwrite=True)
            rec["status"], rec["message"] = "complete", "reached t_end"
        except RunStopped as err:
            ds = err.dataset
            rec["status"] = "interrupted" if err.status == "interrupted" else "stopped"
            if err.status == "stopped" and isinstance(err.cause, (MemoryError, OSError)):
                # the machine's outcome (out of memory, a full disk), not the run's: failed, so --resume runs it again
                rec["status"] = "failed"
            rec["message"] = str(err)
        t2 = time.perf_counter()
        rec["timing"]["run_s"] = t2 - t1
        if ds is not None:
            rec["timing"]["solve_s"] = float(ds.attrs.get("wall_time_s", float("nan")))
        if ds is not None and ds.sizes.get("time", 0) >= 3:
            try:
                rec["diagnostics"] = run_diagnostics(ds, payload["last"])
            except Exception as err:  # a degenerate run: keep its status, say why there is no diagnostic
                rec["message"] += f"; diagnostics failed: {type(err).__name__}: {err}"
        elif ds is not None:
            rec["message"] += f"; no diagnostics ({ds.sizes.get('time', 0)} stored times)"
        if payload.get("linear_prediction", True):
            rec["diagnostics"].update(_linear_prediction(case, np.asarray(payload["kD"]), payload["discrete"]))
        rec["timing"]["diagnostics_s"] = time.perf_counter() - t2
    except Exception as err:  # anything else: this run failed, the others go on
        rec["status"] = "failed"
        rec["message"] = f"{type(err).__name__}: {err}"
        rec["traceback"] = traceback.format_exc(limit=8)
    rec["timing"]["total_s"] = time.perf_counter() - t0
    rec["finished"], rec["t_finished"] = _now(), time.time()
    return rec


# ------------------------------------------------------------------ clients
#: a cluster's HTTP servers (health and metrics routes; no dashboard) on ephemeral ports of 127.0.0.1.  Left to
#: distributed, the scheduler's takes the fixed port 8787 (a second sweep on the machine then warns and moves),
#: and an in-process cluster's bind every address of the machine (0.0.0.0, ::).  For ``LocalCluster`` and
#: ``Client(processes=False, ...)``.
LOCAL_ONLY = {"dashboard_address": "127.0.0.1:0", "worker_dashboard_address": "127.0.0.1:0",
              "scheduler_kwargs": {"dashboard": False}}


def open_client(scheduler: str | None = None, workers: int | None = None, retries: int = 2):
    """A dask client and the cluster it started (None for an existing scheduler).

    Parameters
    ----------
    scheduler : str, optional
        ``tcp://host:port`` of a running scheduler, or the path of its
        scheduler file (``dask scheduler --scheduler-file``).  Default: a
        LocalCluster of worker processes on 127.0.0.1.
    workers : int, optional
        LocalCluster size (default: the cores this process may use).
    retries : int
        LocalCluster only: how often a run whose worker died is rescheduled.
    """
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        if workers is not None:
            raise CaseError("--workers: the workers of an existing scheduler are its own (drop --workers)")
        try:
            if os.path.isfile(scheduler):
                return Client(scheduler_file=scheduler, timeout="20s"), None
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError, ValueError) as err:
            raise CaseError(f"--scheduler: cannot connect to {scheduler} ({err})") from None
    n = workers if workers is not None else len(os.sched_getaffinity(0))
    if n < 1:
        raise CaseError(f"--workers: must be >= 1, got {n}")
    # one run per worker at a time: a second run queued on a busy worker would
    # wait there while another worker idles (runs are long and uneven)
    with dask.config.set({"distributed.scheduler.allowed-failures": retries,
                          "distributed.scheduler.worker-saturation": 1.0}):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                               scheduler_port=0, silence_logs=40, **LOCAL_ONLY)
    return Client(cluster), cluster


def _suspicious(client, key: str) -> int | None:
    """How often the scheduler saw a worker die while it ran ``key``."""

    def count(dask_scheduler, key=key):  # nested: pickled by value, the scheduler needs no granpde
        ts = dask_scheduler.tasks.get(key)
        return None if ts is None else ts.suspicious

    try:
        return client.run_on_scheduler(count)
    except Exception:  # the scheduler refuses run_on_scheduler: the count is unknown
        return None


# ------------------------------------------------------------------ records
#: the parts of a record that hold only numbers: a null there (a NaN or infinity, written as null) reads as NaN
NUMBER_PARTS = ("diagnostics", "timing")


def read_records(out_dir: Path) -> dict[str, dict]:
    """Every run record in ``DIR/runs`` by run id (unreadable ones skipped).

    The records are strict JSON (:func:`_write_json`: a NaN diagnostic is null); a null in their
    :data:`NUMBER_PARTS` reads as NaN.  A record written before (with the tokens ``NaN``, ``Infinity``)
    reads as it did, so an old sweep directory resumes.
    """
    out = {}
    for path in sorted((Path(out_dir) / "runs").glob("*.json")):
        try:
            rec = read_json(path, null_as_nan=False)
        except (OSError, ValueError):
            continue
        if isinstance(rec, dict) and "run_id" in rec:
            for part in NUMBER_PARTS:
                if isinstance(rec.get(part), dict):
                    rec[part] = nan_for_null(rec[part])
            out[rec["run_id"]] = rec
    return out


def _write_json(path: Path, data: dict) -> None:
    """A record as strict JSON (NaN and infinities as null), atomically (:func:`granpde.jsonio.write_json`)."""
    write_json(path, data, indent=1, default=float)


@dataclass
class SweepRun:
    """What a sweep did: the Dataset, the records, and the counts."""

    dataset: Any
    records: dict[str, dict]
    path: Path | None
    computed: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    warmup: list[dict] = field(default_factory=list)
    loads: list[dict] = field(default_factory=list)
    wall_s: float = 0.0
    interrupted: bool = False


class Progress:
    """A tqdm bar over runs on a terminal; a line every ``interval`` s otherwise."""

    def __init__(self, total: int, stream=None, interval: float = 10.0, enabled: bool = True):
        self.total, self.interval, self.enabled = total, interval, enabled
        self.stream = stream or sys.stderr
        self.done = self.failed = self.running = 0
        self.t0 = self.last = time.perf_counter()
        self.bar = None
        self.printed = None
        if enabled and hasattr(self.stream, "isatty") and self.stream.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="run", file=self.stream, dynamic_ncols=True)

    def update(self, done: int, failed: int, running: int, force: bool = False) -> None:
        if not self.enabled:
            return
        new = done + failed - self.done - self.failed
        self.done, self.failed, self.running = done, failed, running
        if self.bar is not None:
            self.bar.set_postfix_str(f"done {done}, failed {failed}, running {running}", refresh=False)
            self.bar.update(new)
            return
        now = time.perf_counter()
        state = (done, failed, running)
        if (force and state != self.printed) or now - self.last >= self.interval:
            self.last, self.printed = now, state
            print(f"sweep: {done + failed}/{self.total} runs finished ({failed} failed), {running} running, "
                  f"{now - self.t0:.0f} s", file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


#: what a run's record depends on besides its case (:func:`diagnostics_settings`), and the sweep-file key of each
SETTING_KEYS = {"last": "run.last", "linear_prediction": "run.linear_prediction", "kD": "linear.kD",
                "discrete": "linear.discrete"}


def diagnostics_settings(spec: SweepSpec) -> dict:
    """The sweep-file settings a run's diagnostics are computed with (not in its run id, which is the case's):
    ``[run] last``, ``linear_prediction`` and ``[linear]`` (``kD`` as a digest of its values).  Stored in every
    record; ``--resume`` refuses records made with others."""
    import hashlib

    import numpy as np

    kD = np.ascontiguousarray(spec.kD, dtype=float)
    return {"last": float(spec.last), "linear_prediction": bool(spec.linear_prediction),
            "kD": hashlib.sha256(kD.tobytes()).hexdigest()[:16], "discrete": bool(spec.discrete)}


def _prepare_dir(out_dir: Path, resume: bool, overwrite: bool) -> None:
    runs = out_dir / "runs"
    if out_dir.exists() and not out_dir.is_dir():
        raise CaseError(f"-o {out_dir}: exists and is not a directory")
    if runs.exists() and any(runs.iterdir()) and not (resume or overwrite):
        raise CaseError(f"-o {out_dir}: holds a sweep already (--resume to continue it, --overwrite to start again)")
    if overwrite and not resume:
        shutil.rmtree(runs, ignore_errors=True)
        (out_dir / "sweep.nc").unlink(missing_ok=True)
    runs.mkdir(parents=True, exist_ok=True)


def _structure(case) -> str:
    d = case.as_dict()
    return json.dumps({s: d[s] for s in _STRUCTURE} | {"solver": d["solver"]["name"]}, sort_keys=True)


def run_sweep(spec: SweepSpec, out_dir, *, client=None, scheduler: str | None = None, workers: int | None = None,
              resume: bool = False, overwrite: bool = False, progress: bool = True, interval: float = 10.0,
              stream=None, on_record: Callable[[dict], None] | None = None) -> SweepRun:
    """Run every point of a sweep as a dask task and write ``DIR/sweep.nc``.

    Parameters
    ----------
    spec : SweepSpec
        From :func:`granpde.sweep.load_sweep`.
    out_dir : str or Path
        The sweep directory (records in ``runs/``, results in ``sweep.nc``).
    client : distributed.Client, optional
        Use this client (its cluster is left running).  Otherwise one is
        opened from ``scheduler`` / ``workers`` (:func:`open_client`) and
        closed at the end.
    resume : bool
        Skip the runs whose record in ``DIR/runs`` is complete or stopped.
    overwrite : bool
        Delete the records of an earlier sweep in ``DIR`` first.
    progress, interval, stream
        Progress bar on a terminal, else a line every ``interval`` s.
    on_record : callable, optional
        Called with each record as soon as it is written.

    Returns
    -------
    SweepRun
        ``dataset`` (also in ``DIR/sweep.nc``), ``records`` by run id,
        ``computed`` and ``skipped`` run ids, ``counts`` by status.

    Notes
    -----
    On KeyboardInterrupt (Ctrl-C; the CLI turns SIGTERM into one) the
    pending runs are cancelled, ``sweep.nc`` is written with them as
    ``pending`` and the exception propagates: every finished record stays.
    """
    import numpy as np
    from distributed import wait

    from .results import sweep_dataset, write_dataset

    t_start = time.perf_counter()
    out_dir = Path(out_dir)
    _prepare_dir(out_dir, resume, overwrite)
    points = spec.points()
    done = {rid: r for rid, r in read_records(out_dir).items() if r.get("status") in DONE} if resume else {}
    settings = diagnostics_settings(spec)
    ids = {p.run_id for p in points}
    for rid, rec in done.items():
        old = rec.get("settings")  # (records from before session 13 carry none: taken as they are)
        if rid in ids and old is not None and old != settings:
            key = next(k for k in settings if old.get(k) != settings[k])
            raise CaseError(
                f"{SETTING_KEYS[key]}: the records in {out_dir / 'runs'} were analysed with {old.get(key)!r}, this sweep "
                f"file gives {settings[key]!r}; --resume would mix the two in sweep.nc (give the same value, or "
                f"--overwrite to run every point again)")
    todo: dict[str, Any] = {}
    for p in points:
        if p.case is not None and p.run_id not in done and p.run_id not in todo:
            todo[p.run_id] = p.case
    records: dict[str, dict] = dict(done)
    result = SweepRun(dataset=None, records=records, path=out_dir / "sweep.nc",
                      skipped=sorted({p.run_id for p in points if p.run_id in done}))
    own = client is None
    cluster = None
    bar = None
    futures: dict[Any, str] = {}
    try:
        if todo:
            if own:
                client, cluster = open_client(scheduler, workers, spec.retries)
            # one task per distinct code structure first: the kernels are compiled
            # once into the on-disk cache, and every run after that loads them
            warm = {}
            for case in todo.values():
                key = _structure(case)
                if key not in warm:
                    payload = _payload(case)
                    warm[key] = client.submit(warm_task, payload, key=f"granpde-warm-{len(warm)}-{time.time_ns()}",
                                              pure=False)
            if progress:
                print(f"sweep: {len(todo)} runs to do ({len(result.skipped)} already done); "
                      f"loading or compiling the kernels ({len(warm)} structure(s))", file=stream or sys.stderr,
                      flush=True)
            wait(list(warm.values()))
            # then every worker loads them (in parallel, from the cache) before the
            # runs start, so that no run waits on a cold worker
            payloads = {key: _payload(c) for key, c in ((_structure(c), c) for c in todo.values())}
            load = [client.submit(warm_task, payload, key=f"granpde-load-{i}-{j}-{time.time_ns()}", pure=False,
                                  workers=[address], allow_other_workers=False)
                    for i, address in enumerate(client.nthreads()) for j, payload in enumerate(payloads.values())]
            wait(load)
            result.warmup = [f.result() for f in warm.values() if f.status == "finished"]
            result.loads = [f.result() for f in load if f.status == "finished"]
            for rid, case in todo.items():
                payload = {**_payload(case), "run_id": rid,
                           "run_file": str((out_dir / "runs" / f"{rid}.nc").resolve()) if spec.keep_runs else None,
                           "last": spec.last, "kD": np.asarray(spec.kD).tolist(), "discrete": spec.discrete,
                           "linear_prediction": spec.linear_prediction}
                fut = client.submit(run_task, payload, key=f"granpde-run-{rid}", pure=False)
                futures[fut] = rid
            bar = Progress(len(todo), stream, interval, progress)
            n_ok = n_bad = 0
            pending = set(futures)
            # the number running is at most the number of worker threads: asking the
            # scheduler which task runs where costs a round trip that a loaded machine
            # can stretch to minutes
            threads = sum(client.nthreads().values()) or 1
            while pending:
                try:
                    finished, pending = wait(pending, timeout=min(1.0, interval), return_when="FIRST_COMPLETED")
                except TimeoutError:
                    finished = set()
                for fut in finished:
                    rid = futures[fut]
                    rec = _collect(client, fut, rid)
                    if rec["status"] == "interrupted":  # a worker's run stopped by a signal: not a result
                        continue
                    rec["settings"] = settings
                    _write_json(out_dir / "runs" / f"{rid}.json", rec)
                    records[rid] = rec
                    result.computed.append(rid)
                    if rec["status"] in DONE:
                        n_ok += 1
                    else:
                        n_bad += 1
                    if on_record is not None:
                        on_record(rec)
                    fut.release()
                bar.update(n_ok, n_bad, min(len(pending), threads))
            bar.update(n_ok, n_bad, 0, force=True)
    except KeyboardInterrupt:
        result.interrupted = True
        if futures and client is not None:
            try:
                client.cancel(list(futures))
            except Exception:
                pass
        raise
    finally:
        if bar is not None:
            bar.close()
        try:
            if own and client is not None:
                client.close()
                if cluster is not None:
                    cluster.close()
        finally:
            # also when a Ctrl-C or SIGTERM comes while the cluster closes (seconds): every record is in, and
            # sweep.nc was lost with them
            result.wall_s = time.perf_counter() - t_start
            result.dataset = sweep_dataset(spec, points, records, mode="full", wall_s=result.wall_s,
                                           interrupted=result.interrupted)
            write_dataset(result.dataset, result.path)
            result.counts = {s: int((result.dataset["status"].values == s).sum())
                             for s in ("complete", "stopped", "failed", "invalid", "pending")}
    return result


def _collect(client, fut, rid: str) -> dict:
    """The record of a finished future; a task that raised (worker died too often) becomes ``failed``."""
    retries = _suspicious(client, fut.key)
    if fut.status == "finished":
        rec = fut.result()
    else:
        try:
            exc = fut.exception()
        except Exception as err:  # cancelled
            exc = err
        name = type(exc).__name__
        msg = f"{name}: {exc}"
        if name == "KilledWorker":
            msg = f"worker died while running it, {retries if retries is not None else 'several'} times (KilledWorker)"
        rec = {"run_id": rid, "status": "failed", "message": msg, "diagnostics": {}, "timing": {},
               "finished": _now()}
    rec["retries"] = retries if retries is not None else -1
    return rec
