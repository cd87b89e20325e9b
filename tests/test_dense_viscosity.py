"""The dense-limit grain viscosity: physics.dense_viscosity_exponent (beta).

eta(c) = eta ((c_max - c_0)/(c_max - c))^beta, the viscous term (eta(c) v_z)_z/(rho_s c)
(``closures.grain_viscosity_dense``).  Checked: the kernel is the exact product rule, the
uniform state's linear symbol is the constant-eta one, beta = 0 keeps the old kernel, the
validation names the key, and the analytic Jacobian is the limit of differences.
"""

import numpy as np
import pytest

from granpde import CaseError, closures, linear, load_case
from granpde.model import GranularFlowPDE
from granpde.solvers.sparsity import SparseJacobian

from .conftest import CASES
from .test_rosenbrock import analytic_against_central, numerical_jacobian, plug_case

RUN01 = CASES / "table1" / "run01.toml"


def test_kernel_is_the_exact_viscous_stress_divergence():
    """With exact derivative arrays the kernel is d/dz[eta(c) v_z]/(rho_s c) (sympy's product rule)."""
    import sympy as sp

    beta = 1.5
    case = load_case(RUN01, {"physics.dense_viscosity_exponent": beta})
    prm = closures.constants(case)
    ph = case.physics
    z = sp.symbols("z")
    kz = 2 * sp.pi / 0.02
    c = ph.compactness + sp.Rational(3, 100) * sp.cos(kz * z)
    v = case.v0 * (1 + sp.Rational(1, 5) * sp.sin(kz * z + 1))
    eta_c = case.eta * ((ph.max_compactness - ph.compactness) / (ph.max_compactness - c)) ** sp.Float(beta)
    exact = sp.diff(eta_c * sp.diff(v, z), z) / (ph.grain_density * c)
    zs = np.linspace(0.0, 0.02, 17)
    f = {name: sp.lambdify(z, e, "numpy") for name, e in
         (("c", c), ("v", v), ("cz", sp.diff(c, z)), ("vz", sp.diff(v, z)), ("vzz", sp.diff(v, z, 2)), ("want", exact))}
    u = np.zeros((3, zs.size))
    u[closures.I_V], u[closures.I_C] = f["v"](zs), f["c"](zs)
    d1, d2 = np.zeros_like(u), np.zeros_like(u)
    d1[closures.I_C], d1[closures.I_V], d2[closures.I_V] = f["cz"](zs), f["vz"](zs), f["vzz"](zs)
    got = closures.grain_viscosity_dense.py_func(u, d1, d1, d2, prm)
    want = f["want"](zs)
    assert np.allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())


def test_beta_zero_keeps_the_constant_viscosity_kernel():
    """Default beta = 0: the family holds the constant-eta kernel (the default runs are the old ones)."""
    fam = closures.family(load_case(RUN01))
    kernels = [t.kernel for t in fam.terms if t.name == "grain_viscosity"]
    assert kernels == [closures.grain_viscosity]
    assert closures.constants(load_case(RUN01))[closures.K_ETAB] == 0.0
    dense = closures.family(load_case(RUN01, {"physics.dense_viscosity_exponent": 1.0}))
    assert [t.kernel for t in dense.terms if t.name == "grain_viscosity"] == [closures.grain_viscosity_dense]


@pytest.mark.parametrize("beta", [1.0, 2.0])
def test_linear_symbol_is_the_constant_viscosity_one(beta):
    """eta(c_0) = eta and the basic v_z = 0: A(k) equals the beta = 0 one; the viscous part is -k^2 eta/(rho_s c_0)."""
    case = load_case(RUN01, {"physics.dense_viscosity_exponent": beta})
    k = np.array([0.3, 1.0, 3.0]) / case.D
    a = linear.matrix(linear.LinearisedCase(case), k)
    a0 = linear.matrix(linear.LinearisedCase(load_case(RUN01)), k)
    assert np.abs(a - a0).max() <= 1e-12 * np.abs(a0).max()
    off = linear.matrix(linear.LinearisedCase(load_case(RUN01, {"physics.grain_viscosity": 0.0})), k)
    expected = -k * k * case.eta / (case.physics.grain_density * case.physics.compactness)
    assert np.allclose((a - off)[:, 1, 1], expected, rtol=1e-9, atol=0)


@pytest.mark.parametrize(
    "over, key",
    [
        ({"physics.dense_viscosity_exponent": -1.0}, "physics.dense_viscosity_exponent"),
        ({"physics.dense_viscosity_exponent": 1.0, "physics.grain_viscosity": 0.0}, "physics.dense_viscosity_exponent"),
        ({"physics.dense_viscosity_exponent": 1.0, "closure.model": "paper"}, "physics.dense_viscosity_exponent"),
    ],
)
def test_validation_names_the_key(over, key):
    with pytest.raises(CaseError, match=key.replace(".", r"\.")):
        load_case(RUN01, over)


def test_open_tube_exit_stress_refused():
    """The relaxed / basic_stress exits set the viscous stress with the constant eta: refused with beta > 0."""
    with pytest.raises(CaseError, match=r"physics\.dense_viscosity_exponent"):
        load_case(CASES / "open_tube.toml", {"physics.dense_viscosity_exponent": 1.0, "outlet.grains": "basic_stress"})
    load_case(CASES / "open_tube.toml", {"physics.dense_viscosity_exponent": 1.0, "outlet.grains": "free_exit"})


@pytest.mark.slow
def test_analytic_jacobian_with_dense_viscosity():
    """The analytic J_loc against central differences at a generic state, and the full Jacobian (held flux)
    against differences of the rhs (compiles a kernel variant of its own: slow)."""
    case = plug_case(points=24, **{"physics.dense_viscosity_exponent": 1.5})
    model = GranularFlowPDE(case)
    u = model.initial_data()
    rng = np.random.default_rng(11)
    u = u * (1.0 + 1e-3 * rng.standard_normal(u.shape)) + 1e-4 * rng.standard_normal(u.shape) * model.basic_state_scale()[:, None]
    err, outside = analytic_against_central(model, u)
    assert err < 1e-8 and outside == 0.0
    full = numerical_jacobian(model, u)
    assert np.abs(SparseJacobian(model, method="analytic").dense(u) - full).max() < 1e-6 * np.abs(full).max()
    # the term is there: the constant-eta model's Jacobian differs
    plain = SparseJacobian(GranularFlowPDE(plug_case(points=24)), method="analytic").dense(u)
    assert np.abs(plain - full).max() > 1e-4 * np.abs(full).max()
