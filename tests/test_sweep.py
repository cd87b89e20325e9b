"""Sweeps (granpde.sweep, granpde sweep): sweep files, points, runs on dask, records, resume.

The fast tests run on an in-process dask cluster (threads); the ones that
start worker processes (a 2-worker LocalCluster, ``dask scheduler`` and
``dask worker`` as separate processes, a worker killed mid-run, Ctrl-C in a
pty then ``--resume``) are marked slow.
"""

from __future__ import annotations

import json
import math
import signal
import textwrap

import numpy as np
import pytest

from granpde import linear, load_case
from granpde.cli import main
from granpde.parameters import CaseError
from granpde.sweep import linear_sweep, parse_sweep, read_records, run_hash, run_sweep
from granpde.sweep.engine import LOCAL_ONLY, open_client

from .conftest import CASES
from .test_cf import tables  # noqa: F401  (a fixture: the CF checkers' tables)

#: a cheap scene: the paper's model on 32 points, 4 ms; linear prediction on 40 wavenumbers
SMALL = f"""
base = "{CASES / 'default.toml'}"
[set]
"domain.points" = 32
"output.t_end" = 0.004
"output.interval" = 0.001
[linear]
kD = {{ start = 0.05, stop = 8.0, num = 40 }}
"""


def spec_of(extra: str, base: str = SMALL):
    return parse_sweep(textwrap.dedent(base) + textwrap.dedent(extra))


# ---------------------------------------------------------------- sweep files
@pytest.mark.parametrize(
    "extra, key",
    [
        ("!colour = 1\n[axes]\n'physics.gravity' = [9.8]", "colour: unknown key (allowed: base,"),
        ("[axes]\n'physics.nope' = [1.0]", "axes.physics.nope: unknown key"),
        ("[axes]\n'nosection.x' = [1.0]", "axes.nosection.x: unknown section"),
        ("[axes]\n'physics.gravity' = { start = 1.0, stop = 2.0 }", "axes.physics.gravity.num: missing"),
        ("[axes]\n'physics.gravity' = { start = 1.0, stop = 2.0, num = 3, step = 1 }", "axes.physics.gravity.step: unknown key"),
        ("[axes]\n'physics.gravity' = { start = -1.0, stop = 2.0, num = 3, scale = 'log' }", "axes.physics.gravity: scale = log"),
        ("[axes]\n'physics.gravity' = []", "axes.physics.gravity: empty list"),
        ("[axes]\n'physics.gravity' = 9.8", "axes.physics.gravity: expected a list"),
        ("[axes]\n'physics.gravity' = [9.8, 'x']", "axes.physics.gravity: values of mixed types"),
        ("[zip.run]\n'physics.gravity' = [1.0, 2.0]\n'physics.compactness' = [0.5]", "zip.run.physics.compactness: has 1 values"),
        ("[axes]\n'physics.gravity' = [9.8]\n[zip.run]\n'physics.gravity' = [1.0]", "zip.run.physics.gravity: also in axes"),
        ("[axes]\n'domain.points' = [32, 64]", "axes.domain.points: also in [set]"),
        ("[axes]\n'physics.gravity' = [9.8]\n[keep]\nruns = 'yes'", "keep.runs: expected true or false"),
        ("[axes]\n'physics.gravity' = [9.8]\n[keep]\nfiles = true", "keep.files: unknown key"),
        ("[axes]\n'physics.gravity' = [9.8]\n[run]\nretries = -1", "run.retries"),
        ("![set]\n'physics.compactness' = 2.0\n[axes]\n'physics.gravity' = [9.8]", "set.physics.compactness: must lie in (0, 1)"),
        ("!base = 'no/such/case.toml'\n[axes]\n'physics.gravity' = [9.8]", "base: no case file 'no/such/case.toml'"),
        ("", "axes: no axis and no zip group"),
        # an axis is the file's coordinate variable, which CF requires to be monotonic (cfchecks: "co-ordinate
        # variable not monotonic"); a repeated value also makes two points one run
        ("[axes]\n'physics.gravity' = [9.8, 1.0, 5.0]", "axes.physics.gravity: values must be strictly increasing or decreasing"),
        ("[axes]\n'physics.gravity' = [9.8, 9.8]", "axes.physics.gravity: values must be strictly increasing"),
        ("[axes]\n'physics.gravity' = { start = 1.0, stop = 1.0, num = 3 }", "axes.physics.gravity: values must be strictly"),
        ("[axes]\n'terms.compression' = [true, true]", "axes.terms.compression: values must be strictly"),
    ],
)
def test_bad_sweep_file_names_the_key(extra, key):
    # "!...": the whole file after the base line (top-level keys, [set])
    text = extra[1:] if extra.startswith("!") else extra
    base = f'base = "{CASES / "default.toml"}"\n' if extra.startswith("!") and "base =" not in extra else ("" if extra.startswith("!") else SMALL)
    with pytest.raises(CaseError) as err:
        spec_of(text, base=base)
    assert key in str(err.value)


def test_axis_orders_that_make_a_coordinate_are_accepted():
    """Decreasing axes, strings in any order (stored as an index) and zip groups in any order (indexed 0..n-1)."""
    spec = spec_of("[axes]\n'physics.gravity' = [9.8, 5.0]\n'solver.name' = ['rk4', 'euler']\n"
                   "[zip.run]\n'physics.mass_flow_rate' = [5e-3, 3e-3, 5e-3]\n")
    assert spec.shape == (2, 2, 3)


