"""`Estimator.batch()` and `Estimator.add_imu_samples`: a step's measurements processed once give
the estimate of the same measurements added one at a time (bit for bit in the EKF, to the
smoothers' relinearisation tolerance in gtsam), late ones included; bad input is refused whole."""

from __future__ import annotations

import numpy as np
import pytest

from fusion import Backend, Estimator, EstimatorConfig, se2

from .inertial_scenarios import ACCEL_DENSITY, GYRO_DENSITY, feed, make_inertial_stream
from .scenarios import shuffle_in_blocks

BACKENDS = [b.value for b in Backend]
CONVERGED = {"relinearize_threshold": 0.05, "relinearize_skip": 1, "smoother_iterations": 1}
VO_SIGMA = 0.01


def make(backend: str = "ekf", **kw) -> Estimator:
    settings = {} if backend == "ekf" else dict(CONVERGED)
    settings.update(kw)
    est = Estimator(EstimatorConfig(backend=backend, accel_noise_density=ACCEL_DENSITY,
                                    gyro_noise_density=GYRO_DENSITY, accel_bias_walk=0.0, **settings))
    est.reset()
    return est


def stepped_calls(seed: int, steps: int, accel: bool = True) -> list[list]:
    """Per 1 s step: its IMU samples, a VO increment of the true motion with 1 cm / 0.01 rad noise,
    the wheels' reading and the zero-velocity update at its end, in that order."""
    rng = np.random.default_rng(seed)
    s = make_inertial_stream(rng, steps, accel_bias=(0.06, -0.04), accel=accel)
    poses = [np.zeros(3)] + s.truth
    groups: list[list] = [[c for c in s.calls if c[0] == "add_stationary" and c[1] == (0.0,)]]
    t0 = 0.0
    for k, t1 in enumerate(s.stamps):
        imu = [c for c in s.calls if c[0] == "add_imu" and t0 < c[1][0] <= t1 + 1e-9]
        zupt = [c for c in s.calls if c[0] == "add_stationary" and c[1][-1] == t1]
        inc = se2.between(poses[k], poses[k + 1])
        vo = ("add_odometry", (t0, t1, inc + VO_SIGMA * rng.standard_normal(3), np.eye(3) * VO_SIGMA ** 2, "vo"))
        wheel = ("add_wheel", (t0, t1, float(np.hypot(inc[0], inc[1])), float(inc[2])))
        groups.append(imu + [vo, wheel] + zupt)
        t0 = t1
    return groups


def feed_batched(est: Estimator, groups: list[list], samples: bool = False) -> None:
    """Each group inside one batch(); with `samples`, its IMU calls as one add_imu_samples."""
    for g in groups:
        with est.batch():
            imu = [c for c in g if c[0] == "add_imu"]
            if samples and imu:
                t = np.array([c[1][0] for c in imu])
                w = np.array([c[1][1] for c in imu])
                a = None if imu[0][1][2] is None else np.array([c[1][2] for c in imu])
                assert est.add_imu_samples(t, w, a) == len(imu)
                g = [c for c in g if c[0] != "add_imu"]
            feed(est, g)


