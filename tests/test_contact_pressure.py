"""The contact pressure's discretisation: numerics.contact_pressure (chain, faces, cells).

-Pi(c)_z/(rho_s c) with Pi = Pi_0 c/(c_max - c): the chain rule Pi'(c_j)(c_{j+1} - c_{j-1})/(2 dz) at
the cell (``closures.granular_pressure``, the default), or conservative and centred, the flux term
``closures.flux_contact`` on averaged faces, (Pi((c_j + c_{j+1})/2) - Pi((c_{j-1} + c_j)/2))/dz
(faces), or on the cells, (Pi(c_{j+1}) - Pi(c_{j-1}))/(2 dz) (cells).  Checked without compiling a
kernel variant (the generated sources run as Python): the family each option builds, the generated
rhs (fused and array forms) against the formulas, second order on a smooth profile, the linear
theory (the same A(k) as the chain rule's); slow: the analytic Jacobian against differences and the
grid Jacobian of the compiled rhs against the semi-discrete A(k).
"""

import re

import numpy as np
import pytest

from granpde import CaseError, closures, kernels, linear, load_case, stencils
from granpde.closures import I_C, I_V
from granpde.model import GranularFlowPDE
from granpde.parameters import MODEL_FIELDS
from granpde.solvers.sparsity import SparseJacobian

from .conftest import CASES
from .test_rosenbrock import analytic_against_central, numerical_jacobian, plug_case

RUN04 = CASES / "table1" / "run04.toml"
MODES = ("chain", "faces", "cells")


class _Py:
    """A module's njit functions as their Python functions (the generated source runs uncompiled)."""

    def __init__(self, module):
        self.module = module

    def __getattr__(self, name):
        value = getattr(self.module, name)
        return getattr(value, "py_func", value)


def python_rhs_local(family, scheme="upwind2", fused=True):
    """``rhs_local`` of the generated source, executed as plain Python (nothing compiled)."""
    src = kernels._rhs_source(family, scheme, fused=fused)
    assert ("for i in range(n):" in src) == fused  # the form asked for, not the fallback
    src = src.replace("from granpde import closures as _c, stencils as _s", "")
    src = re.sub(r"@njit\([^)]*\)\n", "", src)
    ns = {"_c": _Py(closures), "_s": _Py(stencils)}
    exec(compile(src, "<generated rhs>", "exec"), ns)
    return ns["rhs_local"]


def contact_only(mode):
    """A family holding only the contact-pressure term of ``mode`` (the plug train's fields)."""
    fields = MODEL_FIELDS["plug_train"]
    if mode == "chain":
        terms = [closures.Term("granular_pressure", I_V, closures.granular_pressure, (("d1", I_C),))]
        return closures.Family("contact", fields, terms, upwind_faces=(I_C,))
    faces = {"faces": "average", "cells": "cells"}[mode]
    flux = [closures.FluxTerm("granular_pressure", I_V, closures.flux_contact, closures.weight_inverse_density, faces=faces)]
    return closures.Family("contact", fields, [], flux_terms=flux, upwind_faces=(I_C,))


def profile(case, n, amp=0.02, length=None):
    """A smooth periodic state on n cells (c close to a plug's), its dz, and -Pi(c)_z/(rho_s c) exactly."""
    ph = case.physics
    L = length or 50 * case.D
    z = (np.arange(n) + 0.5) * L / n
    k = 2 * np.pi / L
    c = ph.compactness + amp * np.cos(k * z) + 0.5 * amp * np.sin(2 * k * z)
    cz = -amp * k * np.sin(k * z) + amp * k * np.cos(2 * k * z)
    u = np.zeros((3, n))
    u[I_V] = case.v0 * (1 + 0.1 * np.sin(k * z))
    u[I_C] = c
    cmax, pi0 = ph.max_compactness, ph.granular_pressure
    exact = -pi0 * cmax / (cmax - c) ** 2 * cz / (ph.grain_density * c)
    return u, L / n, exact