def test_regime_map_axes_must_be_monotonic(tmp_path):
    from granpde.analysis.regime import load_axes

    path = tmp_path / "axes.toml"
    path.write_text("[axes]\n'physics.mass_flow_rate' = [3e-3, 1e-3, 2e-3]\n")
    with pytest.raises(CaseError, match=r"axes.physics.mass_flow_rate: values must be strictly increasing"):
        load_axes(path)
    path.write_text("[axes]\n'physics.mass_flow_rate' = [3e-3, 2e-3]\n")
    assert load_axes(path) == {"physics.mass_flow_rate": [3e-3, 2e-3]}


def test_bad_sweep_file_on_the_command_line(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(textwrap.dedent(SMALL) + "[zip.pair]\n'physics.gravity' = [1.0, 2.0]\n'physics.compactness' = [0.5]\n")
    assert main(["sweep", str(path), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "zip.pair.physics.compactness" in err and str(path) in err
    assert not (tmp_path / "out").exists()  # nothing ran


def test_points_outer_product_zip_and_ranges():
    spec = spec_of("""
        [axes]
        "physics.mass_flow_rate" = [3e-3, 5e-3, 7e-3]
        "physics.compactness" = { start = 0.5, stop = 0.6, num = 3, scale = "log" }
        [zip.grains]
        "physics.grain_diameter" = [1e-4, 2e-4]
        "physics.tube_diameter" = [3e-3, 1e-2]
    """)
    assert [d.name for d in spec.dims] == ["mass_flow_rate", "compactness", "grains"]
    assert spec.shape == (3, 3, 2) and spec.size == 18
    np.testing.assert_allclose(spec.dims[1].values["physics.compactness"], [0.5, math.sqrt(0.5 * 0.6), 0.6], rtol=1e-15)
    points = spec.points()
    p = points[np.ravel_multi_index((2, 1, 1), spec.shape)]
    assert p.index == (2, 1, 1)
    assert p.case.physics.mass_flow_rate == 7e-3 and p.case.physics.grain_diameter == 2e-4
    assert p.case.physics.tube_diameter == 1e-2 and p.case.domain.points == 32  # [set] kept
    assert len({q.run_id for q in points}) == 18


def test_run_id_is_the_validated_case():
    base = load_case(CASES / "default.toml")
    a = base.with_overrides({"physics.gravity": 9.8, "domain.points": 64})
    b = base.with_overrides({"domain.points": 64}).with_overrides({"physics.gravity": 9.8})
    assert run_hash(a) == run_hash(b)  # same case, other route: same run
    assert run_hash(a) != run_hash(base.with_overrides({"physics.gravity": 9.8}))
    # the default value written out is the same case as the key left out
    assert run_hash(base.with_overrides({"physics.p_atm": 1.0e5})) == run_hash(base)


def test_invalid_point_is_kept_with_its_message():
    spec = spec_of("[axes]\n'physics.compactness' = [0.5, 1.5]\n")
    good, bad = spec.points()
    assert good.case is not None and good.error is None
    assert bad.case is None and "physics.compactness: must lie in (0, 1)" in bad.error


# ---------------------------------------------------------------- --linear
def test_linear_sweep_matches_linear_theory_point_by_point(tmp_path):
    spec = spec_of("""
        [axes]
        "physics.mass_flow_rate" = [3e-3, 6e-3]
        "physics.compactness" = [0.55, 1.2]
    """, base=f'base = "{CASES / "plug_train.toml"}"\n[linear]\nkD = {{ start = 0.05, stop = 4.0, num = 80 }}\n')
    ds = linear_sweep(spec, tmp_path)
    assert (tmp_path / "sweep.nc").exists()
    assert ds["status"].sel(compactness=1.2).values.tolist() == ["invalid", "invalid"]
    assert "physics.compactness" in str(ds["message"].sel(compactness=1.2, mass_flow_rate=3e-3).values)
    for W in (3e-3, 6e-3):
        case = load_case(CASES / "plug_train.toml", {"physics.mass_flow_rate": W, "physics.compactness": 0.55})
        k = np.linspace(0.05, 4.0, 80) / case.D
        best, band = linear.fastest_mode(case, k), linear.unstable_band(case, k)
        point = ds.sel(mass_flow_rate=W, compactness=0.55)
        assert str(point["status"].values) == "complete"
        assert float(point["growth_rate"]) == pytest.approx(best["growth"], rel=1e-12)
        assert float(point["wavelength_over_D"]) == pytest.approx(best["wavelength"] / case.D, rel=1e-12)
        assert float(point["celerity"]) == pytest.approx(best["celerity"], rel=1e-12)
        assert float(point["band_kD_low"]) == pytest.approx(band[0][0] * case.D, rel=1e-12)
    assert ds["growth_rate"].attrs["units"] == "s-1" and ds["mass_flow_rate"].attrs["units"] == "kg/s"


def test_linear_sweep_of_the_resistive_paper_model_is_stable():
    # physics note, fact 3: with the wall stress resisting, every k decays
    spec = spec_of("[axes]\n'physics.mass_flow_rate' = { start = 1e-3, stop = 8e-3, num = 4 }\n")
    ds = linear_sweep(spec)
    assert (ds["status"] == "complete").all()
    assert (ds["growth_rate"] < 0).all() and ds["band_kD_low"].isnull().all()


# ---------------------------------------------------- runs on an in-process cluster
@pytest.fixture(scope="module")
def thread_client():
    from distributed import Client

    client = Client(processes=False, n_workers=1, threads_per_worker=2, **LOCAL_ONLY)  # two runs at once
    yield client
    client.close()


def _listening(procs) -> set:
    """(address, port) of every listening TCP socket of these psutil processes."""
    import psutil

    out = set()
    for q in procs:
        conns = q.net_connections(kind="tcp") if hasattr(q, "net_connections") else q.connections(kind="tcp")
        out |= {(c.laddr.ip, c.laddr.port) for c in conns if c.status == psutil.CONN_LISTEN}
    return out


def test_an_in_process_cluster_listens_on_localhost_only():
    """``LOCAL_ONLY``: an in-process cluster's scheduler and worker HTTP servers on ephemeral ports of 127.0.0.1
    (distributed's defaults bind 0.0.0.0 and ::, the scheduler's on the fixed port 8787)."""
    import psutil
    from distributed import Client

    me = psutil.Process()
    before = _listening([me])
    client = Client(processes=False, n_workers=1, threads_per_worker=1, **LOCAL_ONLY)
    try:
        assert client.submit(abs, -2).result() == 2
        new = _listening([me]) - before
    finally:
        client.close()
    assert len(new) >= 2 and {ip for ip, _ in new} == {"127.0.0.1"}, new
    assert 8787 not in {port for _, port in new}


@pytest.mark.slow  # a worker process starts (~3 s)
def test_the_sweeps_local_cluster_listens_on_localhost_only():
    """The sweep's default cluster (``open_client``): scheduler, nanny and worker on 127.0.0.1 only, no fixed port."""
    import psutil

    me = psutil.Process()
    before, old = _listening([me]), {p.pid for p in me.children(recursive=True)}
    client, cluster = open_client(workers=1)
    try:
        assert client.submit(abs, -2).result() == 2
        children = [p for p in me.children(recursive=True) if p.pid not in old]
        new = (_listening([me]) - before) | _listening(children)
    finally:
        client.close()
        cluster.close()
    assert children and len(new) >= 4 and {ip for ip, _ in new} == {"127.0.0.1"}, new
    assert 8787 not in {port for _, port in new}


@pytest.mark.slow  # ~50 s of CPU on a cold cache
def test_sweep_records_failures_and_resumes(tmp_path, thread_client):
    spec = spec_of("""
        [axes]
        "physics.mass_flow_rate" = [4e-3, 5e-3]
        "solver.dt" = [1e-4, 1e-3]                # 1e-3 s: above RK4's limit, refused
        [zip.grains]
        "physics.grain_diameter" = [1.25e-4, 1.25e-4, 2e-4]
        "physics.compactness" = [0.6, 0.6, 1.5]   # repeated point, invalid point
        [run]
        linear_prediction = false
    """)
    res = run_sweep(spec, tmp_path, client=thread_client, progress=False)
    ds = res.dataset
    assert ds["status"].dims == ("mass_flow_rate", "dt", "grains")
    assert ds["grain_diameter"].dims == ("grains",) and ds["compactness"].dims == ("grains",)
    st = ds["status"]
    assert (st.sel(dt=1e-4).isel(grains=[0, 1]) == "complete").all()
    assert (st.sel(dt=1e-3).isel(grains=[0, 1]) == "failed").all()
    assert (st.isel(grains=2) == "invalid").all()
    msg = str(ds["message"].sel(dt=1e-3, mass_flow_rate=4e-3).isel(grains=0).values)
    assert "SolverError" in msg and "solver.dt" in msg
    # grains 0 and 1 are the same case: one run, one record, the same diagnostics
    assert (ds["run_id"].isel(grains=0) == ds["run_id"].isel(grains=1)).all()
    assert len(res.computed) == 4 and len(read_records(tmp_path)) == 4
    assert res.counts == {"complete": 4, "stopped": 0, "failed": 4, "invalid": 4, "pending": 0}
    ok = ds.sel(dt=1e-4, mass_flow_rate=5e-3).isel(grains=0)
    assert float(ok["t_final"]) == pytest.approx(0.004)
    assert math.isfinite(float(ok["wavelength_over_D"])) and math.isnan(float(ok["linear_growth_rate"]))
    assert ds["celerity"].attrs["units"] == "m s-1"
    assert "[zip.grains]" in ds.attrs["sweep_text"] and "[physics]" in ds.attrs["case_text"]

    # the same file again: refused without --resume; with it, the complete runs
    # are not recomputed (their records stay as they were), the failed ones are
    with pytest.raises(CaseError, match="--resume"):
        run_sweep(spec, tmp_path, client=thread_client, progress=False)
    done = {rid for rid, r in read_records(tmp_path).items() if r["status"] == "complete"}
    before = {rid: (tmp_path / "runs" / f"{rid}.json").read_text() for rid in done}
    again = run_sweep(spec, tmp_path, client=thread_client, progress=False, resume=True)
    assert set(again.skipped) == done and len(again.computed) == 2
    assert {rid: (tmp_path / "runs" / f"{rid}.json").read_text() for rid in done} == before
    # one more flow rate: only its runs are computed
    grown = spec_of(str(spec.text).replace("[4e-3, 5e-3]", "[4e-3, 5e-3, 6e-3]"), base="")
    third = run_sweep(grown, tmp_path, client=thread_client, progress=False, resume=True)
    assert len(third.skipped) == 2 and len(third.computed) == 2 + 2
    assert third.dataset.sizes["mass_flow_rate"] == 3 and third.counts["complete"] == 6


def test_records_are_strict_json_and_a_directory_of_old_records_resumes(tmp_path):
    """A run record is strict JSON (a NaN diagnostic is null) and reads back as NaN; a sweep directory whose
    records an earlier version wrote with the NaN/Infinity tokens still resumes: every complete run skipped
    (no cluster is started), its records untouched, their numbers in sweep.nc."""
    from granpde.sweep.engine import _write_json

    def refuse(token):
        raise ValueError(f"not JSON: {token}")

    rec = {"run_id": "x", "status": "complete", "worker": None, "diagnostics": {"growth_rate": math.nan, "n_plugs": 2.0,
           "band_kD_low": np.float64("nan"), "linear_growth_rate": -math.inf}, "timing": {"run_s": 1.0, "solve_s": math.nan}}
    (tmp_path / "new" / "runs").mkdir(parents=True)
    _write_json(tmp_path / "new" / "runs" / "x.json", rec)
    text = (tmp_path / "new" / "runs" / "x.json").read_text()
    assert json.loads(text, parse_constant=refuse)["diagnostics"]["growth_rate"] is None
    back = read_records(tmp_path / "new")["x"]
    assert math.isnan(back["diagnostics"]["growth_rate"]) and math.isnan(back["diagnostics"]["linear_growth_rate"])
    assert math.isnan(back["timing"]["solve_s"]) and back["diagnostics"]["n_plugs"] == 2.0 and back["worker"] is None
    # the old format: json.dumps with its NaN token, as the sweep wrote before
    spec = spec_of("[axes]\n'physics.mass_flow_rate' = [4e-3, 5e-3]\n")
    old = tmp_path / "old"
    (old / "runs").mkdir(parents=True)
    ids = [p.run_id for p in spec.points()]
    for i, rid in enumerate(ids):
        diag = {"wavelength_over_D": 10.0 + i, "linear_growth_rate": math.nan, "band_kD_low": math.inf}
        (old / "runs" / f"{rid}.json").write_text(json.dumps({"run_id": rid, "status": "complete", "message": "reached t_end",
                                                              "diagnostics": diag, "timing": {"run_s": math.nan}}, indent=1))
    assert "NaN" in (old / "runs" / f"{ids[0]}.json").read_text()
    before = {rid: (old / "runs" / f"{rid}.json").read_text() for rid in ids}
    res = run_sweep(spec, old, resume=True, progress=False)  # nothing to do: no client, no cluster
    assert sorted(res.skipped) == sorted(ids) and res.computed == [] and res.counts["complete"] == 2
    assert {rid: (old / "runs" / f"{rid}.json").read_text() for rid in ids} == before
    ds = res.dataset
    assert list(ds["wavelength_over_D"].values) == [10.0, 11.0]
    assert np.isnan(ds["linear_growth_rate"].values).all() and np.isinf(ds["band_kD_low"].values).all()


@pytest.mark.slow  # a kernel variant of its own
def test_blown_up_point_is_stopped_while_the_other_completes(tmp_path, thread_client):
    # cases/hard/hyperbolic_blowup.toml: without Darcy diffusion the 5 % wave drives P <= 0 near t = 10 ms
    spec = parse_sweep(f"""
        base = "{CASES / 'hard' / 'hyperbolic_blowup.toml'}"
        [axes]
        "output.t_end" = [0.015, 0.005]
        [linear]
        kD = {{ start = 0.05, stop = 8.0, num = 40 }}
    """)
    ds = run_sweep(spec, tmp_path, client=thread_client, progress=False).dataset
    assert ds["status"].values.tolist() == ["stopped", "complete"]
    assert float(ds["linear_growth_rate"].sel(t_end=0.005)) < 0  # resistive wall: stable (fact 3)
    stopped = ds.sel(t_end=0.015)
    assert "<= 0" in str(stopped["message"].values) and 0.005 < float(stopped["t_final"]) < 0.015


def test_dominant_mode_diagnostics_are_exact_on_a_growing_train():
    """c = c_0 + 1e-4 e^{2 t} f(z - c t), 5 plugs: the strongest mode is m = 5, growing at 2 1/s, moving at c."""
    from granpde.sweep.engine import run_diagnostics

    from .test_diagnostics import synthetic

    out = run_diagnostics(synthetic(n_plugs=5, celerity=-0.03, growth=2.0), last=0.25)
    assert out["dominant_mode"] == 5
    assert out["dominant_mode_growth_rate"] == pytest.approx(2.0, rel=1e-9)
    assert out["dominant_mode_celerity"] == pytest.approx(-0.03, rel=1e-9)
    assert math.isnan(out["dominant_mode_linear_growth_rate"])  # the synthetic file holds no case


def test_a_kept_run_files_history_is_the_sweeps_command(tmp_path, monkeypatch):
    """In a worker of an existing cluster the command line is the worker's ("dask worker ..."): a kept run
    file's history named it instead of the granpde sweep that ran it."""
    from granpde import _version
    from granpde.io import open_run
    from granpde.sweep import engine

    spec = spec_of("[axes]\n'physics.mass_flow_rate' = [4e-3]\n")
    point = spec.points()[0]
    monkeypatch.setitem(_version._COMMAND, "line", "granpde sweep s.toml -o D")  # the client, submitting
    payload = {**engine._payload(point.case), "run_id": point.run_id, "run_file": str(tmp_path / "r.nc"), "last": 1 / 3,
               "kD": [0.1, 1.0, 2.0], "discrete": False, "linear_prediction": False}
    monkeypatch.setitem(_version._COMMAND, "line", "dask worker tcp://127.0.0.1:8786")  # the worker, running it
    assert engine.run_task(payload)["status"] == "complete"
    assert open_run(tmp_path / "r.nc").attrs["history"].endswith(" granpde sweep s.toml -o D")


def test_a_run_the_machine_stopped_is_failed_not_stopped(tmp_path, monkeypatch):
    """A MemoryError or OSError inside the stepping ends the run as "stopped" (granpde run's status, with the
    states reached); in a sweep that record was done, so --resume never ran it again."""
    from granpde import run as runmod
    from granpde.sweep import engine

    spec = spec_of("[axes]\n'physics.mass_flow_rate' = [4e-3]\n")
    point = spec.points()[0]
    payload = {**engine._payload(point.case), "run_id": point.run_id, "run_file": None, "last": 1 / 3,
               "kD": [0.1, 1.0, 2.0], "discrete": False, "linear_prediction": False}
    store = runmod.StateRecorder.store
    for error in (MemoryError("out of memory"), OSError(28, "No space left on device")):

        def failing(self, t, data, error=error):
            if len(self.times) == 2:
                raise error
            store(self, t, data)

        monkeypatch.setattr(runmod.StateRecorder, "store", failing)
        rec = engine.run_task(payload)
        assert rec["status"] == "failed" and type(error).__name__ in rec["message"], rec
        assert rec["status"] not in engine.DONE


def test_an_interrupt_while_the_cluster_closes_keeps_sweep_nc(tmp_path, thread_client, monkeypatch):
    """A Ctrl-C or SIGTERM while the sweep closes the cluster it started (seconds, after the last run): the
    records were all in and sweep.nc was not written."""
    from granpde.sweep import engine, open_sweep

    class Closing:  # the in-process client, as one the sweep opened itself, whose close is interrupted
        def __getattr__(self, name):
            return getattr(thread_client, name)

        def close(self):
            raise KeyboardInterrupt("SIGTERM")

    monkeypatch.setattr(engine, "open_client", lambda *args, **kwargs: (Closing(), None))
    spec = spec_of("[axes]\n'physics.mass_flow_rate' = [4e-3, 5e-3]\n[run]\nlinear_prediction = false\n")
    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, tmp_path, progress=False)
    assert len(read_records(tmp_path)) == 2
    ds = open_sweep(tmp_path / "sweep.nc")
    assert ds["status"].values.tolist() == ["complete", "complete"]


def test_resume_refuses_records_analysed_with_other_settings(tmp_path, thread_client):
    """The run id is the case's, so a record was reused by --resume after [run] last (or linear_prediction,
    [linear]) changed: sweep.nc mixed diagnostics of two windows while its sweep_text named one."""
    axis = "[axes]\n'physics.mass_flow_rate' = [4e-3, 5e-3]\n"
    first = run_sweep(spec_of(axis), tmp_path, client=thread_client, progress=False)
    assert len(first.computed) == 2
    for extra, key in (("[run]\nlast = 0.5\n", "run.last"), ("[run]\nlinear_prediction = false\n", "run.linear_prediction")):
        with pytest.raises(CaseError, match=rf"^{key}: the records in .* were analysed with"):
            run_sweep(spec_of(axis + extra), tmp_path, client=thread_client, progress=False, resume=True)
    other_kD = SMALL.replace("num = 40", "num = 41")
    with pytest.raises(CaseError, match=r"^linear.kD: "):
        run_sweep(spec_of(axis, base=other_kD), tmp_path, client=thread_client, progress=False, resume=True)
    again = run_sweep(spec_of(axis), tmp_path, client=thread_client, progress=False, resume=True)
    assert again.computed == [] and len(again.skipped) == 2


def test_a_run_without_a_pattern_has_no_wavelength_or_celerity():
    """As granpde plugs ("no pattern: no plugs, wavelength or celerity are reported"): a flat run's record held
    wavelength_over_D = inf and celerity = 0 (numbers of a flat profile); a saturated train keeps them."""
    from granpde.sweep.engine import run_diagnostics

    from .test_diagnostics import synthetic

    train = synthetic(n_plugs=5, celerity=-0.03)  # amplitude 0.02 of c = 0.55: a pattern
    out = run_diagnostics(train, last=0.25)
    assert out["pattern"] and out["wavelength_over_D"] == pytest.approx(8.0) and out["celerity"] == pytest.approx(-0.03, rel=0.05)
    flat = train.copy(deep=True)
    flat["c"][:] = 0.55
    flat["v"][:] = 0.6 * 0.0424 / 0.55
    out = run_diagnostics(flat, last=0.25)
    assert out["pattern"] is False and out["n_plugs"] == 0
    assert all(math.isnan(out[k]) for k in ("wavelength_over_D", "celerity", "celerity_over_v0")), out


def rec_value(spec, rid):
    """The mass flow rate of the sweep point with run id ``rid``."""
    return next(p.case.physics.mass_flow_rate for p in spec.points() if p.run_id == rid)


def test_keep_runs_writes_each_run_file(tmp_path, thread_client):
    from granpde.io import open_run

    spec = spec_of("[axes]\n'physics.mass_flow_rate' = [4e-3, 5e-3]\n[keep]\nruns = true\n")
    res = run_sweep(spec, tmp_path, client=thread_client, progress=False)
    for rid in res.computed:
        run = open_run(tmp_path / "runs" / f"{rid}.nc")
        rec = json.loads((tmp_path / "runs" / f"{rid}.json").read_text())
        assert run.attrs["status"] == "complete" and rec["status"] == "complete"
        assert float(run["time"][-1]) == pytest.approx(0.004)
        # the run file's provenance names the overrides it was run with: [set] and the point's axis value
        # (the workers rebuilt the case from its values, which left the attribute empty)
        over = dict(item.split("=", 1) for item in run.attrs["overrides"].split("; "))
        assert over["domain.points"] == "32" and over["output.t_end"] == "0.004"
        assert float(over["physics.mass_flow_rate"]) == rec_value(spec, rid)


@pytest.mark.slow
def test_sweep_files_pass_the_cf_checkers(tmp_path, thread_client, tables):  # noqa: F811
    from granpde.sweep import open_sweep

    from .test_cf import cfchecks, ioos

    spec = spec_of("[axes]\n'physics.compactness' = [0.55, 1.5]\n'solver.name' = ['rk4', 'euler']\n")
    run_sweep(spec, tmp_path / "full", client=thread_client, progress=False)
    linear_sweep(spec, tmp_path / "linear")
    for path in (tmp_path / "full" / "sweep.nc", tmp_path / "linear" / "sweep.nc"):
        errors, warnings, out = cfchecks(path, tables)
        assert errors == 0 and warnings == 0, out
        assert ioos(path, "cf:1.8", tmp_path)[0] == 0
        ds = open_sweep(path)
        assert ds["name"].values.tolist() == ["rk4", "euler"]  # solver.name: a string axis
        assert ds["status"].sel(compactness=1.5).values.tolist() == ["invalid", "invalid"]


# ------------------------------------------------- worker processes (slow)
#: runs of about a second each: the paper's model on 128 points, 0.2 s
LONG = f"""
base = "{CASES / 'default.toml'}"
[set]
"domain.points" = 128
"output.t_end" = 0.2
"output.interval" = 0.01
[run]
linear_prediction = false
"""


def _sweep_file(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def _cli(*args, timeout=900, **kw):
    import os
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "granpde", "sweep", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, "PYTHONWARNINGS": "ignore"}, **kw)


@pytest.mark.slow
def test_two_worker_local_cluster_from_the_command_line(tmp_path):
    path = _sweep_file(tmp_path, SMALL + "[axes]\n'physics.mass_flow_rate' = [3e-3, 4e-3, 5e-3, 6e-3]\n")
    r = _cli(path, "-o", tmp_path / "out", "--workers", "2", "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["counts"]["complete"] == 4 and summary["computed"] == 4
    assert len(summary["warmup_s"]) == 1  # one code structure: compiled (or loaded) once
    records = read_records(tmp_path / "out")
    assert {rec["status"] for rec in records.values()} == {"complete"}
    assert all(rec["worker"].startswith("tcp://127.0.0.1:") for rec in records.values())
    assert "loading or compiling the kernels" in r.stderr and "4/4 runs finished" in r.stderr


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory):
    """``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1, as a user starts them."""
    import os
    import subprocess
    import sys

    from distributed import Client

    d = tmp_path_factory.mktemp("dask")
    sched_file = d / "scheduler.json"
    env = {**os.environ, "PYTHONWARNINGS": "ignore",
           "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "2",
           "DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION": "1.0"}
    bindir = os.path.dirname(sys.executable)
    dask = os.path.join(bindir, "dask")
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sched_file)], env=env, cwd=d,
                              stdout=subprocess.DEVNULL, stderr=open(d / "scheduler.log", "w"))]
    try:
        for _ in range(600):
            if sched_file.exists() and sched_file.stat().st_size > 0:
                break
            import time

            time.sleep(0.1)
        for i in range(2):
            procs.append(subprocess.Popen([dask, "worker", "--scheduler-file", str(sched_file), "--host", "127.0.0.1",
                                           "--nthreads", "1", "--nworkers", "1", "--no-dashboard", "--name", f"w{i}"],
                                          env=env, cwd=d, stdout=subprocess.DEVNULL,
                                          stderr=open(d / f"worker{i}.log", "w")))
        client = Client(scheduler_file=str(sched_file), timeout="60s")
        client.wait_for_workers(2, timeout=120)
        yield {"file": sched_file, "address": client.scheduler.address, "client": client}
        client.close()
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.mark.slow
def test_sweep_on_a_separate_scheduler_and_workers(tmp_path, dask_cluster):
    path = _sweep_file(tmp_path, SMALL + "[axes]\n'physics.mass_flow_rate' = [3e-3, 4e-3, 5e-3]\n'physics.compactness' = [0.6, 1.5]\n"
                       "[keep]\nruns = true\n")
    workers = set(dask_cluster["client"].scheduler_info()["workers"])
    for how in (dask_cluster["address"], dask_cluster["file"]):  # tcp://127.0.0.1:PORT, or the scheduler file
        out = tmp_path / f"out{len(str(how))}"
        r = _cli(path, "-o", out, "--scheduler", how, "--json")
        assert r.returncode == 1, r.stderr  # the invalid points
        summary = json.loads(r.stdout)
        assert summary["counts"] == {"complete": 3, "stopped": 0, "failed": 0, "invalid": 3, "pending": 0}
        assert {rec["worker"] for rec in read_records(out).values()} <= workers
        # the kept run files' history is the sweep's command, not the workers' "dask worker ..."
        import netCDF4

        for run in (out / "runs").glob("*.nc"):
            with netCDF4.Dataset(run) as nc:
                assert " granpde sweep " in nc.history and "dask worker" not in nc.history, nc.history
    assert len(dask_cluster["client"].scheduler_info()["workers"]) == 2  # the cluster is left running


