"""Regression tests for the faults the CMU Plaza logs and stress runs exposed (issue 13), each on
a small problem with a closed-form or hard-coded expected value."""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest

from fusion import Backend, Estimator, EstimatorConfig, se2, wheel_increment

from .scenarios import make_stream

BACKENDS = [b.value for b in Backend]
ANCHOR = np.array([10.0, 5.0])


def straight_run(est: Estimator, steps: int, dt: float, speed: float, range_offset: float | None,
                 gyro: bool) -> tuple[float, np.ndarray]:
    """Drive along x at `speed` (m/s) with exact wheel odometry every `dt` s; optionally a range to
    ANCHOR, consistent with the truth, `range_offset` s after each wheel stamp, and a bias-free
    gyro at 100 Hz. Returns the last wheel stamp and the true pose there."""
    t = 0.0
    for _ in range(steps):
        if gyro:
            for i in range(1, int(round(dt / 0.01)) + 1):
                est.add_imu(t + i * 0.01, 0.0)
        est.add_wheel(t, t + dt, speed * dt, 0.0)
        t += dt
        if range_offset is not None:
            tr = t + range_offset
            est.add_range(tr, ANCHOR, float(np.hypot(speed * tr - ANCHOR[0], ANCHOR[1])), 0.5)
        est.state()
    return t, np.array([speed * t, 0.0, 0.0])


# -- 1: nodes microseconds apart -------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("offset", [2e-5, -2e-5], ids=["after", "before"])
@pytest.mark.parametrize("gyro", [False, True], ids=["no-gyro", "gyro"])
def test_range_microseconds_from_an_odometry_stamp(backend, offset, gyro):
    """Plaza's ranges land 18-22 us from DR stamps. Such a node once made a gyro-bias link of
    ~1e11 information against a prior of 2500, which the smoothers called singular. Exact
    odometry and ranges consistent with the truth keep the estimate on the truth."""
    est = Estimator(EstimatorConfig(backend=backend))
    est.reset()
    t, end = straight_run(est, 60, 0.1, 0.3, offset, gyro)
    s = est.state(t=t)
    assert s.t == t
    np.testing.assert_allclose(s.pose, end, atol=1e-6)
    assert est.health()["range"].rejected == 0


# -- 2: odometry alone, unobservable global pose -----------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("prior", [(10.0, 10.0, 0.5), (1000.0, 1000.0, 3.0)], ids=["10m", "1km"])
def test_odometry_alone_under_a_wide_prior(backend, prior):
    """A start known to 10 m / 0.5 rad (or 1 km / 3 rad) and tight wheel odometry: the condition
    number of the system is (prior sigma / step sigma)^2, which Cholesky called indeterminate at
    the first query. The estimate is the dead-reckoned path and the yaw variance is the prior's
    plus each step's (headings add): var = p_yaw + sum_k sigma_yaw,k^2."""
    config = EstimatorConfig(backend=backend)
    est = Estimator(config)
    est.reset(cov=np.diag(np.square(prior)))
    rng = np.random.default_rng(0)
    pose = np.zeros(3)
    yaw_var = prior[2] ** 2
    t = 0.0
    for _ in range(200):
        s, th = 0.03, float(rng.normal(0.0, 0.02))
        est.add_wheel(t, t + 0.1, s, th)
        z, cov = wheel_increment(s, th, config.wheel_covariance(s, th),
                                 (config.wheel_lateral_sigma * s + config.wheel_sigma_floor) ** 2)
        pose = se2.compose(pose, z)
        yaw_var += cov[2, 2]
        t += 0.1
        st = est.state()
    np.testing.assert_allclose(st.pose, pose, atol=1e-6)
    # The EKF's motion prior (variance 0.4 rad^2 a step, centred on the odometry) adds 3e-5 of
    # each step's yaw information.
    assert st.cov[2, 2] == pytest.approx(yaw_var, rel=1e-3)


