"""The compass's offset and headings (sims.localization.compass), and the compass in the loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sims.localization.compass import CompassHeading
from vo_model.manhattan import CompassReading, wrap_quarter

DEG = math.pi / 180.0


def reading(yaw: float, sigma: float = 0.5 * DEG) -> CompassReading:
    return CompassReading(wrap_quarter(yaw), sigma, 10, 5000.0, True)


def test_the_offset_is_the_inverse_variance_mean_of_agreeing_readings():
    h = CompassHeading(settle=3)
    offset = 12.0 * DEG  # the scene's axes in the start frame, modulo 90 degrees
    sig = [0.5 * DEG, 1.0 * DEG, 0.5 * DEG]
    noise = [0.4 * DEG, -0.8 * DEG, 0.1 * DEG]
    ests = [0.0, 0.6, -1.2]  # the estimated headings (rad) at the three readings
    for est, s, e in zip(ests, sig, noise):
        assert h.heading(reading(est + offset + e, s), est) is None  # settling
    w = np.array([1 / s ** 2 for s in sig])
    # the mean on the circle of 4 x angle (a quarter turn is a full one there); for errors this
    # small it is within 1e-5 rad of the plain weighted mean
    expected = offset + float(np.angle(np.sum(w * np.exp(4j * np.array(noise))))) / 4.0
    assert h.offset == pytest.approx(expected, abs=1e-12)
    assert h.offset == pytest.approx(offset + float(np.sum(w * np.array(noise)) / np.sum(w)), abs=1e-5)
    assert h.offset_var == pytest.approx(1.0 / np.sum(w))


def test_a_reading_45_degrees_off_does_not_enter_the_offset():
    """A checkerboard's diagonals read 45 degrees off its axes: that reading agrees with no other."""
    h = CompassHeading(settle=3)
    for est, off in [(0.0, 10.0), (0.2, 55.0), (0.4, 10.2), (0.6, 9.8)]:
        h.heading(reading(est + off * DEG), est)
    assert h.offset == pytest.approx(10.0 * DEG, abs=0.05 * DEG)


def test_headings_come_on_the_quarter_turn_nearest_the_estimate():
    h = CompassHeading(settle=1)
    h.heading(reading(20.0 * DEG), 0.0)  # offset 20 deg
    # the body has turned 91 deg (estimate) and the compass reads 20 + 90.6 = 110.6 -> 20.6 mod 90
    yaw, var = h.heading(reading(110.6 * DEG, 0.4 * DEG), 91.0 * DEG)
    assert yaw == pytest.approx(90.6 * DEG)
    assert var == pytest.approx((0.4 * DEG) ** 2 + (0.5 * DEG) ** 2)
    # near the half turn the heading stays on the estimate's side of +-180 deg
    yaw, _ = h.heading(reading((20.0 + 179.5) * DEG), -179.0 * DEG)
    assert yaw == pytest.approx(179.5 * DEG)


def test_readings_that_are_not_readings_are_ignored():
    h = CompassHeading(settle=2)
    bad = CompassReading(math.nan, math.nan, 0, 0.0, False, "no segments")
    assert h.heading(bad, 0.0) is None and h.heading(reading(0.1), math.nan) is None
    assert h.heading(reading(0.1), 0.0) is None and h.offset is None  # one candidate only
    h.reset()
    assert h.offset is None and math.isnan(h.offset_var)


@pytest.mark.parametrize("settle", [0, -1, 2.5, True])
def test_settle_must_be_a_positive_int(settle):
    with pytest.raises(ValueError, match="settle"):
        CompassHeading(settle)


torch = pytest.importorskip("torch")
pytest.importorskip("cv2")

from tests.sims.test_vo_modes import checkpoint  # noqa: E402,F401  (the small untrained VOT fixture)


def test_the_compass_is_for_fused_only():
    from sims.localization import LocalizationMode, LocalizerSpec

    with pytest.raises(ValueError, match="compass applies to fused only"):
        LocalizerSpec(LocalizationMode.VO, compass=True)
    with pytest.raises(ValueError, match="compass must be one of off, no_depth, always"):
        LocalizerSpec(LocalizationMode.FUSED, compass="yes")
    with pytest.raises(TypeError, match="compass must be a CompassUse or a bool"):
        LocalizerSpec(LocalizationMode.FUSED, compass=1)
    # the default reads it without depth, and only with the refinement (the paper's rows have none)
    assert LocalizerSpec(LocalizationMode.FUSED).uses_compass
    assert not LocalizerSpec(LocalizationMode.FUSED, refine=False).uses_compass
    assert not LocalizerSpec(LocalizationMode.VO).uses_compass
    assert LocalizerSpec(LocalizationMode.FUSED, refine=False, compass=True).uses_compass
    assert not LocalizerSpec(LocalizationMode.FUSED, compass=False).uses_compass


@pytest.mark.parametrize("drop,fused", [("depth", True), ("rgb", False)])
def test_fused_reads_the_compass_on_every_rgb_frame(checkpoint, drop, fused):
    """Depth dropped, the compass settles and its headings are fused (and keep the heading
    within a degree over a few turns in place); RGB dropped, it reads nothing."""
    from sims.experiments import Faults, parse_drop, run_episode
    from sims.localization import LocalizationMode, LocalizerSpec
    from sims.nav.episodes import episode_list
    from sims.world.config import SimConfig
    from sims.world.env import PointNavEnv

    with PointNavEnv(SimConfig()) as env:
        ep = episode_list("val", 1, seed=0)[0]
        spec = LocalizerSpec(LocalizationMode.FUSED, checkpoint=str(checkpoint), accel=True, compass=True)
        r = run_episode(env, ep, spec, Faults(drop=parse_drop(drop)), max_steps=14)
    compass = r.health.get("compass", {"accepted": 0, "rejected": 0})
    if fused:
        assert compass["accepted"] >= 3
        assert abs(math.degrees(math.remainder(r.est_path[-1][2] - r.true_path[-1][2], 2 * math.pi))) < 1.0
    else:
        assert compass["accepted"] == 0 and compass["rejected"] == 0