@pytest.mark.slow
def test_worker_killed_mid_run_has_its_run_retried(tmp_path, dask_cluster):
    import os
    import signal
    import subprocess
    import sys
    import time

    from granpde.sweep import open_sweep

    client = dask_cluster["client"]
    # each run lasts seconds (t_end 20 s: ~3 s of stepping in a worker), so the kill lands inside one;
    # at t_end 0.5 s a run ended before the kill on a faster solver and nothing was retried
    path = _sweep_file(tmp_path, LONG.replace('"output.t_end" = 0.2', '"output.t_end" = 20.0')
                       .replace('"output.interval" = 0.01', '"output.interval" = 0.05')
                       + "[axes]\n'physics.mass_flow_rate' = [3e-3, 4e-3, 5e-3]\n")
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "granpde", "sweep", str(path), "-o", str(out), "--scheduler",
                             str(dask_cluster["file"]), "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    killed = None
    deadline = time.monotonic() + 600
    while killed is None and time.monotonic() < deadline and proc.poll() is None:
        for worker, keys in client.processing().items():
            if any(str(k).startswith("granpde-run-") for k in keys):
                pid = client.run(os.getpid, workers=[worker])[worker]
                time.sleep(0.3)  # inside the run, not at its first line
                os.kill(pid, signal.SIGKILL)
                killed = worker
                break
        time.sleep(0.05)
    stdout, stderr = proc.communicate(timeout=900)
    assert killed is not None, "no run was seen running"
    assert proc.returncode == 0, stderr
    ds = open_sweep(out / "sweep.nc")
    assert (ds["status"] == "complete").all()  # nothing lost
    assert int(ds["retries"].max()) >= 1  # the killed worker's run ran again
    again = [r for r in read_records(out).values() if r["retries"] >= 1]
    assert again and all(r["worker"] != killed or r["retries"] >= 1 for r in again)
    client.wait_for_workers(2, timeout=120)  # the nanny restarted the killed worker


