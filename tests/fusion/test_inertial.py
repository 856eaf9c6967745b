"""The accelerometer in the estimator (fusion.inertial): closed-form steps, zero-velocity
updates, a learned bias, consistency, late arrival, bad input, and the unchanged gyro-only path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion import Backend, Estimator, EstimatorConfig, metrics, se2
from fusion.inertial import AccelBuffer, preintegrate

from .inertial_scenarios import ACCEL_DENSITY, FORWARD, GYRO_DENSITY, LEFT, RATE, feed, make_inertial_stream
from .scenarios import make_stream, shuffle_in_blocks

BACKENDS = [b.value for b in Backend]
CONVERGED = {"relinearize_threshold": 0.05, "relinearize_skip": 1, "smoother_iterations": 1}
BIAS = np.array([0.06, -0.04])


def make(backend: str = "ekf", **kw) -> Estimator:
    cfg = dict(accel_noise_density=ACCEL_DENSITY, gyro_noise_density=GYRO_DENSITY, accel_bias_walk=0.0)
    cfg.update(kw)
    est = Estimator(EstimatorConfig(backend=backend, **cfg))
    est.reset()
    return est


# -- preintegration -------------------------------------------------------------------------------
def test_preintegration_of_constant_acceleration_and_bias_jacobians():
    # a = 0.4 m/s^2 along x for 1 s, no rotation: dv = a T, dp = a T^2 / 2, B_v = T I, B_p = T^2/2 I;
    # white-noise covariance q^2 [[T^3/3, T^2/2], [T^2/2, T]] per axis.
    buf = AccelBuffer()
    for k in range(1, 11):
        buf.add(0.1 * k, (0.4, 0.0), 0.0)
    m = preintegrate(buf, 0.0, 1.0, 0.03)
    np.testing.assert_allclose(m.dv, [0.4, 0.0], atol=1e-12)
    np.testing.assert_allclose(m.dp, [0.2, 0.0], atol=1e-12)
    np.testing.assert_allclose(m.Bv, np.eye(2), atol=1e-12)
    np.testing.assert_allclose(m.Bp, 0.5 * np.eye(2), atol=1e-12)
    np.testing.assert_allclose(np.diag(m.cov), 0.03 ** 2 * np.array([1 / 3, 1 / 3, 1.0, 1.0]))
    assert m.cov[0, 2] == pytest.approx(0.03 ** 2 / 2)
    # A quarter turn at a constant rate turns a constant body-x acceleration into the chord
    # direction: dv = a T (sin(pi/2), 1 - cos(pi/2)) / (pi/2) in the limit of many samples.
    buf = AccelBuffer()
    n = 2000
    for k in range(1, n + 1):
        buf.add(k / n, (1.0, 0.0), math.pi / 2)
    m = preintegrate(buf, 0.0, 1.0, 0.03)
    np.testing.assert_allclose(m.dv, [2 / math.pi, 2 / math.pi], atol=1e-6)
    assert preintegrate(buf, 0.0, 1.5, 0.03) is None  # not covered: no measurement


@pytest.mark.parametrize("backend", BACKENDS)
def test_noise_free_forward_step_ends_where_the_accelerations_say(backend):
    # From rest to rest along s(tau): the double integral of the piecewise-constant acceleration is
    # the trapezoid rule on the velocity, exact on a full cosine period, so dx = d exactly.
    s = make_inertial_stream(np.random.default_rng(0), 1, accel_bias=(0.0, 0.0), gyro_bias=0.0, actions=[FORWARD],
                             noise=False)
    d = s.truth[0][0]
    est = make(backend, **({} if backend == "ekf" else CONVERGED))
    feed(est, s.calls)
    st = est.state()
    # The pose's random walk (2 m/sqrt(s), centred on no motion) is information too, pulling the
    # estimate back by the variance ratio (q^2 T^3 / 3) / (2^2 T), 1e-4 of d at most.
    np.testing.assert_allclose(st.pose, [d, 0.0, 0.0], atol=1e-4 * d)
    np.testing.assert_allclose(st.velocity, [0.0, 0.0], atol=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_velocity_mid_step_and_zero_velocity_updates_pin_it(backend):
    s = make_inertial_stream(np.random.default_rng(0), 1, accel_bias=(0.0, 0.0), gyro_bias=0.0, actions=[FORWARD],
                             noise=False)
    d = s.truth[0][0]
    est = make(backend, **({} if backend == "ekf" else CONVERGED))
    feed(est, s.calls[:-1])  # everything but the final zero-velocity update
    est.add_heading(0.5, 0.0, 1.0)  # a weak fix makes a node mid-step
    # Half-way through s(tau) the velocity peaks at 2 d / T. Until the next zero-velocity update
    # the bias (prior 0.1 m/s^2) is not separated from it, and the velocity's random walk (2
    # m/s/sqrt(s), centred on no change) pulls it back by about (0.1 * 0.5)^2 / (2^2 * 0.5) = 1e-3.
    np.testing.assert_allclose(est.state(0.5).velocity, [2.0 * d, 0.0], rtol=3e-3, atol=1e-6)
    est.add_stationary(1.0)
    st = est.state()
    sigma = est.config.zero_velocity_sigma
    np.testing.assert_allclose(st.velocity, [0.0, 0.0], atol=1e-6)
    assert np.all(np.sqrt(np.diag(st.velocity_cov)) <= sigma * 1.0001)


@pytest.mark.parametrize("backend", BACKENDS)
def test_standing_interval_pins_pose_and_velocity(backend):
    est = make(backend)
    for k in range(1, 101):
        est.add_imu(0.01 * k, 0.0, (0.3, 0.0))  # a standing base whose accelerometer reads 0.3 m/s^2
    est.add_stationary(0.0, 1.0)
    st = est.state()
    assert st.t == 1.0
    np.testing.assert_allclose(st.pose, 0.0, atol=5e-3)
    np.testing.assert_allclose(st.velocity, 0.0, atol=5e-3)
    # The reading can only be bias: it is learned from the one standing second.
    assert st.accel_bias[0] == pytest.approx(0.3, abs=3 * math.sqrt(st.accel_bias_cov[0, 0]))


@pytest.mark.parametrize("backend", BACKENDS)
def test_accelerometer_bias_is_learned(backend):
    s = make_inertial_stream(np.random.default_rng(3), 30, accel_bias=BIAS)
    est = make(backend)
    feed(est, s.calls)
    st = est.state()
    sd = np.sqrt(np.diag(st.accel_bias_cov))
    assert np.all(sd < 0.01)  # from the prior's 0.1 m/s^2
    assert np.all(np.abs(st.accel_bias - BIAS) < 3 * sd)


# -- consistency (Monte Carlo) --------------------------------------------------------------------
@pytest.mark.parametrize("backend,runs", [("ekf", 30), ("isam2", 10), ("fixed_lag", 10)])
def test_nees_with_velocity_and_accelerometer_bias_inside_chi2_band(backend, runs):
    steps = 40
    nees = np.zeros((runs, steps))
    bias_nees = []
    for r in range(runs):
        # The accelerometer alone cannot tell a scale-factor error from a shorter move: only
        # odometry calibrates it (test_scale_factor_is_learned_against_odometry), so without
        # odometry it is taken as known, and here it is 0.
        s = make_inertial_stream(np.random.default_rng(100 + r), steps, accel_bias=BIAS)
        est = make(backend, gate_quantile=None)
        k = 0
        for name, args in s.calls:
            getattr(est, name)(*args)
            if name == "add_stationary" and k < steps and abs(args[-1] - s.stamps[k]) < 1e-9:
                st = est.state()
                nees[r, k] = metrics.nees(metrics.pose_error(st.pose, s.truth[k]), st.cov)
                k += 1
        bias_nees.append(metrics.nees(st.accel_bias - BIAS, st.accel_bias_cov))
    lo, hi = metrics.chi2_band(3, runs)
    per_step = nees.mean(axis=0)
    inside = np.mean((per_step > lo) & (per_step < hi))
    assert inside >= 0.85, f"{backend}: only {inside:.0%} of steps inside the NEES band [{lo:.2f}, {hi:.2f}]"
    assert lo < nees.mean() < hi
    lo2, hi2 = metrics.chi2_band(2, runs)
    assert lo2 < np.mean(bias_nees) < hi2


# -- out of order -----------------------------------------------------------------------------------
def with_odometry(rng: np.random.Generator, s, sigma: float) -> list:
    """`s.calls` with a VO increment of each step's true motion (noise `sigma` m, sigma / 2 rad,
    as its covariance says) just before the step's closing zero-velocity update."""
    poses = [np.zeros(3)] + s.truth
    out, k = [], 0
    for c in s.calls:
        if c[0] == "add_stationary" and c[1][-1] > 0:
            inc = se2.between(poses[k], poses[k + 1])
            std = np.array([sigma, sigma, 0.5 * sigma])
            out.append(("add_odometry", (s.stamps[k] - 1.0, s.stamps[k], inc + std * rng.standard_normal(3),
                                         np.diag(std ** 2), "vo")))
            k += 1
        out.append(c)
    return out


