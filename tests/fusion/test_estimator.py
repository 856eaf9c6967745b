"""Behaviour of fusion.Estimator on small problems with closed-form or simulated expected values."""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest

from fusion import Backend, Estimator, EstimatorConfig, LatePolicy, metrics, se2, wheel_increment

from .scenarios import GYRO_BIAS, GYRO_DENSITY, feed, make_stream, shuffle_in_blocks

BACKENDS = [b.value for b in Backend]


def make(backend: str = "ekf", **kw) -> Estimator:
    est = Estimator(EstimatorConfig(backend=backend, gyro_noise_density=GYRO_DENSITY, **kw))
    est.reset()
    return est


# -- closed-form small problems ------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_position_fix_halves_variance(backend):
    """Prior N(0, 1) on x and y, one fix at (1, -2) with variance 1: posterior mean (0.5, -1),
    variance 0.5 on each axis. (The heading is held near-certain: gtsam's Pose2 prior lives in the
    tangent space, where heading uncertainty would couple into position away from the prior.)"""
    est = Estimator(EstimatorConfig(backend=backend, gate_quantile=None))
    est.reset(cov=np.diag([1.0, 1.0, 1e-10]))
    est.add_position(0.0, (1.0, -2.0), np.eye(2))
    s = est.state()
    np.testing.assert_allclose(s.pose[:2], [0.5, -1.0], atol=1e-9)
    np.testing.assert_allclose(np.diag(s.cov)[:2], [0.5, 0.5], atol=1e-9)


@pytest.mark.parametrize("backend", BACKENDS)
def test_exact_odometry_composes(backend):
    """Four exact 1 m steps, each followed by a quarter turn, end where they started, with the
    covariance of the composition. With prior variance p on x, y, yaw and increment covariance
    diag(a, a, b): translation noise adds 4a on x and y; the yaw noise of increment j (b each)
    rotates the rest of the path about pose j, moving the end by b times the lever arm
    perp(p_4 - p_j) = (0, -1), (1, -1), (1, 0) for the poses (1, 0), (1, 1), (0, 1) (the prior's
    yaw acts at the origin, lever 0). So, in closed form,
    cov = [[p + 4a + 2b, -b, 2b], [-b, p + 4a + 2b, -2b], [2b, -2b, p + 4b]]."""
    p, a, b = 1e-6, 1e-4, 1e-6
    est = Estimator(EstimatorConfig(backend=backend, motion_sigma_xy=1e3, motion_sigma_yaw=1e3))
    est.reset(cov=np.diag([p, p, p]))
    d = np.array([1.0, 0.0, math.pi / 2])
    for k in range(4):
        est.add_odometry(float(k), float(k + 1), d, np.diag([a, a, b]))
    s = est.state()
    np.testing.assert_allclose(s.pose, [0.0, 0.0, 0.0], atol=1e-9)
    assert s.t == 4.0
    expected = np.array([[p + 4 * a + 2 * b, -b, 2 * b], [-b, p + 4 * a + 2 * b, -2 * b], [2 * b, -2 * b, p + 4 * b]])
    # The motion prior (variance 1e6 m^2 per second, centred on the odometry) adds information
    # of order 1e-6 per step: far below the tolerance.
    np.testing.assert_allclose(s.cov, expected, rtol=1e-6, atol=1e-12)


def test_wheel_arc_closed_form():
    """A quarter circle of radius 1 (arc length pi/2) ends at (1, 1) turned by pi/2."""
    z, cov = wheel_increment(math.pi / 2, math.pi / 2, np.diag([1e-4, 1e-4]), 1e-6)
    np.testing.assert_allclose(z, [1.0, 1.0, math.pi / 2], atol=1e-12)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    z0, _ = wheel_increment(0.5, 0.0, np.diag([1e-4, 1e-4]), 1e-6)
    np.testing.assert_allclose(z0, [0.5, 0.0, 0.0], atol=1e-12)


