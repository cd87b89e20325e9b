"""The kernel generator in threads (in-process dask workers): its ASTs are built one thread at a time."""

import threading

from granpde import kernels, load_case
from granpde.model import GranularFlowPDE

from .conftest import CASES


def test_the_generators_asts_are_built_under_one_lock(monkeypatch):
    """CPython 3.11.0-3.11.7 (python/cpython#106905) can fail ast.parse with "AST constructor recursion
    depth mismatch" when two threads parse at once; every parse of the generator holds kernels._AST_LOCK,
    so two threads generating at once parse in turn (the most parses seen at one time is 1)."""
    model = GranularFlowPDE(load_case(CASES / "plug_train.toml", {"domain.points": 16}))  # its module is cached
    parse, state = kernels.ast.parse, {"now": 0, "most": 0, "unlocked": 0, "calls": 0}
    guard = threading.Lock()

    def watched(*args, **kwargs):
        with guard:
            state["now"] += 1
            state["calls"] += 1
            state["most"] = max(state["most"], state["now"])
            state["unlocked"] += not kernels._AST_LOCK.locked()
        try:
            return parse(*args, **kwargs)
        finally:
            with guard:
                state["now"] -= 1

    monkeypatch.setattr(kernels.ast, "parse", watched)
    errors = []

    def generate():
        try:
            kernels.compile_kernels(model.family, model.scheme)
        except Exception as exc:  # reported below
            errors.append(exc)

    threads = [threading.Thread(target=generate) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert state["calls"] > 0 and state["unlocked"] == 0 and state["most"] == 1
