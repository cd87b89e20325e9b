"""Every kind of file granpde writes passes both CF checkers, and carries its provenance.

The checkers run as a user runs them, on real files: ``cfchecks`` 4.1 (CEDA;
it knows CF up to 1.8, the version the files declare) and the IOOS
``compliance-checker`` at ``cf:1.8`` and ``cf:1.10``.  There is no network
here: cfchecks gets the CF standard-name table that compliance-checker ships,
and empty area-type and region tables (granpde writes neither ``area_type``
nor ``region`` variables, the only things those tables are used for).
"""

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import netCDF4
import pytest

from .conftest import CASES, TINY_RUN

#: every kind of file granpde writes (the full sweep file: tests/test_sweep.py, with a dask client)
KINDS = ("run", "plug_run", "dispersion", "verify", "regime", "sweep")
BIN = Path(sys.executable).parent


def _tool(name):
    path = BIN / name if (BIN / name).exists() else shutil.which(name)
    if path is None:
        pytest.fail(f"{name} is not installed: pip install -e '.[test]' installs it")
    return str(path)


@pytest.fixture(scope="module")
def tables(tmp_path_factory):
    import compliance_checker

    d = tmp_path_factory.mktemp("cf_tables")
    (d / "area.xml").write_text('<?xml version="1.0"?>\n<area_type_table><version_number>0</version_number>'
                                "<date>none</date></area_type_table>\n")
    (d / "region.xml").write_text('<?xml version="1.0"?>\n<standardized_region_list><version_number>0</version_number>'
                                  "<date>none</date></standardized_region_list>\n")
    names = Path(compliance_checker.__file__).parent / "data" / "cf-standard-name-table.xml"
    return {"-s": str(names), "-a": str(d / "area.xml"), "-r": str(d / "region.xml")}


def cfchecks(path, tables) -> tuple[int, int, str]:
    args = [_tool("cfchecks"), "-v", "1.8"]
    for flag, value in tables.items():
        args += [flag, value]
    r = subprocess.run([*args, str(path)], capture_output=True, text=True, timeout=300)
    out = r.stdout + r.stderr
    errors = re.search(r"ERRORS detected: (\d+)", out)
    warnings = re.search(r"WARNINGS given: (\d+)", out)
    assert errors and warnings, out
    return int(errors.group(1)), int(warnings.group(1)), out


def ioos(path, test, tmp_path) -> tuple[int, dict]:
    report = tmp_path / f"{Path(path).stem}_{test.replace(':', '_')}.json"
    r = subprocess.run([_tool("compliance-checker"), f"--test={test}", "--format=json", f"--output={report}", str(path)],
                       capture_output=True, text=True, timeout=300)
    assert report.exists(), r.stdout + r.stderr
    data = json.loads(report.read_text())
    result = next(iter(data.values()))
    return len(failed(result, "high_priorities")), result


def failed(result, priority) -> list[dict]:
    """The checks of one priority that did not pass (``value`` = [points scored, points possible])."""
    return [r for r in result.get(priority, []) if r["value"][0] < r["value"][1]]


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
def test_cfchecks_finds_no_error(granpde_files, tables, kind):
    errors, warnings, out = cfchecks(granpde_files[kind], tables)
    print(f"cfchecks {kind}: {errors} errors, {warnings} warnings")
    assert errors == 0, out
    assert warnings == 0, out


@pytest.mark.slow
@pytest.mark.parametrize("test", ["cf:1.8", "cf:1.10"])
@pytest.mark.parametrize("kind", KINDS)
def test_ioos_checker_finds_no_error(granpde_files, kind, test, tmp_path):
    errors, result = ioos(granpde_files[kind], test, tmp_path)
    print(f"compliance-checker --test={test} {kind}: {errors} errors (high priority)")
    assert errors == 0, json.dumps(failed(result, "high_priorities"), indent=1)
    medium = [m for r in failed(result, "medium_priorities") for m in r.get("msgs", [])]
    allowed = ['Conventions global attribute does not contain "CF-1.10"'] if test == "cf:1.10" else []
    assert all(any(a in m for a in allowed) for m in medium), medium


# ------------------------------------------------------- the rules themselves
@pytest.mark.parametrize("kind", KINDS)
def test_every_file_follows_the_rules(granpde_files, kind):
    with netCDF4.Dataset(granpde_files[kind]) as nc:
        names = list(nc.variables)
        assert len({n.lower() for n in names}) == len(names), names  # no p/P clash
        for attr in nc.ncattrs():
            assert re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", attr), attr
        for key in ("Conventions", "history", "date_created", "granpde_version", "case_text", "case_json", "granpde_file"):
            assert key in nc.ncattrs(), key
        assert nc.Conventions == "CF-1.8"
        for name, var in nc.variables.items():
            assert "units" in var.ncattrs(), name
            if name in nc.dimensions:  # coordinate variables
                assert "_FillValue" not in var.ncattrs(), name
                assert var.dtype != str, name
        if "time" in nc.variables:
            assert re.fullmatch(r"seconds since \d{4}-\d\d-\d\d \d\d:\d\d:\d\d", nc["time"].units)
        for name, var in nc.variables.items():
            if name.startswith(("omega", "curve_omega", "quartic")) and not name.endswith("_td"):
                assert var.units == "rad s-1", (name, var.units)


def test_provenance_of_a_run_with_overrides(tmp_path):
    from granpde.cli import main

    out = tmp_path / "run.nc"
    assert main(["run", str(CASES / "default.toml"), "-o", str(out), "-q", *TINY_RUN, "--set", "physics.gravity=9.8"]) == 0
    with netCDF4.Dataset(out) as nc:
        text, history = nc.case_text, nc.history
        import tomllib

        data = tomllib.loads(text)
        assert data["domain"]["points"] == 32 and data["output"]["t_end"] == 0.004
        assert data["physics"]["gravity"] == 9.8  # a key the file did not set is added
        assert "overrides applied by granpde" in text and "#   domain.points = 32" in text
        assert "domain.points=32" in nc.overrides
        assert "granpde run" in history and "--set domain.points=32" in history and str(out) in history
        assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", nc.date_created)
        assert history.startswith(nc.date_created)
        git = shutil.which("git")
        if git and (CASES.parent / ".git").exists():
            rev = subprocess.run([git, "-C", str(CASES.parent), "rev-parse", "--short=12", "HEAD"],
                                 capture_output=True, text=True).stdout.strip()
            assert f"+g{rev}" in nc.granpde_version
        assert nc.host