def test_default_is_the_chain_rule_kernel():
    """The default keeps the chain-rule Term (the runs before the option are the runs after it); the
    options replace it by the conservative flux term, on averaged faces or on the cells."""
    for mode, want in (("chain", None), ("faces", "average"), ("cells", "cells")):
        over = {} if mode == "chain" else {"numerics.contact_pressure": mode}
        fam = closures.family(load_case(RUN04, over))
        chain = [t.kernel for t in fam.terms if t.name == "granular_pressure"]
        flux = [(t.flux, t.weight, t.faces) for t in fam.flux_terms if t.name == "granular_pressure"]
        if want is None:
            assert chain == [closures.granular_pressure] and flux == []
        else:
            assert chain == [] and flux == [(closures.flux_contact, closures.weight_inverse_density, want)]
    assert load_case(RUN04).numerics.contact_pressure == "chain"
    assert closures.family(load_case(RUN04, {"physics.granular_pressure": 0.0, "numerics.contact_pressure": "faces"})).flux_terms[-1].name \
        == "grain_continuity"  # Pi_0 = 0: no contact term in any form


def test_flux_is_the_stated_contact_pressure():
    """flux_contact is granular_stress, Pi(c) (the physics stated once)."""
    prm = closures.constants(load_case(RUN04))
    c = np.linspace(0.4, 0.639, 7)
    uf = np.zeros((3, c.size))
    uf[I_C] = c
    assert np.allclose(closures.flux_contact.py_func(uf, uf, prm), closures.granular_stress.py_func(c, prm), rtol=1e-15, atol=0)
    assert np.allclose(closures.weight_inverse_density.py_func(uf, prm), 1.0 / (prm[closures.K_RHO] * c), rtol=1e-15)