@pytest.mark.slow
def test_ctrl_c_then_resume_recomputes_only_the_unfinished_runs(tmp_path):
    """Ctrl-C in a real terminal (pty) on the default LocalCluster; --resume counts what it skips."""
    import os
    import pty
    import select
    import sys
    import time

    path = _sweep_file(tmp_path, LONG + "[axes]\n'physics.mass_flow_rate' = { start = 2e-3, stop = 7e-3, num = 6 }\n")
    out = tmp_path / "out"
    runs = out / "runs"
    pid, fd = pty.fork()
    if pid == 0:  # the child: granpde sweep in the terminal's foreground process group
        # a terminal's shell gives its job the default SIGINT; this test's runner may have
        # inherited it ignored (a background job), which the run would then rightly keep
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        os.execv(sys.executable, [sys.executable, "-m", "granpde", "sweep", str(path), "-o", str(out), "--workers", "2"])
    text = b""
    deadline = time.monotonic() + 600
    sent = False
    while time.monotonic() < deadline:
        r, _, _ = select.select([fd], [], [], 0.2)
        if r:
            try:
                chunk = os.read(fd, 4096)
            except OSError:
                break
            if not chunk:
                break
            text += chunk
        if not sent and runs.exists() and len(list(runs.glob("*.json"))) >= 2:
            os.write(fd, b"\x03")  # Ctrl-C
            sent = True
    _, status = os.waitpid(pid, 0)
    os.close(fd)
    assert sent, text.decode(errors="replace")
    assert os.waitstatus_to_exitcode(status) == 130, text.decode(errors="replace")
    assert b"continue with --resume" in text
    done = {rid for rid, rec in read_records(out).items() if rec["status"] == "complete"}
    assert 2 <= len(done) < 6
    before = {rid: (runs / f"{rid}.json").read_text() for rid in done}
    from granpde.sweep import open_sweep

    partial = open_sweep(out / "sweep.nc")
    assert int((partial["status"] == "pending").sum()) == 6 - len(done) and partial.attrs["interrupted"] == 1

    r = _cli(path, "-o", out, "--resume", "--workers", "2", "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["skipped"] == len(done) and summary["computed"] == 6 - len(done)
    assert {rid: (runs / f"{rid}.json").read_text() for rid in done} == before  # not recomputed
    assert summary["counts"]["complete"] == 6


@pytest.mark.parametrize("name", ["table1", "flow_rate_map"])
def test_shipped_sweeps_are_valid(name):
    from granpde.sweep import load_sweep

    spec = load_sweep(CASES / "sweeps" / f"{name}.toml")
    points = spec.points()
    assert all(p.case is not None for p in points)
    if name == "table1":  # the ten runs of data/table1.csv, in order
        import csv

        text = (CASES.parent / "data" / "table1.csv").read_text().splitlines()
        rows = list(csv.reader(line for line in text if not line.startswith("#")))[1:]
        assert spec.shape == (10,)
        assert [p.case.physics.mass_flow_rate for p in points] == pytest.approx([float(r[5]) * 1e-3 for r in rows])
        assert all(p.case.physics.tube_diameter == 3e-3 for p in points)
    else:
        W = spec.dims[0].values["physics.mass_flow_rate"]
        assert W[0] == pytest.approx(0.3e-3) and W[-1] == pytest.approx(6e-3) and spec.shape == (12, 2)


@pytest.mark.parametrize("name", ["confirm_1368", "confirm_1368_dense", "confirm_125_cells"])
def test_confirm_sweep_is_calibration_confirms_jobs(name):
    """cases/sweeps/confirm_1368.toml runs the 13 conditions of benchmarks/calibration_confirm.py with the
    constants of benchmarks/results/calibration_fit_1368.json (the run files are kept for --from-sweep)."""
    import importlib.util

    from granpde.analysis import calibrate as cal
    from granpde.sweep import load_sweep

    root = CASES.parent
    spec_py = importlib.util.spec_from_file_location("calibration_confirm", root / "benchmarks" / "calibration_confirm.py")
    cc = importlib.util.module_from_spec(spec_py)
    spec_py.loader.exec_module(cc)
    fit = json.loads((root / "benchmarks" / "results" / "calibration_fit_1368.json").read_text())
    jobs = cc.jobs(cal.load_calibration(root / fit["calibration"]))
    sweep = load_sweep(CASES / "sweeps" / f"{name}.toml")
    points = sweep.points()
    got = np.array(sorted((p.case.physics.grain_diameter, p.case.physics.mass_flow_rate) for p in points))
    want = sorted(spec[:2] for name_, spec in jobs.items() if not name.endswith("125_cells") or name_.startswith("d125"))
    assert got.shape == (6 if name.endswith("125_cells") else 13, 2)
    assert np.allclose(got, want, rtol=1e-12, atol=0)
    for p in points:
        assert all(p.case.get(k) == v for k, v in fit["params"].items())
        assert p.case.domain.length_over_D == 50.0 and p.case.initial.noise_amplitude == 1e-3
        assert p.case.physics.dense_viscosity_exponent == (2.0 if name.endswith("dense") else 0.0)
        assert p.case.numerics.contact_pressure == ("cells" if name.endswith("cells") else "chain")
    assert sweep.keep_runs


@pytest.mark.slow
def test_dask_jobqueue_slurm_job_script():
    """The SLURM cluster of docs/sweeps.md: its job script, written without a batch system."""
    pytest.importorskip("dask_jobqueue")
    from dask_jobqueue import SLURMCluster

    cluster = SLURMCluster(cores=4, processes=4, memory="8GB", walltime="02:00:00", queue="normal",
                           job_extra_directives=["--account=granular"],
                           job_script_prologue=["export GRANPDE_CACHE_DIR=$HOME/.cache/granpde"],
                           scheduler_options={"host": "127.0.0.1", "dashboard_address": "127.0.0.1:0", "dashboard": False}, worker_extra_args=["--nthreads", "1"])
    try:
        script = cluster.job_script()
    finally:
        cluster.close()
    assert script.startswith("#!/usr/bin/env bash")
    for line in ("#SBATCH -p normal", "#SBATCH -t 02:00:00", "#SBATCH --account=granular", "#SBATCH --cpus-per-task=4",
                 "export GRANPDE_CACHE_DIR=$HOME/.cache/granpde"):
        assert line in script, script
    assert "distributed.cli.dask_worker tcp://127.0.0.1:" in script and "--nworkers 4" in script


def test_resume_and_overwrite_together_are_refused(tmp_path, capsys):
    """--resume keeps what a sweep directory holds, --overwrite discards it: both at once meant --resume silently."""
    from granpde.cli import main

    f = tmp_path / "s.toml"
    f.write_text(SMALL + "[axes]\n'physics.gravity' = [9.8]\n")
    assert main(["sweep", str(f), "-o", str(tmp_path / "d"), "--resume", "--overwrite"]) == 2
    assert "not allowed with argument" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()
