"""Every backend on the CMU Plaza logs shipped with gtsam, against dead reckoning and a
plain-gtsam iSAM2 reference with the same noise. CI runs the first SLICE rows of each log; the
whole logs are marked slow."""

from __future__ import annotations

import numpy as np
import pytest

from fusion import Backend, metrics, se2
from fusion.datasets import (PLAZA_LOGS, calibrate_ranges, dead_reckoning, inject_nlos, load_plaza, plaza_data_dir,
                             true_ranges)
from fusion.plaza import RANGE_GATE, other_log, plaza_config, run_estimator, run_gtsam_reference

if not all((plaza_data_dir() / f"{name}_.mat").is_file() for name in PLAZA_LOGS):
    pytest.skip("this gtsam wheel ships no Plaza data", allow_module_level=True)

BACKENDS = [b.value for b in Backend]
SLICE = 600  # DR rows: 60 s of Plaza2, 120 s of Plaza1
# Plaza1 has no range for 97 s from t = 947 s (DR row 4735). After it the pose is known to about
# 3 m, and the first NLOS range can pass any gate that keeps the clean ones (seed 0 does).
PLAZA1_GAP_END_ROW = 5212  # the first DR row after the gap (t = 1043 s)
PLAZA1_AFTER_GAP = 5700  # DR rows: 100 s past the gap


def false_alarms_allowed(clean: int) -> float:
    """Clean ranges the gate may refuse: three times its nominal rate, 1 - RANGE_GATE (on the
    whole of Plaza1 it refuses 1 of 3529)."""
    return 3.0 * (1.0 - RANGE_GATE) * clean


@pytest.fixture(scope="module")
def logs():
    return {name: load_plaza(name) for name in PLAZA_LOGS}


@pytest.fixture(scope="module")
def calibrations(logs):
    """Each log's ranges corrected with the scale fitted on the other one."""
    return {name: calibrate_ranges(logs[other_log(name)]) for name in PLAZA_LOGS}


_references: dict[tuple[str, int], float] = {}


def reference_ate(logs, calibrations, name: str, steps: int) -> float:
    key = (name, steps)
    if key not in _references:
        run = run_gtsam_reference(logs[name], calibrations[name], steps=steps)
        _references[key] = run.ate(logs[name])
    return _references[key]


# -- the loader -------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", PLAZA_LOGS)
def test_loader_conventions(logs, name):
    """REP-103 headings on both logs (Plaza2's GT heading is reversed in the file), DR rows at the
    GT stamps, ranges in time order (Plaza1's are not in the file), four surveyed beacons."""
    log = logs[name]
    assert len(log.dr) == len(log.gt) - 1
    np.testing.assert_array_equal(log.dr[:, 0], log.gt[1:, 0])
    assert np.all(np.diff(log.ranges[:, 0]) >= 0)
    assert sorted(log.beacons) == [0, 1, 5, 6] and set(np.unique(log.ranges[:, 1])) <= set(log.beacons)
    step = np.diff(log.gt[:, 1:3], axis=0)
    moving = np.hypot(step[:, 0], step[:, 1]) > 0.05
    travel = np.arctan2(step[moving, 1], step[moving, 0])
    assert abs(np.median(se2.wrap_angle(log.gt[1:, 3][moving] - travel))) < 0.05


@pytest.mark.parametrize("name", PLAZA_LOGS)
def test_range_calibration_transfers_between_logs(logs, calibrations, name):
    """measured = 1.07 x true on both logs (+2.8 to 2.9 m on average), residual sigma 0.54-0.56 m;
    the other log's fit leaves this log's corrected ranges unbiased to 2 cm with that spread."""
    own = calibrate_ranges(logs[name])
    assert own.scale == pytest.approx(1.070, abs=0.002)
    assert 0.5 < own.sigma < 0.6
    corrected, sigma = calibrations[name].apply(logs[name].ranges[:, 2])
    residual = corrected - true_ranges(logs[name])
    assert abs(residual.mean()) < 0.02
    assert residual.std() == pytest.approx(sigma, rel=0.1)


def test_dead_reckoning_figures(logs):
    """The arc integral of the DR rows from GT's start: Plaza2's heading drifts (31.6 m ATE),
    Plaza1's does not (1.9 m)."""
    for name, expected in [("Plaza1", 1.93), ("Plaza2", 31.64)]:
        log = logs[name]
        assert metrics.ate(dead_reckoning(log), log.gt[:, 1:4]).trans_rmse == pytest.approx(expected, abs=0.01)


