"""The kernel generator in threads (in-process dask workers): its ASTs are built one thread at a time."""

import threading

import pytest

from granpde import jacobian, kernels, load_case
from granpde.model import GranularFlowPDE

from .conftest import CASES


def test_the_generators_asts_are_built_under_one_lock(monkeypatch):
    """CPython 3.11.0-3.11.7 (python/cpython#106905) can fail ast.parse with "AST constructor recursion
    depth mismatch" when two threads parse at once; every parse of the generator holds kernels._AST_LOCK,
    so two threads generating at once parse in turn (the most parses seen at one time is 1)."""
    model = GranularFlowPDE(load_case(CASES / "plug_train.toml", {"domain.points": 16}))  # its module is cached
    state = _watch_parses(monkeypatch)
    assert not _in_threads(lambda: kernels.compile_kernels(model.family, model.scheme))
    assert state["calls"] > 0 and state["unlocked"] == 0 and state["most"] == 1


def _watch_parses(monkeypatch):
    parse, state = kernels.ast.parse, {"now": 0, "most": 0, "unlocked": 0, "calls": 0}
    guard = threading.Lock()

    def watched(*args, **kwargs):
        with guard:
            state["now"] += 1
            state["calls"] += 1
            state["most"] = max(state["most"], state["now"])
            state["unlocked"] += not kernels._AST_LOCK._is_owned()
        try:
            return parse(*args, **kwargs)
        finally:
            with guard:
                state["now"] -= 1

    monkeypatch.setattr(kernels.ast, "parse", watched)
    return state


def _in_threads(target, n=4):
    errors = []

    def run():
        try:
            target()
        except Exception as exc:  # reported below
            errors.append(exc)

    threads = [threading.Thread(target=run) for _ in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return errors


@pytest.mark.slow  # generates the analytic Jacobian (sympy, ~4 s) in an empty cache, twice
def test_the_jacobian_generators_asts_are_built_under_the_same_lock(monkeypatch, tmp_path):
    """compile_jacobian_kernels on an empty cache, in two threads: its generator's parses hold
    kernels._AST_LOCK too (they are the same ast module's), never two at once."""
    model = GranularFlowPDE(load_case(CASES / "plug_train.toml", {"domain.points": 16}))
    monkeypatch.setenv("GRANPDE_CACHE_DIR", str(tmp_path))
    state = _watch_parses(monkeypatch)
    errors = _in_threads(lambda: jacobian.compile_jacobian_kernels(model.family, model.scheme), n=2)
    assert not errors
    assert state["calls"] > 0 and state["unlocked"] == 0 and state["most"] == 1


def test_two_threads_writing_the_same_new_module_do_not_race(monkeypatch, tmp_path):
    """load_generated of one new module from four threads at once: one writes and imports it (the
    temporary file was per process: a thread's os.replace found it gone), all get the same module."""
    monkeypatch.setenv("GRANPDE_CACHE_DIR", str(tmp_path))
    got = []
    barrier = threading.Barrier(4)

    def load():
        barrier.wait()
        got.append(kernels.load_generated("granpde_test_race_module", "X = 1\n"))

    assert not _in_threads(load)
    assert len(got) == 4 and all(m is got[0] for m in got) and got[0].X == 1
    assert not list(tmp_path.glob("*.tmp"))
