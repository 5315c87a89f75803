"""Property-based tests (hypothesis): controllers, the fuzzy switching function, SAMBA and bat.

Every test has a fixed budget (``max_examples``) and ``derandomize=True``: CI runs the same
cases on every run and never reads or writes an example database.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import taskspace_fsmc as tf
from taskspace_fsmc.fuzzy import switching_function
from taskspace_fsmc.optimize import ALPHA_SCHEDULES, MOD1_SELECTIONS, VELOCITIES, WALKS, bat, samba
from taskspace_fsmc.references import ReferenceSample
from taskspace_fsmc.robots import load_robot


def budget(n: int) -> settings:
    return settings(max_examples=n, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def reals(low: float, high: float) -> st.SearchStrategy[float]:
    return st.floats(low, high, allow_nan=False, allow_infinity=False)


# ============================================================================ controllers


@dataclass(frozen=True)
class Arm:
    """A controller's model, the plant that measures the end-effector, and where it is singular."""

    model: tf.TaskSpaceModel  # the controller's (estimated, for the paper's arm)
    plant: tf.TaskSpaceModel  # the true arm: the task-space sensor
    low: np.ndarray  # joint range the states are drawn from (rad)
    high: np.ndarray
    # joint values that make the task Jacobian lose rank: each entry is one set of
    # (joint index, value) pairs, applied together (the other joints stay as drawn)
    singular: tuple[tuple[tuple[int, float], ...], ...]


@functools.cache
def arm(name: str) -> Arm:
    """Each arm is built once per module (loading a URDF is the slow part)."""
    if name == "two_link":
        robot = load_robot("two_link")
        model = load_robot("two_link", estimated=True).task_model()
        # sin q2 = 0: stretched or folded, D_x11 of eq (55) blows up without damping
        sing = tuple(((1, k * math.pi),) for k in (-2, -1, 0, 1, 2))
        return Arm(model, robot.task_model(), robot.model.lowerPositionLimit,
                   robot.model.upperPositionLimit, sing)
    base, _, task = name.partition("-")
    robot = load_robot(base)
    model = robot.task_model(axes=task or None)
    lim_lo, lim_hi = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    # Found by minimising sigma_min(J) of the position task (Nelder-Mead from 30 random
    # starts): sigma_min ~ 5e-6 there, whatever the joints not listed.
    if base == "ur5":
        sing = (((1, 0.0), (2, 0.0), (3, -0.8654), (4, 1.3676)),
                ((2, 0.0),), ((2, math.pi),), ((4, 0.0),), ((4, math.pi),))  # elbow, wrist
    else:
        sing = (((1, 0.4801), (2, -1.4283), (3, -0.467), (4, 0.0), (5, 2.665)),)
    return Arm(model, model, lim_lo, lim_hi, sing)


ARMS = ["two_link", "ur5", "ur5-pose", "panda"]
KINDS = ["smc", "fsmc", "bl-smc", "ct-pd"]
positive = reals(1e-6, 1e6)


def vec(n: int, elements=positive) -> st.SearchStrategy[np.ndarray]:
    return hnp.arrays(np.float64, n, elements=elements)


@st.composite
def damping_matrices(draw, n: int) -> np.ndarray:
    """A valid A: positive definite symmetric part, any skew part, or a positive diagonal.

    Diagonal d, symmetric off-diagonal entries |o_ij| <= min(d_i, d_j) / n, so every
    Gershgorin disc of the symmetric part lies right of d_i / n > 0 (rounding cannot undo it).
    """
    d = draw(vec(n, reals(1e-3, 1e5)))
    if draw(st.booleans()):
        return d  # a vector means a diagonal
    rho = draw(hnp.arrays(np.float64, (n, n), elements=reals(-1.0, 1.0)))
    sym = np.triu(rho, 1)
    sym = sym + sym.T
    A = np.diag(d) + sym * np.minimum.outer(d, d) / n
    skew = draw(hnp.arrays(np.float64, (n, n), elements=reals(-1e3, 1e3)))
    return A + (skew - skew.T)