# -- every backend ------------------------------------------------------------------------------------
def check_log(logs, calibrations, name: str, backend: str, steps: int | None) -> None:
    """With ranges: no exception, clean ranges refused no more often than the gate's false-alarm
    rate allows, ATE within 1.5x of the reference. Odometry alone: the dead-reckoned path."""
    log = logs[name]
    n = len(log.dr) if steps is None else steps
    run = run_estimator(log, plaza_config(backend), calibrations[name], steps=n)
    assert np.sum(~run.accepted) <= false_alarms_allowed(len(run.accepted))
    assert run.ate(log) <= 1.5 * reference_ate(logs, calibrations, name, n)
    odo = run_estimator(log, plaza_config(backend), None, steps=n)
    np.testing.assert_allclose(odo.poses, dead_reckoning(log)[: n + 1], atol=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", PLAZA_LOGS)
def test_every_backend_on_a_slice(logs, calibrations, name, backend):
    check_log(logs, calibrations, name, backend, SLICE)


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", PLAZA_LOGS)
def test_every_backend_on_the_whole_log(logs, calibrations, name, backend):
    check_log(logs, calibrations, name, backend, None)


# -- NLOS outliers -------------------------------------------------------------------------------------
def check_nlos(logs, calibrations, name: str, backend: str, steps: int | None, seed: int,
               ate_ratio: float = 1.1, run=None, **settings) -> None:
    """5 % of the ranges made 3-15 m too long: at least 90 % of them refused (those that pass are
    a few metres long while the pose is known to about a metre), clean ones refused no more often
    than the gate's false-alarm rate allows, and the ATE within `ate_ratio` of the clean run's.
    `run`: that run with outliers if the caller has it already (the same configuration, rows and
    steps), else it is run here."""
    log = logs[name]
    rows, mask = inject_nlos(log.ranges, np.random.default_rng(seed), 0.05)
    if run is None:
        run = run_estimator(log, plaza_config(backend, **settings), calibrations[name], rows, steps)
    used = mask[: len(run.accepted)]
    assert used.sum() >= 10
    assert np.sum(~run.accepted & used) >= 0.9 * used.sum()
    assert np.sum(~run.accepted & ~used) <= false_alarms_allowed(int(np.sum(~used)))
    clean = run_estimator(log, plaza_config(backend, **settings), calibrations[name], steps=steps)
    assert clean.recoveries == ()
    assert run.ate(log) <= ate_ratio * clean.ate(log)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", PLAZA_LOGS)
def test_nlos_outliers_are_gated_on_a_slice(logs, calibrations, name, backend):
    check_nlos(logs, calibrations, name, backend, SLICE, seed=0)


def test_gate_recovers_from_an_nlos_range_accepted_after_the_gap(logs, calibrations):
    """Seed 0 puts an NLOS range first after Plaza1's 97 s gap; the gate, with the pose known to
    3 m, accepts it. Without a way back the filter then refused most clean ranges for 600 s
    (13.6 m ATE over the 100 s after the gap); with the gate recovery it is back on track after
    about 10 s (1.7 m over the same rows; 0.48 m without outliers) and refuses no more clean ranges
    than its false-alarm rate allows."""
    log = logs["Plaza1"]
    rows = inject_nlos(log.ranges, np.random.default_rng(0), 0.05)[0]
    after = slice(PLAZA1_GAP_END_ROW, PLAZA1_AFTER_GAP + 1)
    errors, runs = {}, {}
    for recovery in [None, (6, 10)]:
        runs[recovery] = run_estimator(log, plaza_config("ekf", gate_recovery=recovery), calibrations["Plaza1"],
                                       rows, PLAZA1_AFTER_GAP)
        errors[recovery] = metrics.ate(runs[recovery].poses[after], log.gt[after, 1:4]).trans_rmse
    assert errors[None] > 10.0  # the fault, kept visible
    assert errors[(6, 10)] < 2.5
    # (6, 10) is the default: the run with recovery is check_nlos's run with outliers (seed 0)
    assert plaza_config("ekf", gate_recovery=(6, 10)) == plaza_config("ekf")
    check_nlos(logs, calibrations, "Plaza1", "ekf", PLAZA1_AFTER_GAP, 0, ate_ratio=2.0, run=runs[(6, 10)])


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("name", PLAZA_LOGS)
def test_nlos_outliers_are_gated_on_the_log(logs, calibrations, name, seed):
    """The whole logs, Plaza1's gap included. The gate is the filter's for every backend, so the
    EKF stands for all of them here."""
    check_nlos(logs, calibrations, name, "ekf", None, seed, ate_ratio=1.5)