def test_wheel_turn_slip_widens_a_turn_in_place():
    """A 0.5 rad turn in place with 6 cm of translation per radian turned: distance and side-slip
    sigma 0.06 * 0.5 + 1e-3 (the floor) = 3.1 cm each; without it, the 1 mm floor alone."""
    c = EstimatorConfig(wheel_turn_slip=0.06)
    np.testing.assert_allclose(c.wheel_covariance(0.0, 0.5)[0, 0], 0.031 ** 2, rtol=1e-12)
    assert c.wheel_lateral_var(0.0, -0.5) == pytest.approx(0.031 ** 2, rel=1e-12)
    plain = EstimatorConfig()
    assert plain.wheel_covariance(0.0, 0.5)[0, 0] == pytest.approx(1e-6, rel=1e-12)
    assert plain.wheel_lateral_var(0.25, 0.0) == pytest.approx((0.01 * 0.25 + 1e-3) ** 2, rel=1e-12)
    with pytest.raises(ValueError, match="wheel_turn_slip"):
        EstimatorConfig(wheel_turn_slip=-0.01)


def test_goal_in_body_frame_and_its_covariance():
    """Goal (2, 0) ahead; after an exact +90 deg turn it lies at (0, -2). With yaw variance v the
    goal's lateral variance is 4 v (lever arm 2 m) and its distance variance is 0."""
    est = Estimator(EstimatorConfig(gate_quantile=None))
    v = 1e-4
    est.reset(cov=np.diag([1e-12, 1e-12, v]), goal=(2.0, 0.0))
    g0 = est.goal()
    np.testing.assert_allclose(g0.xy, [2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(g0.cov, [[0.0, 0.0], [0.0, 4 * v]], atol=1e-9)
    assert g0.distance == pytest.approx(2.0) and g0.bearing == pytest.approx(0.0)
    assert g0.distance_var == pytest.approx(0.0, abs=1e-9)
    assert g0.bearing_var == pytest.approx(v, rel=1e-6)
    est.add_odometry(0.0, 1.0, (0.0, 0.0, math.pi / 2), np.diag([1e-12, 1e-12, 1e-12]))
    g = est.goal()
    np.testing.assert_allclose(g.xy, [0.0, -2.0], atol=1e-6)
    assert g.bearing == pytest.approx(-math.pi / 2, abs=1e-6)


# -- consistency (Monte Carlo) --------------------------------------------------------------------
# The smoothers run 100 steps (a GPS fix every 10), the EKF 200. At 100 steps, seed bases 1000-5000:
# 4 of 5 pass each smoother (base 4000's GPS NIS mean lands just above its 95 % band); with the VO
# covariance told 0.5x or 2x its true value both smoothers fail, and iSAM2 with 0.7x or 1.4x too
# (seed base 1000, as at 200 steps; iSAM2's 200 steps cost about 5x its 100).
@pytest.mark.parametrize("backend,runs,steps", [("ekf", 50, 200), ("isam2", 20, 100), ("fixed_lag", 20, 100)])
def test_nees_and_nis_inside_chi2_bands(backend, runs, steps):
    nees = np.zeros((runs, steps))
    nis_odo, nis_gps = [], []
    for r in range(runs):
        s = make_stream(np.random.default_rng(1000 + r), steps)
        est = make(backend, gate_quantile=None)
        k = 0
        for name, args in s.calls:
            getattr(est, name)(*args)
            if name == "add_odometry" and args[4] == "odo2":
                nis_odo.append(est.last_innovation.nis)
                st = est.state()
                nees[r, k] = metrics.nees(metrics.pose_error(st.pose, s.truth[k]), st.cov)
                k += 1
            elif name == "add_position":
                nis_gps.append(est.last_innovation.nis)
    lo, hi = metrics.chi2_band(3, runs)
    per_step = nees.mean(axis=0)
    inside = np.mean((per_step > lo) & (per_step < hi))
    assert inside >= 0.9, f"{backend}: only {inside:.0%} of steps inside the NEES band [{lo:.2f}, {hi:.2f}]"
    assert lo < nees.mean() < hi
    # The second odometry of each interval is tested against the first: NIS ~ chi2(3).
    lo3, hi3 = metrics.chi2_band(3, len(nis_odo))
    assert lo3 < np.mean(nis_odo) < hi3
    lo2, hi2 = metrics.chi2_band(2, len(nis_gps))
    assert lo2 < np.mean(nis_gps) < hi2


# -- backends agree ---------------------------------------------------------------------------------
def test_backends_agree_on_the_same_stream():
    s = make_stream(np.random.default_rng(7), 40)
    results = {}
    for backend in BACKENDS:
        est = make(backend)
        feed(est, s.calls)
        results[backend] = est.state()
    ekf, isam, lag = results["ekf"], results["isam2"], results["fixed_lag"]
    # Filter and smoother agree on the newest pose up to linearisation: 3 cm, 0.01 rad, and
    # covariances within 25 %.
    np.testing.assert_allclose(ekf.pose[:2], isam.pose[:2], atol=0.03)
    assert abs(se2.wrap_angle(ekf.pose[2] - isam.pose[2])) < 0.01
    np.testing.assert_allclose(np.diag(ekf.cov), np.diag(isam.cov), rtol=0.25)
    # The fixed-lag smoother holds the same factors but freezes the linearisation point of the
    # poses it marginalises (older than its 6 s lag): within 1 cm of full iSAM2.
    np.testing.assert_allclose(isam.pose[:2], lag.pose[:2], atol=0.01)
    assert abs(se2.wrap_angle(isam.pose[2] - lag.pose[2])) < 0.005
    np.testing.assert_allclose(np.diag(isam.cov), np.diag(lag.cov), rtol=0.05)


# Relinearisation settings under which iSAM2 converges to its graph's optimum at every query; the
# defaults (gtsam's) trade that last few millimetres for speed.
CONVERGED = {"relinearize_threshold": 0.05, "relinearize_skip": 1, "smoother_iterations": 1}


@pytest.mark.parametrize("settings,atol", [(CONVERGED, 1e-3), ({}, 1.5e-2)], ids=["converged", "defaults"])
def test_isam2_matches_batch_levenberg_marquardt(settings, atol):
    """iSAM2 takes one Gauss-Newton step per update and relinearises only variables whose delta
    passed the threshold: with a threshold of 5 cm checked at every update, plus one more update
    per query, it sits within a millimetre of LM on the same factors; with gtsam's defaults (10 cm,
    checked every 10th update, no extra update) within 1.5 cm on this stream (measured: 1.0 cm)."""
    s = make_stream(np.random.default_rng(3), 40)
    est = make("isam2", **settings)
    feed(est, s.calls)
    est.state()
    isam = est._graph.smoother
    factors = isam.getFactorsUnsafe()
    graph = gtsam.NonlinearFactorGraph()
    for i in range(factors.size()):
        if factors.exists(i):
            graph.add(factors.at(i))
    initial = isam.calculateEstimate()
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-12)
    params.setAbsoluteErrorTol(1e-12)
    batch = gtsam.LevenbergMarquardtOptimizer(graph, initial, params).optimize()
    for key in initial.keys():
        if gtsam.Symbol(key).chr() == ord("x"):
            a, b = initial.atPose2(key), batch.atPose2(key)
            np.testing.assert_allclose([a.x(), a.y(), a.theta()], [b.x(), b.y(), b.theta()], atol=atol)


# -- out of order -----------------------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_shuffled_arrival_within_window_equals_in_order(backend):
    s = make_stream(np.random.default_rng(11), 30, positions=True)
    # The smoothers converge at each query, so that what differs is the replay, not how far
    # relinearisation has got along each arrival order.
    settings = {} if backend == "ekf" else CONVERGED
    in_order = make(backend, history_window=10.0, **settings)
    feed(in_order, s.calls)
    # Shuffle inside blocks of 3 steps (well inside the 10 s window).
    calls = list(s.calls)
    shuffled = shuffle_in_blocks(calls, lambda c: c[1][1] if c[0] == "add_odometry" else c[1][0],
                                 np.random.default_rng(5))
    assert shuffled != calls
    late = make(backend, history_window=10.0, **settings)
    feed(late, shuffled)
    a, b = in_order.state(), late.state()
    # The EKF replays to the same arithmetic; iSAM2 relinearises along a different path, which
    # leaves it within a millimetre of the in-order estimate.
    tol = 1e-9 if backend == "ekf" else 1e-3
    np.testing.assert_allclose(a.pose, b.pose, atol=tol)
    np.testing.assert_allclose(a.cov, b.cov, rtol=1e-9 if backend == "ekf" else 0.02, atol=1e-12)
    ha, hb = in_order.health(), late.health()
    assert {k: (v.accepted, v.rejected) for k, v in ha.items()} == {k: (v.accepted, v.rejected) for k, v in hb.items()}


@pytest.mark.parametrize("backend", BACKENDS)
def test_late_beyond_window_is_refused_or_counted(backend):
    est = make(backend, history_window=5.0, late_policy=LatePolicy.REJECT)
    cov = np.diag([1e-4] * 3)
    for k in range(10):
        est.add_odometry(float(k), float(k + 1), (0.25, 0, 0), cov)
    before = est.state()
    assert est.add_odometry(2.0, 3.0, (5.0, 0, 0), cov, source="late_vo") is False
    assert est.health()["late_vo"].late == 1 and est.health()["late_vo"].rejected == 1
    np.testing.assert_array_equal(est.state().pose, before.pose)
    strict = make(backend, history_window=5.0, late_policy="raise")
    for k in range(10):
        strict.add_odometry(float(k), float(k + 1), (0.25, 0, 0), cov)
    with pytest.raises(ValueError, match="history window"):
        strict.add_odometry(2.0, 3.0, (5.0, 0, 0), cov)


# -- gating -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_outliers_are_rejected_and_counted(backend):
    rng = np.random.default_rng(21)
    s = make_stream(rng, 60)
    outliers = 0
    calls = []
    for name, args in s.calls:
        if name == "add_odometry" and args[4] == "odo2" and rng.random() < 0.2:
            t0, t1, d, cov, src = args
            args = (t0, t1, d + np.array([0.5, -0.4, 0.6]), cov, src)
            outliers += 1
        calls.append((name, args))
    est = make(backend)
    feed(est, calls)
    h = est.health()["odo2"]
    assert outliers >= 8
    assert h.rejected == outliers
    assert h.accepted == 60 - outliers
    err = metrics.pose_error(est.state().pose, s.truth[-1])
    assert np.hypot(err[0], err[1]) < 0.5 and abs(err[2]) < 0.1


# -- gyro bias ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_constant_gyro_bias_is_estimated(backend):
    """0.01 rad/s of bias, observed through VO yaw: estimated within 0.002 rad/s after 100 s."""
    s = make_stream(np.random.default_rng(4), 100, second_odometry=False, positions=False)
    est = make(backend)
    feed(est, s.calls)
    st = est.state()
    assert st.gyro_bias == pytest.approx(GYRO_BIAS, abs=0.002)
    assert math.sqrt(st.gyro_bias_var) < 0.003


# -- bad input -----------------------------------------------------------------------------------------
GOOD_COV = np.diag([1e-4, 1e-4, 1e-4])
BAD_CALLS = [
    ("add_odometry", (1.0, 2.0, (0.1, 0.0), GOOD_COV), ValueError, "delta"),
    ("add_odometry", (1.0, 2.0, (0.1, np.nan, 0.0), GOOD_COV), ValueError, "delta"),
    ("add_odometry", (1.0, 2.0, (0.1, 0.0, 0.0), np.eye(2)), ValueError, "cov"),
    ("add_odometry", (1.0, 2.0, (0.1, 0.0, 0.0), np.array([[1, 0.5, 0], [0, 1, 0], [0, 0, 1.0]])), ValueError, "symmetric"),
    ("add_odometry", (1.0, 2.0, (0.1, 0.0, 0.0), np.diag([1.0, -1.0, 1.0])), ValueError, "positive definite"),
    ("add_odometry", (1.0, 2.0, (0.1, 0.0, 0.0), np.diag([1.0, np.inf, 1.0])), ValueError, "finite"),
    ("add_odometry", (2.0, 2.0, (0.1, 0.0, 0.0), GOOD_COV), ValueError, "t1"),
    ("add_odometry", (2.0, 1.5, (0.1, 0.0, 0.0), GOOD_COV), ValueError, "t1"),
    ("add_odometry", (np.nan, 2.0, (0.1, 0.0, 0.0), GOOD_COV), ValueError, "t0"),
    ("add_odometry", ("now", 2.0, (0.1, 0.0, 0.0), GOOD_COV), TypeError, "t0"),
    ("add_wheel", (1.0, 2.0, 0.25, 0.0, np.diag([1e-4, -1e-4])), ValueError, "cov"),
    ("add_wheel", (1.0, 2.0, np.inf, 0.0), ValueError, "distance"),
    ("add_imu", (1.5, np.nan), ValueError, "gyro_z"),
    ("add_imu", (np.inf, 0.1), ValueError, "'t'|t "),
    ("add_imu", (1.5, 0.1, (1.0,)), ValueError, "accel_xy"),
    ("add_range", (1.0, (0.0, 0.0), -1.0, 0.1), ValueError, "distance"),
    ("add_range", (1.0, (0.0, 0.0), 1.0, -0.1), ValueError, "sigma"),
    ("add_range", (1.0, (0.0,), 1.0, 0.1), ValueError, "anchor_xy"),
    ("add_position", (1.0, (0.0, 0.0), np.diag([1.0, 0.0])), ValueError, "positive definite"),
    ("add_position", (1.0, (0.0, np.nan), np.eye(2)), ValueError, "xy"),
    ("add_heading", (1.0, 0.1, -1.0), ValueError, "var"),
    ("add_heading", (1.0, 0.1, 0.0), ValueError, "var"),
    ("add_action", (1.0, 2.0, 7), ValueError, "action"),
]


def _snapshot(est: Estimator):
    s = est.state()
    h = {k: (v.accepted, v.rejected, v.late, v.last_nis) for k, v in est.health().items()}
    return s.pose.copy(), s.cov.copy(), s.t, h, est.nodes


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("method,args,exc,match", BAD_CALLS, ids=[f"{c[0]}-{i}" for i, c in enumerate(BAD_CALLS)])
def test_bad_input_raises_and_leaves_state_unchanged(backend, method, args, exc, match):
    est = make(backend)
    for i in range(1, 11):
        est.add_imu(0.1 * i, 0.0)
    est.add_odometry(0.0, 1.0, (0.25, 0.0, 0.0), GOOD_COV)
    before = _snapshot(est)
    with pytest.raises(exc, match=match):
        getattr(est, method)(*args)
    after = _snapshot(est)
    np.testing.assert_array_equal(before[0], after[0])
    np.testing.assert_array_equal(before[1], after[1])
    assert before[2:] == after[2:]


def test_errors_name_the_source():
    est = make()
    with pytest.raises(ValueError, match="source 'camera_vo': cov"):
        est.add_odometry(0.0, 1.0, (0, 0, 0), np.eye(2), source="camera_vo")


@pytest.mark.parametrize("bad", [{"backend": "kalman"}, {"late_policy": "drop"}, {"history_window": -1.0},
                                 {"gate_quantile": 1.5}, {"prior_sigma": (1.0, 0.0, 1.0)}])
def test_bad_config_is_refused(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        EstimatorConfig(**bad)


# -- action prior ------------------------------------------------------------------------------------
def test_action_prior_alone_moves_by_the_mean_motion():
    """FORWARD's prior is 0.25 m plus half the LoCoBot noise mean (0.0085 m, 0.021 m, 0.0155 rad)."""
    est = Estimator(EstimatorConfig(gate_quantile=None, motion_sigma_xy=100.0, motion_sigma_yaw=100.0))
    est.reset()
    est.add_action(0.0, 1.0, 1)
    np.testing.assert_allclose(est.state().pose, [0.2585, 0.021, 0.0155], atol=1e-6)
    est.add_action(1.0, 2.0, 3)  # RIGHT: the mirror of LEFT
    assert est.state().pose[2] == pytest.approx(0.0155 - (math.radians(30) + 0.0215), abs=1e-6)


def test_action_prior_of_a_blocked_robot_is_refused():
    """VO says the robot did not move; the FORWARD command's prior disagrees by ~6 sigma: gated."""
    est = make()
    est.add_odometry(0.0, 1.0, (0.0, 0.0, 0.0), np.diag([1e-4, 1e-4, 1e-4]))
    assert est.add_action(0.0, 1.0, 1) is False
    assert est.health()["action"].rejected == 1
    assert abs(est.state().pose[0]) < 1e-3