# -- 3: the motion prior does not pull odometry towards zero --------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_an_interval_covered_by_odometry_comes_out_as_that_odometry(backend):
    """VO with covariance 1e-2 against the default random walk (4 m^2 a second) was shrunk by
    1e-2 / 4.01 a step: 1.2 cm after 20 steps. Now the end is the composition of the increments,
    and a node inside an interval (a range at t + 0.5, consistent with the path) sits at the
    constant-twist interpolation exp(0.5 log z)."""
    est = Estimator(EstimatorConfig(backend=backend))
    est.reset()
    rng = np.random.default_rng(1)
    pose = np.zeros(3)
    for k in range(20):
        z = np.array([0.25, 0.0, 0.3]) + rng.normal(0.0, 0.05, 3)
        est.add_odometry(float(k), float(k + 1), z, np.eye(3) * 1e-2)
        mid = se2.compose(pose, se2.exp(0.5 * se2.log(z)))
        est.add_range(k + 0.5, ANCHOR, float(np.hypot(*(mid[:2] - ANCHOR))), 1.0)
        pose = se2.compose(pose, z)
        np.testing.assert_allclose(est.state(t=k + 0.5).pose, mid, atol=1e-6)
    np.testing.assert_allclose(est.state().pose, pose, atol=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_refused_increment_does_not_move_the_estimate(backend):
    """The motion prior follows the interval's odometry, but not one the gate refuses: wheels
    reporting a 1 rad turn while a bias-free gyro reads none are refused, and over that second the
    robot stays where the first wheel reading left it, (0.25, 0), heading 0."""
    est = Estimator(EstimatorConfig(backend=backend, gyro_bias_sigma=1e-4))
    est.reset()
    for k in range(2):
        for i in range(1, 101):
            est.add_imu(k + i * 0.01, 0.0)
    assert est.add_wheel(0.0, 1.0, 0.25, 0.0)
    assert not est.add_wheel(1.0, 2.0, 0.25, 1.0)
    np.testing.assert_allclose(est.state().pose, [0.25, 0.0, 0.0], atol=1e-6)


# -- 4: what the smoothers' cost grew with ---------------------------------------------------------------
@pytest.mark.parametrize("backend", ["isam2", "fixed_lag"])
def test_smoother_holds_one_bias_per_segment_and_reuses_factor_slots(backend):
    """20 s of 10 Hz wheel odometry, 100 Hz gyro and a range 20 us after every wheel stamp (each
    range makes a replay that replaces factors). One bias variable per 1 s segment (21), not one
    per node (401); removed factors' slots are reused, so the smoother's factor list stays the
    size of what it holds (within 10 %) instead of growing with every replay."""
    est = Estimator(EstimatorConfig(backend=backend))
    est.reset()
    straight_run(est, 200, 0.1, 0.3, 2e-5, True)
    sm = est._graph.smoother
    values = sm.calculateEstimate()
    biases = [k for k in values.keys() if gtsam.Symbol(k).chr() == ord("b")]
    factors = sm.getFactors() if backend == "fixed_lag" else sm.getFactorsUnsafe()
    live = sum(1 for i in range(factors.size()) if factors.exists(i))
    if backend == "isam2":
        assert len(biases) == 21
    else:
        assert len(biases) <= 8  # a 6 s lag spans 7 segments, and the newest
    assert factors.size() <= 1.1 * live


# -- 5: every accepted configuration runs; the others are refused ---------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("walk", [0.0, 1e-4])
def test_constant_bias_closed_form(backend, walk):
    """N intervals of dt with VO yaw variance v and gyro white-noise variance q dt each measure the
    bias: z_gyro - dyaw_VO = b dt + noise of variance q dt + v. With a constant bias
    (gyro_bias_walk=0) and a zero-mean prior of variance sigma_b^2, the posterior variance is
    P = 1 / (1 / sigma_b^2 + N dt^2 / (q dt + v)) and, the readings being noise-free, the mean is
    the true bias shrunk towards the prior, b (1 - P / sigma_b^2). With the default walk the
    bias is less certain."""
    n, dt, v, density, sigma_b, bias = 30, 1.0, 1e-4, 0.005, 0.02, 0.01
    config = EstimatorConfig(backend=backend, gyro_bias_walk=walk, gyro_noise_density=density,
                             gyro_bias_sigma=sigma_b)
    est = Estimator(config)
    est.reset()
    t = 0.0
    for k in range(n):
        for i in range(1, 101):
            est.add_imu(t + i * 0.01, 0.1 + bias)
        est.add_odometry(t, t + dt, (0.25, 0.0, 0.1 * dt), np.diag([1e-4, 1e-4, v]))
        t += dt
    s = est.state()
    closed = 1.0 / (1.0 / sigma_b ** 2 + n * dt * dt / (density ** 2 * dt + v))
    if walk == 0.0:
        assert s.gyro_bias_var == pytest.approx(closed, rel=1e-3)
        assert s.gyro_bias == pytest.approx(bias * (1.0 - closed / sigma_b ** 2), rel=1e-3)
    else:
        assert s.gyro_bias_var > 1.01 * closed
        assert s.gyro_bias == pytest.approx(bias, abs=1e-3)


EXTREME = [
    {"gyro_bias_walk": 0.0},
    {"motion_sigma_xy": 1e-6, "motion_sigma_yaw": 1e-6},
    {"motion_sigma_xy": 1e-6},
    {"motion_sigma_yaw": 1e-6},
    {"motion_sigma_xy": 1e3, "motion_sigma_yaw": 1e3},
    {"gyro_bias_walk": 1e-1, "gyro_bias_segment": 0.01},
    {"gyro_bias_segment": 100.0},
    {"gyro_noise_density": 1e-7},
    {"prior_sigma": (1e-9, 1e-9, 1e-9)},
    {"prior_sigma": (1e3, 1e3, 3.0)},
    {"wheel_distance_slip": 0.0, "wheel_yaw_slip": 0.0, "wheel_yaw_scale": 0.0, "wheel_lateral_sigma": 0.0,
     "wheel_sigma_floor": 1e-7},
    {"gate_quantile": None},
    {"history_window": 0.5},
    {"node_tolerance": 0.3},
    {"relinearize_threshold": 1e-6, "relinearize_skip": 1, "smoother_iterations": 3},
    {"wildfire_threshold": 0.0},
]


def shuffled(calls, rng: np.random.Generator, block: float):
    """The calls with their order shuffled inside blocks of `block` seconds (late arrivals)."""
    blocks: dict[int, list] = {}
    for c in calls:
        stamp = c[1][1] if c[0] == "add_odometry" else c[1][0]
        blocks.setdefault(int(math.ceil(stamp / block - 1e-9)), []).append(c)
    return [blocks[b][i] for b in sorted(blocks) for i in rng.permutation(len(blocks[b]))]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("settings", EXTREME, ids=[",".join(s) for s in EXTREME])
def test_every_accepted_config_runs(backend, settings):
    """Extreme configurations the config accepts run a mixed stream (gyro, two odometry sources,
    wheels, positions, headings, ranges; in order and shuffled) with a query after every
    measurement, without an exception, to a finite estimate with a positive-definite covariance.
    Before: gyro_bias_walk=0 and tiny motion sigmas made the smoothers' system indeterminate."""
    config = EstimatorConfig(backend=backend, **settings)
    s = make_stream(np.random.default_rng(2), 25)
    calls = []
    for name, args in s.calls:
        calls.append((name, args))
        if name == "add_position":
            t, xy = args[0], np.asarray(args[1])
            calls.append(("add_range", (t, ANCHOR, float(np.hypot(*(xy - ANCHOR))), 0.3)))
            calls.append(("add_heading", (t + 0.5, 0.0, 4.0)))
            calls.append(("add_wheel", (t - 1.0, t, 0.25, 0.0)))
    for order in [calls, shuffled(calls, np.random.default_rng(3), 2.0)]:
        est = Estimator(config)
        est.reset()
        for name, args in order:
            getattr(est, name)(*args)
            st = est.state()
        assert np.all(np.isfinite(st.pose)) and np.all(np.linalg.eigvalsh(st.cov) > 0)
        assert math.isfinite(st.gyro_bias) and st.gyro_bias_var > 0


@pytest.mark.parametrize("bad,match", [
    ({"gyro_bias_walk": 1e-12}, "gyro_bias_walk"),
    ({"gyro_bias_segment": 0.0}, "gyro_bias_segment"),
    ({"gyro_bias_segment": float("inf")}, "gyro_bias_segment"),
    ({"motion_sigma_xy": 0.0}, "motion_sigma_xy"),
    ({"relinearize_skip": 0}, "relinearize_skip"),
    ({"wildfire_threshold": -0.01}, "wildfire_threshold"),
], ids=lambda v: str(v) if isinstance(v, str) else next(iter(v)))
def test_configs_the_engine_cannot_run_are_refused(bad, match):
    with pytest.raises(ValueError, match=match):
        EstimatorConfig(**bad)