@pytest.mark.parametrize("backend,runs", [("ekf", 30), ("isam2", 8), ("fixed_lag", 8)])
def test_scale_factor_is_learned_against_odometry(backend, runs):
    """Scale-factor errors drawn from the estimator's prior (5 % per axis), VO of 2 cm per step: the
    pose NEES stays in its band, and the forward scale, which the FORWARD moves observe, is
    learned to about 2 % in 40 steps, consistently (its NEES near 1); the lateral one, never
    excited by a differential-drive base, keeps its prior."""
    steps, sigma_s = 40, EstimatorConfig().accel_scale_sigma
    nees = np.zeros((runs, steps))
    scale_nees, sd = [], []
    for r in range(runs):
        rng = np.random.default_rng(500 + r)
        scale = sigma_s * rng.standard_normal(2)
        s = make_inertial_stream(rng, steps, accel_bias=BIAS, accel_scale=scale)
        est = make(backend, gate_quantile=None)
        k = 0
        for name, args in with_odometry(rng, s, 0.02):
            getattr(est, name)(*args)
            if name == "add_stationary" and k < steps and abs(args[-1] - s.stamps[k]) < 1e-9:
                st = est.state()
                nees[r, k] = metrics.nees(metrics.pose_error(st.pose, s.truth[k]), st.cov)
                k += 1
        scale_nees.append((st.accel_scale[0] - scale[0]) ** 2 / st.accel_scale_cov[0, 0])
        sd.append(np.sqrt(np.diag(st.accel_scale_cov)))
    lo, hi = metrics.chi2_band(3, runs)
    per_step = nees.mean(axis=0)
    assert np.mean((per_step > lo) & (per_step < hi)) >= 0.8
    sd = np.mean(sd, axis=0)
    assert 0.01 < sd[0] < 0.03 and sd[1] == pytest.approx(sigma_s, rel=0.1)
    lo1, hi1 = metrics.chi2_band(1, runs)
    assert lo1 < np.mean(scale_nees) < hi1 * 1.3


