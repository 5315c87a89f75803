"""The kernel's stability trace equals the Python reference (stability.stability_trace).

Tolerance: 1e-9 relative to each quantity's largest magnitude along the run. Both evaluate
the same Pinocchio calls; what differs is numpy's LU / SVD against Eigen's LLT / LU /
eigenvalues of J J^T, round-off of order eps * cond(M) * cond(J M^-1 J^T), far below that.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from taskspace_fsmc.controllers import controller_class
from taskspace_fsmc.errors import InvalidParameterError
from taskspace_fsmc.experiment import ExperimentSpec, run_experiment
from taskspace_fsmc.simulation import compiled
from taskspace_fsmc.stability import stability_margins, stability_trace

pytestmark = pytest.mark.skipif(not compiled.has_stability_terms(),
                                reason="the compiled kernel (with stability_terms) is not built")
RTOL = 1e-9


def _assert_same(a, b):
    np.testing.assert_array_equal(a.t, b.t)
    for name in ("delta_f", "dDx_dt"):
        x, y = getattr(a, name), getattr(b, name)
        scale = max(np.abs(y).max(), 1e-300)
        np.testing.assert_allclose(x, y, rtol=0, atol=RTOL * scale, err_msg=name)


@pytest.mark.parametrize("robot, controller", [("two_link", "fsmc"), ("ur5", "smc"),
                                               ("panda", "fsmc")])
def test_compiled_trace_equals_the_python_reference(robot, controller):
    outcome = run_experiment(ExperimentSpec(robot=robot, controller=controller,
                                            duration_s=0.6, settling_window_s=0.3))
    lam = np.asarray(outcome.result.gains["lam"])
    ref = stability_trace(outcome.result, outcome.plant, lam, stride=7, engine="python")
    fast = stability_trace(outcome.result, outcome.plant, lam, stride=7, engine="compiled")
    _assert_same(fast, ref)
    gains = controller_class(controller).gains_class.from_dict(outcome.result.gains)
    a, b = stability_margins(fast, gains), stability_margins(ref, gains)
    np.testing.assert_allclose(a["K_margin_N"], b["K_margin_N"], rtol=1e-9)
    np.testing.assert_allclose(a["min_eig_A_minus_half_dDx"], b["min_eig_A_minus_half_dDx"],
                               rtol=1e-9)
    assert a["satisfied"] == b["satisfied"]


def test_damped_task_inertia_near_a_singularity_agrees():
    """The two-link arm nearly stretched: sigma_min(J) under the threshold, D_x damped."""
    outcome = run_experiment(ExperimentSpec(robot="two_link", duration_s=0.2,
                                            settling_window_s=0.1))
    r = outcome.result
    q = r.q.copy()
    q[:, 1] = np.linspace(1e-3, 0.05, len(q))  # elbow angle: 0 is the singular, stretched arm
    sigma = [outcome.plant.smallest_singular_value(outcome.plant.jacobian(qk)) for qk in q]
    assert min(sigma) < outcome.plant.damping_threshold < max(sigma)
    stretched = replace(r, q=q)
    lam = np.asarray(r.gains["lam"])
    _assert_same(stability_trace(stretched, outcome.plant, lam, engine="compiled"),
                 stability_trace(stretched, outcome.plant, lam, engine="python"))


def test_unknown_engine_is_named():
    outcome = run_experiment(ExperimentSpec(robot="two_link", duration_s=0.1,
                                            settling_window_s=0.05))
    with pytest.raises(InvalidParameterError, match="engine 'fast' is not known"):
        stability_trace(outcome.result, outcome.plant, np.ones(2), engine="fast")