@pytest.mark.parametrize("fused", [True, False])
@pytest.mark.parametrize("mode", MODES)
def test_generated_rhs_is_the_stated_difference(mode, fused):
    """The generated rhs_local's contact term (fused and array forms, run as Python) is the formula of its
    option at a rough state with a two-cell peak near c_max (where the forms differ by a factor of several)."""
    case = load_case(RUN04)
    ph = case.physics
    prm = closures.constants(case)
    rng = np.random.default_rng(5)
    n = 16
    u = np.zeros((3, n))
    u[I_V] = case.v0 * (1 + 0.1 * rng.standard_normal(n))
    u[I_C] = ph.compactness + 0.02 * rng.standard_normal(n)
    u[I_C, 7:9] = ph.max_compactness - np.array([2e-3, 1e-3])
    dz = 50 * case.D / n
    got = python_rhs_local(contact_only(mode), fused=fused)(u, prm, np.ones(n // 2 + 1), dz)[I_V]
    Pi = lambda c: ph.granular_pressure * c / (ph.max_compactness - c)  # noqa: E731
    c, cp, cm = u[I_C], np.roll(u[I_C], -1), np.roll(u[I_C], 1)
    if mode == "chain":
        grad = ph.granular_pressure * ph.max_compactness / (ph.max_compactness - c) ** 2 * (cp - cm) / (2 * dz)
    elif mode == "faces":
        grad = (Pi(0.5 * (c + cp)) - Pi(0.5 * (cm + c))) / dz
    else:
        grad = (Pi(cp) - Pi(cm)) / (2 * dz)
    want = -grad / (ph.grain_density * c)
    assert np.allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    # the conservative forms only move momentum between cells: sum_j rho_s c_j (force)_j = 0; the chain rule does not
    momentum = np.sum(ph.grain_density * c * got) * dz
    scale = np.sum(np.abs(ph.grain_density * c * got)) * dz
    assert (abs(momentum) < 1e-13 * scale) == (mode != "chain"), momentum / scale


@pytest.mark.parametrize("mode", MODES)
def test_second_order_on_a_smooth_profile(mode):
    """Against the exact -Pi(c)_z/(rho_s c) on a smooth profile: the error falls 4x per halving of dz."""
    case = load_case(RUN04)
    prm = closures.constants(case)
    rhs = python_rhs_local(contact_only(mode))
    errors = []
    for n in (64, 128, 256):
        u, dz, exact = profile(case, n)
        errors.append(np.abs(rhs(u, prm, np.ones(n // 2 + 1), dz)[I_V] - exact).max() / np.abs(exact).max())
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((orders > 1.85) & (orders < 2.15)), (errors, orders)


@pytest.mark.parametrize("discrete", [True, False])
def test_linear_theory_is_the_chain_rules(discrete):
    """The conservative forms linearise at the uniform state to the chain rule's symbol: A(k) equal to 1e-12
    (semi-discrete and continuous), and the contact part is -Pi'(c_0) i sin(k dz)/(dz rho_s c_0)."""
    case = load_case(RUN04, {"domain.points": 256})
    k = np.array([0.05, 0.3, 1.0, 3.0, 10.0]) / case.D
    base = linear.matrix(linear.LinearisedCase(case), k, discrete=discrete)
    for mode in ("faces", "cells"):
        a = linear.matrix(linear.LinearisedCase(load_case(RUN04, {"domain.points": 256, "numerics.contact_pressure": mode})),
                          k, discrete=discrete)
        assert np.abs(a - base).max() <= 1e-12 * np.abs(base).max(), mode
    off = linear.matrix(linear.LinearisedCase(load_case(RUN04, {"domain.points": 256, "physics.granular_pressure": 0.0})),
                        k, discrete=discrete)
    ph = case.physics
    dpi = ph.granular_pressure * ph.max_compactness / (ph.max_compactness - ph.compactness) ** 2
    dz = case.D * case.domain.length_over_D / 256
    ik = 1j * np.sin(k * dz) / dz if discrete else 1j * k
    assert np.allclose((base - off)[:, I_V, I_C], -dpi * ik / (ph.grain_density * ph.compactness), rtol=1e-9, atol=0)


@pytest.mark.parametrize("over, key", [
    ({"numerics.contact_pressure": "faces", "closure.model": "paper"}, "numerics.contact_pressure"),
    ({"numerics.contact_pressure": "upwind"}, "numerics.contact_pressure"),
])
def test_validation_names_the_key(over, key):
    with pytest.raises(CaseError, match=key.replace(".", r"\.")):
        load_case(RUN04 if "closure.model" not in over else CASES / "default.toml", over)


def test_flux_term_face_state_is_checked():
    with pytest.raises(ValueError, match="faces"):
        closures.FluxTerm("x", I_V, closures.flux_contact, faces="upwind")


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["faces", "cells"])
def test_analytic_jacobian_and_grid_linearisation(mode):
    """Compiled (a kernel variant each: slow): the analytic J_loc against central differences at a rough
    state (and nothing outside the pattern), the full Jacobian (held flux) against differences of the rhs,
    and at the uniform state the semi-discrete A(k) against the compiled rhs's finite-difference Jacobian."""
    case = plug_case(points=24, **{"numerics.contact_pressure": mode})
    model = GranularFlowPDE(case)
    u = model.initial_data()
    rng = np.random.default_rng(11)
    u = u * (1.0 + 1e-3 * rng.standard_normal(u.shape)) + 1e-4 * rng.standard_normal(u.shape) * model.basic_state_scale()[:, None]
    u[I_C, 5:7] = case.physics.max_compactness - np.array([0.02, 0.015])  # a two-cell peak
    err, outside = analytic_against_central(model, u)
    assert err < 1e-8 and outside == 0.0
    full = numerical_jacobian(model, u)
    assert np.abs(SparseJacobian(model, method="analytic").dense(u) - full).max() < 1e-6 * np.abs(full).max()
    chain = SparseJacobian(GranularFlowPDE(plug_case(points=24)), method="analytic").dense(u)
    assert np.abs(chain - full).max() > 1e-4 * np.abs(full).max()  # the forms differ off the uniform state
    J_lin, J_num = linear.grid_jacobian(model), linear.numerical_jacobian(model)
    assert np.abs(J_lin - J_num).max() <= 1e-7 * np.abs(J_num).max()


@pytest.mark.slow  # compiles the parallel Jacobian module of each variant
@pytest.mark.parametrize("mode", ["faces", "cells"])
def test_parallel_jacobian_is_the_serial_one(mode):
    """solver.threads > 1 (jacobian.scatter_parallel): the same CSC values to the bit as the serial scatter."""
    model = GranularFlowPDE(plug_case(points=64, **{"numerics.contact_pressure": mode}))
    serial, par = SparseJacobian(model, method="analytic"), SparseJacobian(model, method="analytic", parts=2)
    u = model.initial_data()
    u *= 1.0 + 1e-2 * np.random.default_rng(3).standard_normal(u.shape)
    a, b = serial.evaluate(u).copy(), par.evaluate(u).copy()
    assert np.array_equal(a, b), np.abs(a - b).max()