@pytest.mark.parametrize("backend", BACKENDS)
def test_wheels_do_not_calibrate_the_scale(backend):
    """Wheels that read 10 % long (a tyre-radius error) against a true accelerometer: were they a
    scale reference, the accelerometer's scale would be learned as -9 %; it stays at its prior."""
    s = make_inertial_stream(np.random.default_rng(21), 30, accel_bias=BIAS, actions=[FORWARD] * 30)
    poses = [np.zeros(3)] + s.truth
    calls, k = [], 0
    for c in s.calls:
        if c[0] == "add_stationary" and c[1][-1] > 0:
            inc = se2.between(poses[k], poses[k + 1])
            calls.append(("add_wheel", (s.stamps[k] - 1.0, s.stamps[k], 1.1 * float(np.hypot(inc[0], inc[1])),
                                        float(inc[2]))))
            k += 1
        calls.append(c)
    est = make(backend)
    feed(est, calls)
    st = est.state()
    np.testing.assert_allclose(st.accel_scale, [0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(np.sqrt(np.diag(st.accel_scale_cov)), EstimatorConfig().accel_scale_sigma, rtol=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_calibrated_scale_prior_removes_the_scale_error_without_odometry(backend):
    """A base whose accelerometer reads 5 % long on x (gravity through its pitch), 20 FORWARD
    steps, no odometry: with the scale prior at 0 the end point is off by about 5 % of the 4.8 m
    travelled; with the prior at the calibrated 0.05 (sigma 1 %) it ends where the same readings
    of a base without the scale error end with the prior at 0 (the same noise draws), and the
    scale stays at its prior (nothing here observes it)."""
    def end(scale, prior):
        s = make_inertial_stream(np.random.default_rng(8), 20, accel_bias=BIAS, accel_scale=np.array(scale),
                                 actions=[FORWARD] * 20)
        est = make(backend, accel_scale_prior=prior, accel_scale_sigma=0.01)
        feed(est, s.calls)
        st = est.state()
        np.testing.assert_allclose(st.accel_scale, prior, atol=1e-9)
        return st.pose[:2] - s.truth[-1][:2]

    reference = end((0.0, 0.0), (0.0, 0.0))
    assert np.hypot(*(end((0.05, 0.0), (0.0, 0.0)) - reference)) > 0.15
    assert np.hypot(*(end((0.05, 0.0), (0.05, 0.0)) - reference)) < 0.03


def test_accel_scale_prior_is_checked():
    for bad in ((0.6, 0.0), (float("nan"), 0.0), (0.1,), "0.05", (True, 0.0)):
        with pytest.raises(ValueError, match="accel_scale_prior"):
            EstimatorConfig(accel_scale_prior=bad)
    assert EstimatorConfig(accel_scale_prior=[0.05, -0.01]).accel_scale_prior == (0.05, -0.01)


@pytest.mark.parametrize("backend", BACKENDS)
def test_late_and_shuffled_accelerations_equal_in_order(backend):
    s = make_inertial_stream(np.random.default_rng(11), 8, accel_bias=BIAS)
    settings = {} if backend == "ekf" else CONVERGED
    in_order = make(backend, history_window=10.0, **settings)
    feed(in_order, s.calls)
    calls = list(s.calls)
    shuffled = shuffle_in_blocks(calls, lambda c: c[1][-1 if c[0] == "add_stationary" else 0],
                                 np.random.default_rng(5))
    assert shuffled != calls
    late = make(backend, history_window=10.0, **settings)
    feed(late, shuffled)
    a, b = in_order.state(), late.state()
    tol = 1e-9 if backend == "ekf" else 1e-3
    np.testing.assert_allclose(a.pose, b.pose, atol=tol)
    np.testing.assert_allclose(a.velocity, b.velocity, atol=tol)
    np.testing.assert_allclose(a.accel_bias, b.accel_bias, atol=tol)
    np.testing.assert_allclose(a.cov, b.cov, rtol=1e-9 if backend == "ekf" else 0.02, atol=1e-12)
    ha, hb = in_order.health(), late.health()
    assert {k: (v.accepted, v.rejected) for k, v in ha.items()} == {k: (v.accepted, v.rejected) for k, v in hb.items()}


@pytest.mark.parametrize("backend", BACKENDS)
def test_first_acceleration_arriving_late_equals_in_order(backend):
    # The odometry comes first and the IMU samples after it, newest first: the first acceleration
    # turns the velocity states on (a replay of the window), every later one replays again.
    s = make_inertial_stream(np.random.default_rng(2), 3, accel_bias=BIAS, zupt=False, actions=[FORWARD, LEFT, FORWARD])
    settings = {} if backend == "ekf" else CONVERGED
    vo = ("add_odometry", (0.0, 3.0, s.truth[-1], np.eye(3) * 1e-2, "vo"))
    in_order = make(backend, history_window=10.0, **settings)
    feed(in_order, s.calls + [vo])
    late = make(backend, history_window=10.0, **settings)
    feed(late, [vo])
    assert late.state().velocity is None
    feed(late, s.calls[::-1])
    a, b = in_order.state(), late.state()
    tol = 1e-9 if backend == "ekf" else 1e-3
    np.testing.assert_allclose(a.pose, b.pose, atol=tol)
    np.testing.assert_allclose(a.velocity, b.velocity, atol=tol)


# -- gating, bad input, the gyro-only path ------------------------------------------------------------
def test_accelerometer_spike_is_gated_and_counted():
    s = make_inertial_stream(np.random.default_rng(4), 6, accel_bias=BIAS, actions=[FORWARD] * 6)
    calls = list(s.calls)
    i = next(j for j, c in enumerate(calls) if c[0] == "add_imu" and c[1][0] > 3.3)
    t, w, a = calls[i][1]
    calls[i] = ("add_imu", (t, w, (a[0] + 80.0, a[1])))  # a knock on the chassis
    est = make()
    feed(est, calls)
    h = est.health()["accel"]
    assert (h.accepted, h.rejected) == (5, 1)
    assert np.all(np.abs(est.state().accel_bias - BIAS) < 0.05)


BAD_CALLS = [
    ("add_imu", (1.5, 0.0, (np.nan, 0.0)), ValueError, "accel_xy"),
    ("add_imu", (1.5, 0.0, (0.0, 0.0, 0.0)), ValueError, "accel_xy"),
    ("add_imu", (1.5, 0.0, "ab"), TypeError, "accel_xy"),
    ("add_stationary", (2.0, 1.5), ValueError, "t1"),
    ("add_stationary", ("now",), TypeError, "t0"),
    ("add_stationary", (1.0, np.inf), ValueError, "t1"),
    ("add_stationary", (1.0, 2.0, "imu"), ValueError, "reserved"),
    ("add_stationary", (1.0, 2.0, ""), TypeError, "source"),
]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("method,args,exc,match", BAD_CALLS, ids=[f"{c[0]}-{i}" for i, c in enumerate(BAD_CALLS)])
def test_bad_input_raises_and_leaves_state_unchanged(backend, method, args, exc, match):
    est = make(backend)
    for i in range(1, 11):
        est.add_imu(0.1 * i, 0.0)
    est.add_odometry(0.0, 1.0, (0.25, 0.0, 0.0), np.eye(3) * 1e-4)
    before = est.state()
    with pytest.raises(exc, match=match):
        getattr(est, method)(*args)
    after = est.state()
    np.testing.assert_array_equal(before.pose, after.pose)
    np.testing.assert_array_equal(before.cov, after.cov)
    assert after.velocity is None and est.nodes == [0.0, 1.0]  # the velocity states were not turned on


@pytest.mark.parametrize("backend", BACKENDS)
def test_without_accelerations_the_state_has_no_velocity_and_is_the_gyro_only_one(backend):
    s = make_stream(np.random.default_rng(7), 20)
    plain = Estimator(EstimatorConfig(backend=backend, gyro_noise_density=GYRO_DENSITY))
    plain.reset()
    explicit = Estimator(EstimatorConfig(backend=backend, gyro_noise_density=GYRO_DENSITY))
    explicit.reset()
    feed(plain, s.calls)
    feed(explicit, [(n, a + (None,)) if n == "add_imu" else (n, a) for n, a in s.calls])
    a, b = plain.state(), explicit.state()
    assert a.velocity is None and b.velocity is None
    np.testing.assert_array_equal(a.pose, b.pose)
    np.testing.assert_array_equal(a.cov, b.cov)
    assert "accel" not in plain.health()
    # The filter keeps the plain layout: pose, gyro bias and 3 per clone.
    assert (plain._ekf.dim - 4) % 3 == 0 and plain._ekf.base == 4


def test_standing_robot_at_rate_and_default_config():
    # The defaults run a 100 Hz accelerometer with vibration-level noise without complaint.
    est = Estimator()
    est.reset()
    rng = np.random.default_rng(0)
    for step in range(3):
        for k in range(1, int(RATE) + 1):
            est.add_imu(step + k / RATE, 0.0, tuple(0.3 * rng.standard_normal(2)))
        est.add_stationary(float(step), float(step + 1))
    assert est.health()["accel"].accepted == 3
    assert np.all(np.abs(est.state().pose) < 0.01)