@st.composite
def gains(draw, kind: str, n: int):
    if kind == "ct-pd":
        return tf.PDGains(kp=draw(vec(n)), kd=draw(vec(n)))
    base = dict(lam=draw(vec(n, reals(1e-3, 1e3))), K=draw(vec(n)), A=draw(damping_matrices(n)))
    if kind == "smc":
        return tf.SlidingGains(**base)
    if kind == "fsmc":
        return tf.FSMCGains(**base, gamma1=draw(positive), gamma2=draw(positive))
    return tf.BoundaryLayerGains(**base, phi=draw(positive))


@st.composite
def joint_states(draw, a: Arm) -> tuple[np.ndarray, np.ndarray]:
    nq = a.model.nq
    q = draw(hnp.arrays(np.float64, nq, elements=reals(0.0, 1.0)))
    q = a.low + q * (a.high - a.low)
    if draw(st.booleans()):  # at or next to a singular configuration
        for joint, value in draw(st.sampled_from(a.singular)):
            offset = draw(st.sampled_from([0.0, 1e-12, -1e-9, 1e-6, -1e-4, 1e-3]))
            q[joint] = np.clip(value + offset, a.low[joint], a.high[joint])
    qd = draw(hnp.arrays(np.float64, a.model.nv, elements=reals(-5.0, 5.0)))
    return q, qd


@st.composite
def references(draw, a: Arm, q: np.ndarray) -> ReferenceSample:
    """x_d within 1 m (1 rad) of the arm's x, |xdot_d| <= 5, |xddot_d| <= 50 per axis."""
    n = a.model.n_axes
    x = a.plant.position(q) + draw(hnp.arrays(np.float64, n, elements=reals(-1.0, 1.0)))
    xdot = draw(hnp.arrays(np.float64, n, elements=reals(-5.0, 5.0)))
    xddot = draw(hnp.arrays(np.float64, n, elements=reals(-50.0, 50.0)))
    R = None
    if a.model.has_orientation:
        R = pin.exp3(draw(hnp.arrays(np.float64, 3, elements=reals(-3.0, 3.0))))
        x[a.model.rot_rows] = pin.log3(R)[a.model.rows[a.model.rot_rows] - 3]
    return ReferenceSample(x, xdot, xddot, rotation=R)


@st.composite
def limits(draw, n: int):
    return draw(st.one_of(st.none(), positive, vec(n)))


@st.composite
def posture_gains(draw, a: Arm):
    posture = draw(st.one_of(st.none(), joint_states(a).map(lambda s: s[0])))
    return tf.PostureGains(kp=draw(reals(0.0, 1e3)), kd=draw(reals(1e-3, 1e3)), posture=posture)


@pytest.mark.parametrize("arm_name", ARMS)
@budget(150)
@given(data=st.data())
def test_controller_torque_is_finite_and_shaped(arm_name, data):
    a = arm(arm_name)
    kind = data.draw(st.sampled_from(KINDS), label="kind")
    g = data.draw(gains(kind, a.model.n_axes), label="gains")
    q, qd = data.draw(joint_states(a), label="q, qd")
    ref = data.draw(references(a, q), label="reference")
    torque_limit = data.draw(limits(a.model.nv), label="torque_limit")
    force_limit = data.draw(limits(a.model.n_axes), label="force_limit")
    posture = data.draw(posture_gains(a), label="posture") if a.model.is_redundant else None
    ctrl = tf.controllers.CONTROLLERS[kind](a.model, g, torque_limit=torque_limit,
                                            force_limit=force_limit, posture=posture)
    cmd = ctrl.compute(q, qd, a.plant.measure(q, qd), ref)
    assert cmd.u.shape == (a.model.nv,) and cmd.F.shape == (a.model.n_axes,)
    assert np.all(np.isfinite(cmd.u)) and np.all(np.isfinite(cmd.F))
    assert np.all(np.isfinite(cmd.s)) and np.isfinite(cmd.sigma_min)
    if torque_limit is not None:
        assert np.all(np.abs(cmd.u) <= torque_limit)
    if force_limit is not None:
        assert np.all(np.abs(cmd.F) <= force_limit)
    # what keeps it finite near a singularity: below the threshold D_x is damped, and the
    # damped inverse (L^2 + mu^2 I)^-1 L has eigenvalues l / (l^2 + mu^2) <= 1 / (2 mu)
    terms = ctrl.last_terms
    damped = terms.sigma_min < a.model.damping_threshold
    event("damped D_x" if damped else "exact D_x")
    if damped:
        assert terms.damping > 0
        assert np.linalg.norm(terms.D_x, 2) <= (1 + 1e-9) / (2 * math.sqrt(terms.damping))