def assert_same(a: Estimator, b: Estimator, exact: bool) -> None:
    sa, sb = a.state(), b.state()
    assert sa.t == sb.t
    if exact:
        np.testing.assert_array_equal(sa.pose, sb.pose)
        np.testing.assert_array_equal(sa.cov, sb.cov)
        if sa.velocity is not None:
            np.testing.assert_array_equal(sa.velocity, sb.velocity)
            np.testing.assert_array_equal(sa.accel_bias, sb.accel_bias)
    else:
        # Factors added in another order are linearised at other points (the smoothers relinearise
        # only beyond relinearize_threshold): equal to a few per cent of the covariance's scale.
        np.testing.assert_allclose(sa.pose, sb.pose, atol=1e-3)
        np.testing.assert_allclose(sa.cov, sb.cov, rtol=0.02, atol=0.02 * float(np.max(np.diag(sa.cov))))
        if sa.velocity is not None:
            np.testing.assert_allclose(sa.velocity, sb.velocity, atol=1e-3)
    ha, hb = a.health(), b.health()
    assert {k: (v.accepted, v.rejected) for k, v in ha.items()} == {k: (v.accepted, v.rejected) for k, v in hb.items()}


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("accel", [True, False], ids=["accel", "gyro-only"])
def test_batched_steps_equal_one_call_at_a_time(backend, accel):
    groups = stepped_calls(3, 12, accel=accel)
    single = make(backend)
    feed(single, [c for g in groups for c in g])
    batched = make(backend)
    feed_batched(batched, groups)
    samples = make(backend)
    feed_batched(samples, groups, samples=True)
    assert_same(single, batched, exact=backend == "ekf")
    assert_same(single, samples, exact=backend == "ekf")
    assert single.nodes == batched.nodes == samples.nodes
    # Every one of the 12 steps was processed: the newest node is the last step's end.
    assert single.state().t == pytest.approx(12.0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_late_measurements_inside_a_batch_equal_in_order(backend):
    groups = stepped_calls(8, 9)
    calls = [c for g in groups for c in g]
    in_order = make(backend, history_window=10.0)
    feed(in_order, calls)
    shuffled = shuffle_in_blocks(calls, lambda c: c[1][-1 if c[0] == "add_stationary" else 0],
                                 np.random.default_rng(1))
    assert shuffled != calls
    late = make(backend, history_window=10.0)
    for i in range(0, len(shuffled), 37):  # batches that cut across steps
        with late.batch():
            feed(late, shuffled[i:i + 37])
    assert_same(in_order, late, exact=False)
    if backend == "ekf":
        np.testing.assert_allclose(in_order.state().pose, late.state().pose, atol=1e-9)


def test_inside_a_batch_adds_queue_and_queries_process():
    def steps(est):
        for i in range(1, 11):
            yield est.add_imu(0.1 * i, 0.0)
        yield est.add_odometry(0.0, 1.0, (0.25, 0.0, 0.0), np.eye(3) * 1e-4)
        # 1 m where the first source said 0.25 m, both to 1 cm: the gate refuses it.
        yield est.add_odometry(0.0, 1.0, (1.0, 0.0, 0.0), np.eye(3) * 1e-4, source="vo2")

    eager = make()
    assert list(steps(eager))[-1] is False
    est = make()
    with est.batch():
        assert all(steps(est))  # queued, not decided
        assert est._pending is not None
        assert est.health()["vo2"].rejected == 1  # a query processes what is queued
        assert est._pending is None
        assert est.add_wheel(0.0, 1.0, 0.25, 0.0) is True
    assert est.health()["vo2"].rejected == 1
    np.testing.assert_allclose(est.state().pose, [0.25, 0.0, 0.0], atol=0.02)


def test_fixes_watched_by_a_gate_recovery_are_decided_at_once():
    est = Estimator(EstimatorConfig(gate_recovery=(6, 10)))
    est.reset(cov=np.diag([1e-6, 1e-6, 1e-6]))
    with est.batch():
        est.add_wheel(0.0, 0.1, 0.0, 0.0)
        # 5 m off a pose known to 1 mm: refused, and the call says so inside the batch too.
        assert est.add_position(0.1, (5.0, 0.0), np.eye(2) * 0.01) is False
        assert est.add_position(0.1, (0.0, 0.0), np.eye(2) * 0.01, source="gps2") is True


def test_what_was_queued_before_an_exception_is_processed():
    est = make()
    with pytest.raises(ValueError, match="delta"):
        with est.batch():
            est.add_odometry(0.0, 1.0, (0.25, 0.0, 0.0), np.eye(3) * 1e-4)
            est.add_odometry(1.0, 2.0, (np.nan, 0.0, 0.0), np.eye(3) * 1e-4)
    s = est.state()
    assert est.nodes == [0.0, 1.0] and s.t == 1.0
    np.testing.assert_allclose(s.pose, [0.25, 0.0, 0.0], atol=1e-9)
    with est.batch():
        with est.batch():  # nested: the outermost block processes
            est.add_odometry(1.0, 2.0, (0.25, 0.0, 0.0), np.eye(3) * 1e-4)
        assert est._pending is not None
    np.testing.assert_allclose(est.state().pose, [0.5, 0.0, 0.0], atol=1e-9)


BAD_SAMPLES = [
    ((np.array([0.1, 0.3, 0.2]), np.zeros(3), None), ValueError, "strictly increasing"),
    ((np.array([0.1, 0.2]), np.zeros(3), None), ValueError, "gyro_z must have shape"),
    ((np.array([0.1, 0.2]), np.array([0.0, np.nan]), None), ValueError, "gyro_z must be finite"),
    ((np.array([0.1, 0.2]), np.zeros(2), np.zeros((2, 3))), ValueError, "accel_xy must have shape"),
    ((np.array([0.1, 0.2]), np.zeros(2), np.zeros((3, 2))), ValueError, "accel_xy must have shape"),
    ((np.array([[0.1, 0.2]]), np.zeros(2), None), ValueError, "t must have shape"),
    ((["a", "b"], np.zeros(2), None), TypeError, "t must be numeric"),
]


@pytest.mark.parametrize("args,exc,match", BAD_SAMPLES, ids=[m for _, _, m in BAD_SAMPLES])
def test_bad_samples_raise_and_add_nothing(args, exc, match):
    est = make()
    est.add_odometry(0.0, 1.0, (0.25, 0.0, 0.0), np.eye(3) * 1e-4)
    before = est.state()
    with pytest.raises(exc, match=match):
        est.add_imu_samples(*args)
    after = est.state()
    np.testing.assert_array_equal(before.cov, after.cov)
    assert "imu" not in est.health() and after.velocity is None


def test_samples_that_overlap_the_history_equal_single_adds():
    """Samples from 0.5 s to 1.5 s when the estimator already has 1.0 s: the older ones change an
    applied interval (a replay), the newer ones take the fast path; the result is add_imu's."""
    ref, fast = make(), make()
    for est in (ref, fast):
        est.add_odometry(0.0, 1.0, (0.25, 0.0, 0.0), np.eye(3) * 1e-4)
        for i in range(1, 6):
            est.add_imu(0.1 * i, 0.02)
    t = np.round(0.5 + 0.1 * np.arange(1, 11), 12)
    w = 0.02 + 0.001 * np.arange(10)
    for ti, wi in zip(t.tolist(), w.tolist()):
        ref.add_imu(ti, wi)
    assert fast.add_imu_samples(t, w) == 10
    assert_same(ref, fast, exact=True)
    # Older than the history window: refused and counted as late, like add_imu's.
    small = make(history_window=2.0)
    small.add_odometry(0.0, 5.0, (1.0, 0.0, 0.0), np.eye(3) * 1e-4)
    assert small.add_imu_samples(np.array([1.0, 1.1, 5.1]), np.zeros(3)) == 1
    assert small.health()["imu"].late == 2
