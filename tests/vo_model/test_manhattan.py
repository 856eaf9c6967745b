"""The Manhattan-world compass: a rendered tiled floor at known headings, blank and wrong frames,
the simulator's own frames, and the parameter checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("cv2")

from vo_model.manhattan import CompassParams, ManhattanCompass, wrap_quarter  # noqa: E402
from vo_model.refine import PinholeIntrinsics  # noqa: E402

K = PinholeIntrinsics.from_hfov(341, 192, 70.0)


def tiled_floor(yaw: float, supersample: int = 4, mount: float = 0.88, tile: float = 0.5,
                grout: float = 0.03, seed: int = 0) -> np.ndarray:
    """A level camera `mount` m above a floor of square tiles (dark grout lines every `tile` m
    along the world axes), the body at heading `yaw` (rad): each pixel's ray meets the floor in
    closed form. Rendered at `supersample` x the size and averaged down, so edges are
    anti-aliased as a renderer's are, with a little sensor noise."""
    import cv2

    k = PinholeIntrinsics.from_hfov(K.width * supersample, K.height * supersample, 70.0)
    v, u = np.mgrid[0:k.height, 0:k.width].astype(float)
    xc, yc = (u - k.cx) / k.fx, (v - k.cy) / k.fy  # camera: x right, y down, z forward
    below = yc > 1e-3
    s = np.where(below, mount / np.where(below, yc, 1.0), 0.0)  # forward distance to the floor
    c, sn = math.cos(yaw), math.sin(yaw)
    # body (forward s, left -xc s) to world
    x, y = 0.13 + c * s + sn * xc * s, 0.31 + sn * s - c * xc * s
    on_grout = ((np.abs(x / tile - np.round(x / tile)) * tile < grout / 2)
                | (np.abs(y / tile - np.round(y / tile)) * tile < grout / 2))
    img = np.where(below & (s < 6.0), np.where(on_grout, 50.0, 170.0), 110.0)
    img = cv2.resize(img, (K.width, K.height), interpolation=cv2.INTER_AREA)
    img = img + np.random.default_rng(seed).normal(0.0, 3.0, img.shape)
    return np.repeat(np.clip(img, 0, 255).astype(np.uint8)[:, :, None], 3, axis=2)


def test_wrap_quarter_folds_angles_onto_one_quarter_turn():
    assert wrap_quarter(0.1) == pytest.approx(0.1)
    assert wrap_quarter(0.1 + math.pi / 2) == pytest.approx(0.1)
    assert wrap_quarter(0.1 - 3 * math.pi / 2) == pytest.approx(0.1)
    assert wrap_quarter(math.pi / 4) == pytest.approx(-math.pi / 4)  # the interval is [-pi/4, pi/4)
    assert wrap_quarter(math.radians(50)) == pytest.approx(math.radians(-40))


@pytest.mark.parametrize("deg", [0.0, 10.0, 30.0, 44.0, 46.0, -20.0, 135.5])
def test_reads_the_heading_of_a_tiled_floor_modulo_90_degrees(deg):
    r = ManhattanCompass(K).read(tiled_floor(math.radians(deg)))
    assert r.ok and r.reason == ""
    err = wrap_quarter(r.yaw - math.radians(deg))
    assert abs(math.degrees(err)) < 0.25
    # the claimed sigma is neither absurdly tight nor loose for this error
    assert math.radians(0.15) <= r.sigma < math.radians(0.5)
    assert r.inliers >= 20 and -math.pi / 4 <= r.yaw < math.pi / 4


def test_a_quarter_turn_reads_the_same():
    c = ManhattanCompass(K)
    a, b = c.read(tiled_floor(0.3)), c.read(tiled_floor(0.3 + math.pi / 2))
    assert abs(math.degrees(wrap_quarter(a.yaw - b.yaw))) < 0.1


def test_a_blank_frame_gives_no_reading():
    r = ManhattanCompass(K).read(np.full((K.height, K.width, 3), 100, np.uint8))
    assert not r.ok and math.isnan(r.yaw) and math.isnan(r.sigma) and r.reason


def test_too_little_edge_support_is_no_reading():
    """The same floor, but the reading must rest on more edge weight than it has."""
    img = tiled_floor(0.2)
    ok = ManhattanCompass(K).read(img)
    strict = ManhattanCompass(K, CompassParams(min_weight=10.0 * ok.weight)).read(img)
    assert ok.ok and not strict.ok and strict.reason == "too little edge support"
    assert strict.yaw == pytest.approx(ok.yaw)  # the mode is still reported, for inspection


def test_frames_of_another_size_are_refused():
    with pytest.raises(ValueError, match="rgb: expected a \\(192, 341, 3\\) frame"):
        ManhattanCompass(K).read(np.zeros((96, 170, 3), np.uint8))


@pytest.mark.parametrize("field,value", [("inlier_deg", 50.0), ("vertical_deg", 0.0), ("min_inliers", 0),
                                         ("sigma_scale", -1.0), ("min_conditioning", 1.0),
                                         ("min_length", math.nan)])
def test_params_are_checked_by_name(field, value):
    with pytest.raises(ValueError, match=field):
        CompassParams(**{field: value})


def test_reads_the_simulators_frames():
    """Real rendered frames along a val episode: the readings it gives lie within a degree or
    two of the true heading modulo 90 degrees (the scenes are built on the world axes)."""
    pytest.importorskip("pybullet")
    from sims.nav.episodes import episode_list
    from sims.world.config import SimConfig
    from sims.world.env import PointNavEnv
    from sims.world.types import Action

    with PointNavEnv(SimConfig()) as env:
        c = ManhattanCompass(env.camera)
        obs = env.reset(episode_list("val", 1, seed=0)[0])
        errs = []
        for action in [Action.LEFT] * 12:  # a full turn in place: every wall in view once
            r = c.read(obs.rgb)
            if r.ok:
                errs.append(abs(math.degrees(wrap_quarter(r.yaw - float(env.true_pose[2])))))
            obs = env.step(action).obs
    assert len(errs) >= 4
    assert np.median(errs) < 1.0 and max(errs) < 3.0


def test_evaluate_compass_on_a_collected_split(tmp_path, capsys):
    """`python -m vo_model.evaluate_compass` on 40 frames the simulator collected: readings on a
    share of them, each within a degree or two of the true heading modulo 90 degrees."""
    import json

    pytest.importorskip("pybullet")
    from sims.collect import main as collect_main  # the module `python -m sims.collect` runs
    from vo_model import evaluate_compass

    out = tmp_path / "c"
    assert collect_main(["--split", "val", "--seed", "5", "--samples", "40", "--size", "341x192", "--workers", "1",
                         "--out", str(out)]) == 0
    capsys.readouterr()
    assert evaluate_compass.main(["--data", str(out), "--quiet", "--json", str(tmp_path / "m.json")]) == 0
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["frames"] == 40 and 0.1 <= m["reading"] <= 0.9
    assert m["median_deg"] < 1.0 and m["over_5deg"] == 0.0
    assert "40 frames, a reading on" in capsys.readouterr().out


def test_evaluate_compass_arguments(tmp_path, capsys):
    from vo_model import evaluate_compass

    with pytest.raises(SystemExit) as e:
        evaluate_compass.main(["--data", str(tmp_path)])
    assert e.value.code == 2 and "no manifest.json" in capsys.readouterr().err
    (tmp_path / "manifest.json").write_text("{}")
    with pytest.raises(SystemExit) as e:
        evaluate_compass.main(["--data", str(tmp_path), "--set", "nope=1"])
    assert e.value.code == 2 and "--set: expected NAME=VALUE" in capsys.readouterr().err