# --------------------------------------------------------------------------- bad gains

bad_numbers = st.sampled_from([0.0, -0.0, math.nan, math.inf, -math.inf]) | reals(-1e6, -1e-300)


@st.composite
def wrong_shapes(draw, n: int, matrix: bool = False) -> np.ndarray:
    """A finite positive array whose shape is neither the expected one nor broadcastable to it."""
    if matrix:
        shape = draw(st.sampled_from([(n + 1,), (n, n + 1), (n + 1, n + 1), (n - 1, n - 1),
                                      (1, n, n), (n * n,)]))
    else:
        shape = draw(st.sampled_from([(0,), (n - 1,), (n + 1,), (n, 1), (1, n), (n, n)]))
    return draw(hnp.arrays(np.float64, shape, elements=reals(1.0, 10.0)))


@st.composite
def scalar_wrong_shapes(draw) -> np.ndarray:
    shape = draw(st.sampled_from([(1,), (2,), (2, 2), (1, 1)]))
    return draw(hnp.arrays(np.float64, shape, elements=reals(0.1, 10.0)))


GAIN_FIELDS = {
    tf.SlidingGains: ("lam", "K", "A"),
    tf.FSMCGains: ("lam", "K", "A", "gamma1", "gamma2"),
    tf.BoundaryLayerGains: ("lam", "K", "A", "phi"),
    tf.PDGains: ("kp", "kd"),
}
SCALAR_FIELDS = {"gamma1", "gamma2", "phi"}


@st.composite
def spoiled_gains(draw):
    """(gains class, keyword arguments with one field spoilt, that field, the error expected)."""
    n = draw(st.integers(2, 6))
    cls = draw(st.sampled_from(list(GAIN_FIELDS)))
    valid = {"lam": np.full(n, 5.0), "K": np.full(n, 10.0), "A": np.eye(n), "kp": np.ones(n),
             "kd": np.ones(n), "gamma1": 0.3, "gamma2": 0.2, "phi": 0.1}
    kw = {f: valid[f] for f in GAIN_FIELDS[cls]}
    field = draw(st.sampled_from(GAIN_FIELDS[cls]))
    if draw(st.booleans()):  # a wrong shape
        if field in SCALAR_FIELDS:
            kw[field] = draw(scalar_wrong_shapes())
        else:
            kw[field] = draw(wrong_shapes(n, matrix=field == "A"))
        # lam (kp) sets the axis count, so a wrong 1-D length is reported by the next field
        return cls, kw, None if field in ("lam", "kp") else field, tf.ShapeError
    value = draw(bad_numbers)
    if field in SCALAR_FIELDS:
        kw[field] = value
    elif field == "A":
        A = np.array(kw["A"])
        i, j = draw(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)))
        if math.isfinite(value):  # a non-positive diagonal entry makes A not definite
            j = i
        A[i, j] = value
        kw["A"] = A
    else:
        v = np.array(kw[field])
        v[draw(st.integers(0, n - 1))] = value
        kw[field] = v
    return cls, kw, field, tf.InvalidParameterError


@budget(300)
@given(case=spoiled_gains())
@example(case=(tf.FSMCGains, dict(lam=[1, 1], K=[1, 1], A=[1, 1], gamma1=[0.2, 0.3]), "gamma1",
               tf.ShapeError)).via("gamma1 given as a vector: was a TypeError")
@example(case=(tf.BoundaryLayerGains, dict(lam=[1, 1], K=[1, 1], A=[1, 1], phi=np.ones(1)),
               "phi", tf.ShapeError)).via("phi as a 1-element array: was a TypeError")
def test_invalid_gains_raise_package_errors(case):
    cls, kw, field, error = case
    with pytest.raises(error, match=field):
        cls(**kw)


