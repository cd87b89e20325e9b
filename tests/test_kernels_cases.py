"""The fused right-hand side against the array form on every shipped scene and the closure options.

:mod:`tests.test_kernels` checks two scenes in the default suite; this runs the same
comparison (to a few ulp: the fast powers) over every case file that describes a scene (not the calibration or sweep files) and
over the options that change the generated rhs (scheme, capillary law, air weight share, the open
tube's exits), each on 64 cells.  Every case compiles its own kernel variant: slow.
"""

import numpy as np
import pytest

from granpde import closures, load_case
from granpde.model import GranularFlowPDE

from .conftest import CASES
from .test_kernels import reference_rhs_local

SCENE_FILES = sorted(str(p.relative_to(CASES)) for p in CASES.rglob("*.toml")
                     if p.parent.name not in ("calibration", "sweeps"))
VARIANTS = [
    ("plug_train.toml", {"physics.capillary_law": "weber"}),
    ("plug_train.toml", {"physics.air_weight_share": 0.5}),
    ("plug_train.toml", {"physics.dense_viscosity_exponent": 1.5}),
    ("plug_train.toml", {"physics.grain_diffusivity": 2e-4}),
    ("open_tube.toml", {"physics.grain_diffusivity_number": 2.0}),
    ("open_tube.toml", {"physics.dense_viscosity_exponent": 1.0, "outlet.grains": "free_exit"}),
    ("plug_train.toml", {"numerics.scheme": "upwind1"}),
    ("plug_train.toml", {"numerics.scheme": "centred"}),
    ("plug_train.toml", {"numerics.scheme": "spectral"}),
    ("default.toml", {"numerics.scheme": "centred"}),
    ("default.toml", {"numerics.scheme": "upwind1"}),
    ("open_tube.toml", {"outlet.grains": "basic_stress"}),
    ("open_tube.toml", {"outlet.grains": "free_exit"}),
    ("open_tube.toml", {"outlet.grains": "extrapolated"}),
]


def test_every_scene_file_is_checked():
    assert len(SCENE_FILES) >= 28 and "plug_train.toml" in SCENE_FILES and "hard/hyperbolic.toml" in SCENE_FILES


@pytest.mark.slow
@pytest.mark.parametrize("name, overrides", [(f, {}) for f in SCENE_FILES] + VARIANTS,
                         ids=lambda x: x if isinstance(x, str) else ",".join(f"{k}={v}" for k, v in x.items()))
def test_fused_rhs_of_every_scene_is_the_kernels_sum(name, overrides):
    model = GranularFlowPDE(load_case(CASES / name, {"domain.points": 64, **overrides}))
    u = model.initial_data()
    rng = np.random.default_rng(2)
    n = model.n_cells
    u[:, :n] *= 1.0 + 1e-2 * rng.standard_normal((u.shape[0], n))
    u[closures.I_V, n // 2:] *= -1.0  # both upwind branches
    fused = model.kernels.rhs_local(u, model.prm, model.mult, model.dz)
    ref = reference_rhs_local(model)(u, model.prm, model.mult, model.dz)
    # the fused loops' powers are kernels._fast_powers' (within a few ulp of libm's; the inliner alone, with
    # libm's pow, is compared bit for bit in test_kernels)
    scale = np.abs(ref).max(axis=1, keepdims=True)
    assert np.all(np.abs(fused - ref) <= 1e-11 * scale), (np.abs(fused - ref) / scale).max()
