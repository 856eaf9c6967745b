"""Gate recovery (`EstimatorConfig.gate_recovery`): once the state is wrong, the gate refuses the
fixes that would correct it; after k of the last n fixes of a source are refused the estimator
widens its pose by the refused innovations and gates the window again. Small problems with
closed-form figures."""

from __future__ import annotations

import numpy as np
import pytest

from fusion import Estimator, EstimatorConfig, Recovery

DT = 0.1  # s between wheel rows and fixes
SIGMA = 0.1  # m, the fixes' standard deviation


def standing_with_fixes(config: EstimatorConfig, fixes: list[np.ndarray]) -> Estimator:
    """A robot that stands at the origin (wheels report no motion every DT) and is told by a
    position source where it is, one fix per wheel row; its reset pose is known to 1 mm."""
    est = Estimator(config)
    est.reset(t=0.0, pose=(0.0, 0.0, 0.0), cov=np.diag([1e-6, 1e-6, 1e-6]))
    for k, z in enumerate(fixes, start=1):
        est.add_wheel((k - 1) * DT, k * DT, 0.0, 0.0)
        est.add_position(k * DT, z, np.eye(2) * SIGMA ** 2, source="gps")
    return est


def test_a_wrong_state_is_recovered_from_after_k_of_n_refused():
    """The robot was carried 5 m along x before the reset (a kidnapping): every fix says (5, 0).
    Without recovery the gate refuses them all for ever. With (6, 10), the 10th refusal triggers:
    the window is widened at the first fix's node by the refused fixes' mean squared innovation
    per axis, (5^2 + 0^2) / 2 = 12.5 m^2, and gated again: the first fix then has NIS
    25 / 12.5 = 2 and every later one agrees."""
    fixes = [np.array([5.0, 0.0])] * 20
    stuck = standing_with_fixes(EstimatorConfig(gate_recovery=None), fixes)
    assert stuck.health()["gps"].accepted == 0
    np.testing.assert_allclose(stuck.state().pose, [0.0, 0.0, 0.0], atol=1e-6)

    est = standing_with_fixes(EstimatorConfig(gate_recovery=(6, 10)), fixes)
    [rec] = est.recoveries
    assert isinstance(rec, Recovery)
    assert (rec.t, rec.source, rec.refused, rec.of) == (pytest.approx(DT), "gps", 10, 10)
    assert rec.sigma_xy == pytest.approx(np.sqrt(12.5), rel=1e-6) and rec.sigma_yaw == 0.0
    assert est.health()["gps"].accepted == 20
    state = est.state()
    np.testing.assert_allclose(state.pose[:2], [5.0, 0.0], atol=0.01)
    # 20 fixes of 0.1 m on one pose that the wheels keep still: sigma 0.1 / sqrt(20) = 2.2 cm.
    assert np.sqrt(state.cov[0, 0]) == pytest.approx(SIGMA / np.sqrt(20), rel=0.05)


def test_isolated_outliers_never_trigger_a_recovery():
    """Every other fix 5 m off: 5 of each 10 refused, below k = 6; the state stays at the truth."""
    fixes = [np.array([5.0, 0.0]) if k % 2 else np.array([0.0, 0.0]) for k in range(40)]
    est = standing_with_fixes(EstimatorConfig(gate_recovery=(6, 10)), fixes)
    assert est.recoveries == []
    h = est.health()["gps"]
    assert (h.accepted, h.rejected) == (20, 20)
    np.testing.assert_allclose(est.state().pose[:2], [0.0, 0.0], atol=0.05)


def test_the_next_recovery_needs_n_new_fixes():
    """A source that is recovered from and then stays right does not trigger again, and a second
    kidnapping (to (5, 5)) is recovered from again, from its own first fix."""
    fixes = [np.array([5.0, 0.0])] * 20 + [np.array([5.0, 5.0])] * 20
    est = standing_with_fixes(EstimatorConfig(gate_recovery=(6, 10)), fixes)
    first, second = est.recoveries
    assert first.t == pytest.approx(1 * DT) and second.t == pytest.approx(21 * DT)
    assert second.sigma_xy == pytest.approx(np.sqrt(12.5), abs=0.05)
    np.testing.assert_allclose(est.state().pose[:2], [5.0, 5.0], atol=0.01)


def test_heading_recovery_widens_yaw():
    """Heading fixes of 1 rad (sigma 0.01) against a reset yaw of 0 known to 1 mrad: the recovery
    widens yaw by the mean squared innovation, 1 rad^2, and the yaw follows the fixes."""
    est = Estimator(EstimatorConfig(gate_recovery=(3, 5)))
    est.reset(t=0.0, cov=np.diag([1e-6, 1e-6, 1e-6]))
    for k in range(1, 11):
        est.add_wheel((k - 1) * DT, k * DT, 0.0, 0.0)
        est.add_heading(k * DT, 1.0, 0.01 ** 2, source="compass")
    [rec] = est.recoveries
    assert rec.sigma_yaw == pytest.approx(1.0, rel=1e-6) and rec.sigma_xy == 0.0
    assert est.state().pose[2] == pytest.approx(1.0, abs=0.01)


@pytest.mark.parametrize("backend", ["isam2", "fixed_lag"])
def test_smoothers_get_the_filters_decisions(backend):
    """The filter gates for every backend: after the recovery the smoothers hold the same 20
    accepted fixes as factors."""
    fixes = [np.array([5.0, 0.0])] * 20
    est = standing_with_fixes(EstimatorConfig(backend=backend, gate_recovery=(6, 10)), fixes)
    assert len(est.recoveries) == 1
    assert est.health()["gps"].accepted == 20


@pytest.mark.parametrize("bad", [(0, 10), (11, 10), (6,), (6.0, 10), "6/10", (True, 10)])
def test_bad_gate_recovery_is_refused(bad):
    with pytest.raises(ValueError, match="gate_recovery"):
        EstimatorConfig(gate_recovery=bad)