@budget(100)
@given(
    which=st.sampled_from(["kp", "kd", "posture-value", "posture-shape", "kp-shape"]),
    value=bad_numbers,
    shape=st.sampled_from([(2,), (2, 2), (0,), (3, 1)]),
)
@example(which="kp-shape", value=0.0, shape=(2,)).via("posture kp as a vector: was a TypeError")
def test_invalid_posture_gains_raise_package_errors(which, value, shape):
    a = arm("ur5")
    gains = tf.SlidingGains(lam=np.ones(3), K=np.ones(3), A=np.ones(3))
    if which == "kp":
        if value == 0.0:  # kp = 0 is allowed (no posture stiffness)
            value = -1e-3
        kw = dict(kp=value)
    elif which == "kd":
        kw = dict(kd=value)
    elif which == "posture-value":
        q = a.model.model.lowerPositionLimit * 0.5
        q[0] = value if not math.isfinite(value) else math.nan
        kw = dict(posture=q)
    elif which == "kp-shape":
        kw = dict(kp=np.ones(shape))
    else:  # a posture that is not a vector of nq joint angles
        kw = dict(posture=np.zeros(shape))
    error = tf.ShapeError if which.endswith("shape") else tf.InvalidParameterError
    with pytest.raises(error):
        tf.SlidingModeController(a.model, gains, posture=tf.PostureGains(**kw))


@pytest.mark.parametrize("arm_name", ["two_link", "ur5"])
@budget(60)
@given(data=st.data())
def test_invalid_limits_and_axis_counts_raise_package_errors(arm_name, data):
    a = arm(arm_name)
    n, nv = a.model.n_axes, a.model.nv
    which = data.draw(st.sampled_from(["torque_limit", "force_limit", "axes"]), label="which")
    if which == "axes":  # gains for another number of task axes
        m = data.draw(st.integers(1, 7).filter(lambda m: m != n), label="gain axes")
        with pytest.raises(tf.ShapeError):
            tf.SlidingModeController(a.model, tf.SlidingGains(lam=np.ones(m), K=np.ones(m),
                                                              A=np.ones(m)))
        return
    size = nv if which == "torque_limit" else n
    g = tf.SlidingGains(lam=np.ones(n), K=np.ones(n), A=np.ones(n))
    if data.draw(st.booleans(), label="bad shape"):
        bad = data.draw(wrong_shapes(size), label="bad")
        error = tf.ShapeError
    else:
        bad = np.ones(size)
        # +inf is allowed: no limit on that joint (Robot.effort_limits gives inf where the
        # URDF has none)
        value = data.draw(bad_numbers.filter(lambda v: v != math.inf), label="bad value")
        bad[data.draw(st.integers(0, size - 1), label="index")] = value
        error = tf.InvalidParameterError
    with pytest.raises(error, match=which):
        tf.SlidingModeController(a.model, g, **{which: bad})


# ============================================================ the fuzzy switching function

gammas = reals(1e-9, 1e9)
any_s = st.floats(allow_nan=False, allow_infinity=False)


@st.composite
def s_near(draw, scale: float) -> float:
    """s anywhere, or within a few widths of the boundary layer, where phi changes."""
    return draw(st.one_of(any_s, reals(-3.0, 3.0).map(lambda u: u * scale)))


@budget(300)
@given(s=st.lists(any_s, min_size=1, max_size=20), g1=gammas, g2=gammas)
@example(s=[1.8961503816218355e154], g1=1.0, g2=1.0).via("overflowed in the unused spline piece")
def test_switching_function_bounded_and_saturating(s, g1, g2):
    scale = max(g1, g2)  # half of the entries moved into the boundary layer, where phi varies
    s = np.array([math.remainder(v, 3 * scale) if i % 2 else v for i, v in enumerate(s)])
    with np.errstate(all="raise"):  # no overflow, even for |s| near the largest float
        phi = switching_function(s, g1, g2)
    assert phi.shape == s.shape
    assert np.all((phi >= -1.0) & (phi <= 1.0))
    # saturated outside the layer: rule 2 cannot fire below -gamma2, rule 1 not above gamma1
    assert np.all(phi[s <= -g2] == -1.0) and np.all(phi[s >= g1] == 1.0)


# Lipschitz bound. zmf(s; -g, g) is two quadratic pieces of width g with slope
# 4 |s - a| / w^2 (w = 2 g), largest at the midpoint: |zmf'| <= 2 / w = 1 / g; smf alike.
# With mu1 = zmf(s; -g1, g1) (mu1' <= 0) and mu2 = smf(s; -g2, g2) (mu2' >= 0),
#     phi' = 2 (mu1 mu2' - mu2 mu1') / (mu1 + mu2)^2,
# so |phi'| <= 2 max(1/g1, 1/g2) (mu1 + mu2) / (mu1 + mu2)^2 = 2 / (min(g1, g2) S),
# and S = mu1 + mu2 >= 1/2 (mu1 >= mu1(0) = 1/2 for s <= 0, mu2 >= 1/2 for s >= 0).
# phi is continuous and piecewise smooth, so |phi(s + h) - phi(s)| <= L h, L = 4 / min(g1, g2).
@budget(300)
@given(data=st.data(), g1=gammas, g2=gammas, h_rel=reals(1e-12, 3.0))
def test_switching_function_is_lipschitz(data, g1, g2, h_rel):
    s = data.draw(s_near(max(g1, g2)), label="s")
    s2 = s + h_rel * min(g1, g2)
    h = s2 - s  # the step that was actually taken
    f1, f2 = switching_function(np.array([s, s2]), g1, g2)
    L = 4.0 / min(g1, g2)
    assert abs(f2 - f1) <= L * h + 1e-12


@budget(300)
@given(data=st.data(), g=gammas)
def test_switching_function_is_odd_for_equal_widths(data, g):
    s = np.array(data.draw(st.lists(s_near(g), min_size=1, max_size=20), label="s"))
    assert np.all(np.abs(switching_function(-s, g, g) + switching_function(s, g, g)) <= 1e-12)


# Monotone by construction: mu1 is non-increasing and mu2 non-decreasing in s, so where
# mu1 > 0, phi = (r - 1) / (r + 1) with r = mu2 / mu1 non-decreasing; where mu1 = 0, phi = 1.
@budget(300)
@given(data=st.data(), g1=gammas, g2=gammas, h_rel=reals(1e-12, 1.0))
def test_switching_function_is_non_decreasing(data, g1, g2, h_rel):
    s = np.array(data.draw(st.lists(s_near(max(g1, g2)), min_size=1, max_size=20), label="s"))
    s = np.sort(np.concatenate([s, s + h_rel * min(g1, g2)]))  # far pairs and close ones
    phi = switching_function(s, g1, g2)
    assert np.all(np.diff(phi) >= -1e-12)


# ======================================================================= SAMBA and bat

# Widths are kept below the largest float: a box such as [-1e308, 1e308] has a width of inf,
# which the optimizers refuse with InvalidParameterError (tests/test_optimize.py).
MAX_ABS_BOUND = 1e307


@st.composite
def boxes(draw) -> list[tuple[float, float]]:
    """1 to 6 dimensions with finite low < high: ordinary, huge and tiny widths."""
    dim = draw(st.integers(1, 6))
    out = []
    for _ in range(dim):
        kind = draw(st.sampled_from(["any", "tiny", "unit"]))
        low = draw(reals(-MAX_ABS_BOUND, MAX_ABS_BOUND))
        if kind == "tiny":  # one to a few thousand ulps wide
            high = low
            for _ in range(draw(st.integers(1, 3000))):
                if math.nextafter(high, math.inf) > MAX_ABS_BOUND:
                    break
                high = math.nextafter(high, math.inf)
        elif kind == "unit":
            low = draw(reals(-10.0, 10.0))
            high = low + draw(reals(1e-9, 10.0))
        else:
            high = draw(reals(-MAX_ABS_BOUND, MAX_ABS_BOUND))
            low, high = min(low, high), max(low, high)
        if not high > low:  # drawn equal: widen by one ulp, toward 0
            if low < 0:
                high = math.nextafter(low, math.inf)
            else:
                low = math.nextafter(high, -math.inf)
        out.append((low, high))
    return out


def unit_coordinates(x: np.ndarray, box) -> np.ndarray:
    """x mapped into [0, 1] per coordinate, without overflow for huge boxes."""
    low = np.array([b[0] for b in box])
    high = np.array([b[1] for b in box])
    with np.errstate(over="ignore", invalid="ignore"):
        width = high - low
        return np.where(np.isfinite(width), (x - low) / width,
                        (x / 2 - low / 2) / (high / 2 - low / 2))


def make_objective(kind: str, box, target: np.ndarray):
    """A deterministic objective of x (one point) of a few kinds, some with NaN and inf."""

    def fun(x):
        u = unit_coordinates(np.asarray(x, dtype=float), box)
        d = float(np.sum((u - target) ** 2))
        if kind == "smooth":
            return d
        if kind == "plateaus":  # many exact ties
            return float(np.floor(4 * d))
        if kind == "nonfinite":  # NaN, inf and -inf in parts of the box (all count as +inf)
            k = int(np.floor(7 * u[0])) % 4
            return (math.nan, math.inf, -math.inf, d)[k]
        if kind == "all-nan":
            return math.nan
        return -math.inf  # "all-minus-inf"

    return fun


class Recorder:
    """Wraps an objective; records every point it is asked for and the value it returned."""

    def __init__(self, fun, vectorized: bool):
        self.fun, self.vectorized = fun, vectorized
        self.points: list[np.ndarray] = []
        self.values: list[float] = []

    def __call__(self, x):
        if not self.vectorized:
            self.points.append(np.array(x, dtype=float, copy=True))
            self.values.append(self.fun(x))
            return self.values[-1]
        out = []
        for row in np.asarray(x, dtype=float):
            self.points.append(row.copy())
            self.values.append(self.fun(row))
            out.append(self.values[-1])
        return np.array(out)


class SerialExecutor:
    def map(self, fn, *iterables):
        return map(fn, *iterables)


def same_value(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


OBJECTIVES = ["smooth", "smooth", "plateaus", "nonfinite", "all-nan", "all-minus-inf"]


# samba's walk="spread" takes np.std of the swarm, which overflows (RuntimeWarning) once
# coordinates exceed ~1e154; the run stays correct (the walk's inf steps are resampled).
@pytest.mark.filterwarnings("ignore:overflow encountered in (square|reduce):RuntimeWarning")
@pytest.mark.parametrize("optimizer", [samba, bat])
@budget(150)
@given(
    box=boxes(),
    data=st.data(),
    seed=st.integers(0, 2**32 - 1),
    max_evals=st.integers(1, 400),
    mode=st.sampled_from(["serial", "vectorized", "executor"]),
    kind=st.sampled_from(OBJECTIVES),
)
def test_optimizer_evaluates_inside_bounds_and_returns_its_best(optimizer, box, data, seed,
                                                               max_evals, mode, kind):
    dim = len(box)
    target = data.draw(hnp.arrays(np.float64, dim, elements=reals(0.0, 1.0)), label="target")
    opts = dict(max_evals=max_evals, seed=seed,
                population=data.draw(st.one_of(st.integers(4, 30), st.none()), label="N"),
                max_iter=data.draw(st.one_of(st.none(), st.integers(1, 30)), label="max_iter"))
    if opts["population"] is None:
        if optimizer is bat:
            del opts["population"]  # bat's default 40
    if optimizer is samba:
        opts.update(walk=data.draw(st.sampled_from(WALKS), label="walk"),
                    velocity=data.draw(st.sampled_from(VELOCITIES), label="velocity"),
                    alpha_schedule=data.draw(st.sampled_from(ALPHA_SCHEDULES), label="alpha"),
                    mod1_selection=data.draw(st.sampled_from(MOD1_SELECTIONS), label="mod1"))
    fun = make_objective(kind, box, target)
    rec = Recorder(fun, vectorized=mode == "vectorized")
    res = optimizer(rec, box, vectorized=mode == "vectorized",
                    executor=SerialExecutor() if mode == "executor" else None, **opts)

    low = np.array([b[0] for b in box])
    high = np.array([b[1] for b in box])
    P = np.array(rec.points)
    values = np.array(rec.values, dtype=float)
    # nothing outside the box
    assert P.shape == (len(rec.points), dim)
    assert np.all(np.isfinite(P)) and np.all((P >= low) & (P <= high))
    # the budget, and nfev counts exactly the evaluations made
    assert 1 <= res.nfev <= max_evals and res.nfev == len(rec.points)
    # result.x is an evaluated point, and one with the best value seen
    assert res.x.shape == (dim,)
    hits = [i for i in range(len(P)) if np.array_equal(P[i], res.x)]
    assert hits, "result.x was never evaluated"
    finite = np.isfinite(values)
    if finite.any():  # non-finite values count as +inf (documented), so the best is finite
        assert res.fun == values[finite].min()
        assert any(values[i] == res.fun for i in hits)
        assert res.best_history[-1] == res.fun
    else:
        assert any(same_value(values[i], res.fun) for i in hits)
        assert res.best_history[-1] == math.inf
    assert same_value(res.fun, fun(res.x))
    assert np.all(res.best_history[1:] <= res.best_history[:-1])  # never gets worse
