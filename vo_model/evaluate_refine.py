"""Evaluate the geometric refinement: ``python -m vo_model.evaluate_refine --data DIR``.

For each pair of a collection (written by ``python -m sims.collect``, read at its native frame
size): the shipped VOT (or --checkpoint) predicts the increment, the gyro samples are integrated
over the step (sum of imu_gyro_z x imu_dt), and `vo_model.refine.RGBDRefiner` aligns the frames
starting at the VOT's translation and the gyro's yaw (the VOT's yaw with --no-gyro). Rows per
modality subset (RGB+D, RGB only, depth only) and action (FORWARD, LEFT, RIGHT): mean absolute
error dx / dy (cm) and dyaw (deg), "fail" % (error > 10 cm or > 5 deg), the rate at which the
failure check flags a pair, the 2-sigma coverage per axis and the mean NEES of the refined
covariance (over the pairs the check passes; ideal 0.954 and 3), and milliseconds a pair. The
"start" rows are the VOT + gyro guess itself; the "used" rows take the refinement where its check
passes and the start elsewhere, which is what a localizer would fuse. With --start-depth-only the
VOT of an RGB-D pair's start sees depth alone, and a flagged pair falls back to the VOT on both
modalities (what the navigation loop's fused does with `--refine-depth-start`). With --wheels
each FORWARD pair without a collision also gets the wheels' travel (`travel_from_wheels` of the
distance they rolled), as the navigation loop's fused does.

--calibrate prints the covariance factors of `vo_model.refine.DEFAULT_COV_CALIBRATION` fitted on
the given data (use a train-split collection, never the one you report).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .config import ACTION_NAMES, ACTIONS
from .refine import PrincipalPoint

__all__ = ["run", "metrics", "fit_calibration", "markdown_table", "main"]

SUBSETS = {"rgbd": ("rgb", "depth"), "rgb": ("rgb",), "depth": ("depth",)}
SUBSET_NAMES = {"rgbd": "RGB+D", "rgb": "RGB only", "depth": "depth only"}
FAIL_CM, FAIL_DEG = 10.0, 5.0
DIAGNOSTICS = ("points", "inlier_fraction", "sigma_photometric", "sigma_depth", "dz", "tilt_deg",
               "correction_chi2", "aligned", "cpu_seconds", "travel_chi2", "travel_overruled", "travel_switched")


def _native_size(root: str) -> tuple[int, int]:
    import h5py

    from .data import find_shards

    with h5py.File(find_shards(root)[0], "r") as f:
        if "width" in f.attrs and "height" in f.attrs:
            return int(f.attrs["width"]), int(f.attrs["height"])
        h, w = f["rgb_t"].shape[1:3]
        return int(w), int(h)


def vot_predictions(model: Any, data: Any, modalities: Sequence[str], batch_size: int = 64
                    ) -> tuple[np.ndarray, np.ndarray, float]:
    """VOT means (N, 3), covariances (N, 3, 3) and seconds per pair on `data` (a VODataset at the
    native size) with the given image modalities."""
    import torch

    from .imageops import crop_to_aspect, depth_to_tensor, resize_depth, resize_rgb, rgb_to_tensor

    cfg = model.config
    a = data.arrays
    means, covs = [], []
    model.eval()
    t0 = time.perf_counter()
    with torch.no_grad():
        for s in range(0, len(data), batch_size):
            sl = slice(s, min(len(data), s + batch_size))
            batch: dict[str, torch.Tensor] = {"action": torch.from_numpy(a["action"][sl])}
            for m in modalities:
                for key in (f"{m}_t", f"{m}_t1"):
                    x = crop_to_aspect(a[key][sl], cfg.frame_width, cfg.frame_height, axis=1)
                    if m == "rgb":
                        t = resize_rgb(rgb_to_tensor(x, key), cfg.frame_height, cfg.frame_width)
                        batch[key] = t.movedim(-3, -1)
                    else:
                        t = resize_depth(depth_to_tensor(x, key), cfg.frame_height, cfg.frame_width)
                        batch[key] = t[:, 0]
            out = model(batch, tuple(modalities), allow_action_only=not modalities)
            means.append(out.mean.double().numpy())
            covs.append(out.cov.double().numpy())
    secs = (time.perf_counter() - t0) / max(1, len(data))
    return np.concatenate(means), np.concatenate(covs), secs


def run(data: Any, model: Any, modes: Sequence[str], params: Any = None, use_gyro: bool = True,
        gyro_std: float | None = None, progress: bool = True, start_depth_only: bool = False,
        use_wheels: bool = False, principal_point: Any = "tiny_renderer") -> dict[str, dict[str, np.ndarray]]:
    """Per mode: arrays of start, start_cov, refined, cov, ok, reason, seconds, and the VOT's
    seconds a pair. `principal_point` (a `vo_model.refine.PrincipalPoint`): where the refiner puts
    the optical axis; the simulator's TinyRenderer frames have it at (W / 2, H / 2 - 1). `start_depth_only`: on RGB-D pairs the VOT of the start sees depth alone (RGB
    goes to the alignment only) and a flagged pair falls back to the VOT on both ("fallback"), as
    the navigation loop's fused does with `refine_depth_start`; otherwise the fallback is the
    start. `use_wheels`: FORWARD pairs without a collision get the wheels' travel."""
    from .refine import GYRO_YAW_STD, RGBDFrame, PinholeIntrinsics, RGBDRefiner, start_guess, travel_from_wheels

    w, h = data.frame_size
    refiner = RGBDRefiner(PinholeIntrinsics.from_hfov(w, h, model.config.hfov_deg, principal_point), params)
    a = data.arrays
    gyro = a["imu"][:, 0].astype(np.float64) if use_gyro else None
    std = GYRO_YAW_STD if gyro_std is None else gyro_std
    travel: list[tuple[float, float] | None] = [None] * len(data)
    if use_wheels:
        straight = (a["action"] == ACTIONS["FORWARD"]) & ~a["collided"].astype(bool)
        travel = [travel_from_wheels(float(a["wheel"][i, 0])) if straight[i] else None for i in range(len(data))]
    out: dict[str, dict[str, np.ndarray]] = {}
    for mode in modes:
        mods = SUBSETS[mode]
        vm, vc, vsec = vot_predictions(model, data, mods)
        fallback, fallback_cov = start_guess(vm, vc, gyro, std)
        guess, gcov = fallback, fallback_cov
        if start_depth_only and len(mods) > 1:
            # The alignment starts from the depth-only VOT; a flagged pair falls back to the VOT
            # on both modalities, as in the loop.
            vm, vc, vsec_d = vot_predictions(model, data, ("depth",))
            vsec += vsec_d
            guess, gcov = start_guess(vm, vc, gyro, std)
        n = len(data)
        res = {"vot": vm, "vot_cov": vc, "start": guess, "start_cov": gcov,
               "fallback": fallback, "fallback_cov": fallback_cov,
               "refined": np.zeros((n, 3)), "cov": np.zeros((n, 3, 3)), "ok": np.zeros(n, bool),
               "mode": np.empty(n, object), "reason": np.empty(n, object), "seconds": np.zeros(n),
               "vot_seconds": np.array(vsec)}
        for key in DIAGNOSTICS:
            res[f"diag_{key}"] = np.full(n, np.nan)
        it = range(n)
        if progress:
            from tqdm import tqdm
            it = tqdm(it, desc=f"refine {SUBSET_NAMES[mode]}", unit="pair")
        for i in it:
            f0 = RGBDFrame(rgb=a["rgb_t"][i] if "rgb" in mods else None,
                       depth=a["depth_t"][i].astype(np.float32) / 1000.0 if "depth" in mods else None)
            f1 = RGBDFrame(rgb=a["rgb_t1"][i] if "rgb" in mods else None,
                       depth=a["depth_t1"][i].astype(np.float32) / 1000.0 if "depth" in mods else None)
            r = refiner.refine(f0, f1, guess[i], gcov[i], travel[i])
            res["refined"][i], res["cov"][i], res["ok"][i] = r.increment, r.cov, r.ok
            res["mode"][i], res["reason"][i] = r.mode, r.reason
            res["seconds"][i] = r.diagnostics.get("seconds", 0.0)
            for key in DIAGNOSTICS:
                res[f"diag_{key}"][i] = r.diagnostics.get(key, np.nan)
        out[mode] = res
    return out


def _err(est: np.ndarray, truth: np.ndarray) -> np.ndarray:
    e = est - truth
    e[:, 2] = (e[:, 2] + math.pi) % (2 * math.pi) - math.pi
    return e


def _rows(err: np.ndarray) -> dict[str, Any]:
    a = np.abs(err)
    fail = (np.hypot(err[:, 0], err[:, 1]) * 100 > FAIL_CM) | (np.degrees(a[:, 2]) > FAIL_DEG)
    return {"mae": [100 * float(a[:, 0].mean()), 100 * float(a[:, 1].mean()),
                    math.degrees(float(a[:, 2].mean()))],
            "fail": float(fail.mean())}


def _calibration(err: np.ndarray, cov: np.ndarray) -> dict[str, Any]:
    if len(err) == 0:
        return {"cover2": [float("nan")] * 3, "nees": float("nan")}
    std = np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
    nees = np.einsum("ni,ni->n", err, np.linalg.solve(cov, err[..., None])[..., 0])
    return {"cover2": (np.abs(err) <= 2 * std).mean(0).tolist(), "nees": float(nees.mean())}


def metrics(results: dict[str, dict[str, np.ndarray]], truth: np.ndarray, action: np.ndarray
            ) -> dict[str, Any]:
    """Per mode and action: start / refined / used rows, flag rate, calibration, timings."""
    out: dict[str, Any] = {}
    for mode, r in results.items():
        e_start = _err(r["start"], truth)
        e_ref = _err(r["refined"], truth)
        used = np.where(r["ok"][:, None], r["refined"], r.get("fallback", r["start"]))
        used_cov = np.where(r["ok"][:, None, None], r["cov"], r.get("fallback_cov", r["start_cov"]))
        e_used = _err(used, truth)
        per: dict[str, Any] = {}
        for act in (1, 2, 3):
            sel = action == act
            if not sel.any():
                continue
            ok = sel & r["ok"]
            ref_fail = _rows(e_ref[sel])["fail"]
            per[ACTION_NAMES[act]] = {
                "n": int(sel.sum()),
                "start": _rows(e_start[sel]),
                "refined": _rows(e_ref[sel]),
                "refined_ok": _rows(e_ref[ok]) if ok.any() else None,
                "used": {**_rows(e_used[sel]), **_calibration(e_used[sel], used_cov[sel])},
                "flag_rate": float(1.0 - r["ok"][sel].mean()),
                "refined_fail_unflagged": float((_fail_mask(e_ref) & r["ok"])[sel].mean()),
                "refined_fail_rate": ref_fail,
                "calibration_ok": _calibration(e_ref[ok], r["cov"][ok]),
                "start_calibration": _calibration(e_start[sel], r["start_cov"][sel]),
            }
        reasons: dict[str, int] = {}
        for x in r["reason"]:
            if x:
                reasons[x] = reasons.get(x, 0) + 1
        out[mode] = {"per_action": per, "ms_refine": 1000 * float(np.mean(r["seconds"])),
                     "ms_refine_p95": 1000 * float(np.percentile(r["seconds"], 95)),
                     "ms_refine_cpu": 1000 * float(np.nanmean(r["diag_cpu_seconds"])),
                     "ms_vot_batched": 1000 * float(r["vot_seconds"]), "reasons": reasons}
    return out


def _fail_mask(err: np.ndarray) -> np.ndarray:
    return (np.hypot(err[:, 0], err[:, 1]) * 100 > FAIL_CM) | (np.degrees(np.abs(err[:, 2])) > FAIL_DEG)


def fit_calibration(results: dict[str, dict[str, np.ndarray]], truth: np.ndarray,
                    current: dict[str, Any]) -> dict[str, Any]:
    """Per mode, variance factors (x, y, yaw) on top of `current` that put 95.45 % of the errors
    of the pairs the check passes within 2 sigma on each axis (the floors are kept)."""
    out: dict[str, Any] = {}
    for mode, r in results.items():
        scale, floor = current[mode]
        ok = r["ok"]
        if ok.sum() < 20:
            out[mode] = (tuple(scale), tuple(floor))
            continue
        e = np.abs(_err(r["refined"][ok], truth[ok]))
        cov = r["cov"][ok]
        fl = np.square(np.asarray(floor, dtype=float))
        raw = np.diagonal(cov, axis1=1, axis2=2) - fl  # the scaled Gauss-Newton part
        new = []
        for j in range(3):
            # smallest factor c with the 95.45 % quantile of e / sqrt(c * raw + floor^2) at 2
            lo, hi = 1e-4, 1e6
            for _ in range(80):
                mid = math.sqrt(lo * hi)
                z = e[:, j] / np.sqrt(np.maximum(mid * raw[:, j] + fl[j], 1e-30))
                if np.quantile(z, 0.9545) > 2.0:
                    lo = mid
                else:
                    hi = mid
            new.append(float(scale[j]) * hi)
        out[mode] = (tuple(round(v, 4) for v in new), tuple(floor))
    return out


def markdown_table(m: dict[str, Any], samples: int) -> str:
    lines = ["| modalities | action | n | start MAE dx / dy cm, dyaw deg | start fail % | refined MAE | "
             "refined fail % | flagged % | used MAE | used fail % | 2-sigma x/y/yaw (passed) | "
             "NEES (passed) | ms a pair |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]

    def f3(v: Sequence[float]) -> str:
        return " / ".join(f"{x:.2f}" for x in v)

    for mode, r in m.items():
        for act, a in r["per_action"].items():
            cal = a["calibration_ok"]
            lines.append(
                f"| {SUBSET_NAMES[mode]} | {act} | {a['n']} | {f3(a['start']['mae'])} | "
                f"{100 * a['start']['fail']:.1f} | {f3(a['refined']['mae'])} | {100 * a['refined']['fail']:.1f} | "
                f"{100 * a['flag_rate']:.1f} | {f3(a['used']['mae'])} | {100 * a['used']['fail']:.1f} | "
                f"{f3(cal['cover2'])} | {cal['nees']:.2f} | {r['ms_refine']:.0f} ({r['ms_refine_cpu']:.0f}) |")
    lines.append(f"\n{samples} pairs. Fail: error > {FAIL_CM:.0f} cm or > {FAIL_DEG:.0f} deg. 'used': "
                 "refined where the check passes, else the start. 2-sigma coverage and NEES over "
                 "the pairs the check passes (ideal 0.95 and 3). ms: refinement alone, one thread, wall "
                 "clock (process CPU time in brackets).")
    for mode, r in m.items():
        if r["reasons"]:
            lines.append(f"{SUBSET_NAMES[mode]} flags: " + ", ".join(f"{k} {v}" for k, v in sorted(r["reasons"].items())))
    return "\n".join(lines)


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``NAME=VALUE`` strings -> RefineParams keyword arguments, each value parsed as the field's
    default is typed (comma-separated for tuples)."""
    import dataclasses

    from .refine import RefineParams

    fields = {f.name: f for f in dataclasses.fields(RefineParams)}
    defaults = RefineParams()
    out: dict[str, Any] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or name not in fields or name in ("size", "cov_calibration"):
            raise ValueError(f"--set {item!r}: expected NAME=VALUE with NAME a RefineParams field "
                             f"(not size or cov_calibration)")
        ref = getattr(defaults, name)
        try:
            if isinstance(ref, tuple):
                kind = type(ref[0]) if ref else float
                out[name] = tuple(kind(v) for v in value.split(",")) if value else ()
            elif isinstance(ref, bool):
                out[name] = value.lower() in ("1", "true", "yes")
            else:
                out[name] = type(ref)(value)
        except ValueError:
            raise ValueError(f"--set {item!r}: cannot read {value!r} as {type(ref).__name__}") from None
    return out


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH, e.g. 170x96, got {text!r}") from None
    if w < 16 or h < 16:
        raise argparse.ArgumentTypeError(f"size must be at least 16x16, got {text!r}")
    return w, h


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m vo_model.evaluate_refine",
                                 description=__doc__.split("\n")[0],
                                 epilog="Example: python -m vo_model.evaluate_refine --data data/vo_val_full "
                                        "--size 170x96 --json refine_val.json")
    ap.add_argument("--data", nargs="+", required=True, help="collection directories (one native frame size)")
    ap.add_argument("--checkpoint", default=None, help="VOT checkpoint (default: the shipped one)")
    ap.add_argument("--modes", default="rgbd,rgb,depth",
                    help="comma-separated subsets: rgbd, rgb, depth (default: all three)")
    ap.add_argument("--size", type=_size, default=None,
                    help="run the alignment at WxH (default: the native frame size)")
    ap.add_argument("--no-gyro", action="store_true", help="start at the VOT's yaw instead of the gyro's")
    ap.add_argument("--gyro-std", type=float, default=None,
                    help="std (rad) of the integrated gyro yaw over one step, for the start covariance "
                         "(default: vo_model.refine.GYRO_YAW_STD, 0.005)")
    ap.add_argument("--start-depth-only", action="store_true",
                    help="start RGB-D pairs from the VOT on depth alone, falling back to the VOT on both "
                         "where the check fails (the loop's fused with --refine-depth-start)")
    ap.add_argument("--wheels", action="store_true",
                    help="give FORWARD pairs without a collision the wheels' travel (the loop's fused does)")
    ap.add_argument("--principal-point", choices=[p.value for p in PrincipalPoint], default="tiny_renderer",
                    help="where the refiner puts the optical axis: tiny_renderer (W/2, H/2 - 1), where the "
                         "simulator renders it (default); array_centre ((W-1)/2, (H-1)/2), as records "
                         "before the axis moved were made")
    ap.add_argument("--limit", type=int, default=None, help="use the first N pairs")
    ap.add_argument("--json", default=None, help="write the metrics to this JSON file")
    ap.add_argument("--save", default=None, help="write the per-pair arrays to this .npz file")
    ap.add_argument("--calibrate", action="store_true",
                    help="also print covariance factors fitted on this data (a train split)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="override a vo_model.refine.RefineParams field, e.g. --set polish_iterations=2,2 "
                         "--set iterations=20,10,5 (repeatable)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    bad = [m for m in modes if m not in SUBSETS]
    if bad or not modes:
        ap.error(f"--modes: unknown {bad or args.modes!r}; choose from {', '.join(SUBSETS)}")
    if args.gyro_std is not None and not (math.isfinite(args.gyro_std) and args.gyro_std > 0):
        ap.error(f"--gyro-std must be > 0, got {args.gyro_std}")
    if args.limit is not None and args.limit < 1:
        ap.error(f"--limit must be >= 1, got {args.limit}")

    import cv2
    import torch

    from .checkpoint import load_checkpoint, shipped_checkpoint
    from .data import VODataset
    from .refine import RefineParams

    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    try:
        sizes = {_native_size(d) for d in args.data}
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if len(sizes) != 1:
        print(f"error: --data collections have different frame sizes {sorted(sizes)}", file=sys.stderr)
        return 2
    (w, h), = sizes
    model, _ = load_checkpoint(args.checkpoint if args.checkpoint else shipped_checkpoint())
    data = VODataset.load(args.data, w, h, limit=args.limit, progress=not args.quiet)
    try:
        params = RefineParams(size=args.size, **parse_overrides(args.set))
    except (TypeError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    res = run(data, model, modes, params, use_gyro=not args.no_gyro, gyro_std=args.gyro_std,
              progress=not args.quiet, start_depth_only=args.start_depth_only, use_wheels=args.wheels,
              principal_point=args.principal_point)
    truth = data.arrays["delta"].astype(np.float64)
    m = metrics(res, truth, data.arrays["action"])
    size = args.size or (w, h)
    print(f"alignment at {size[0]}x{size[1]}, start: VOT{' (depth alone)' if args.start_depth_only else ''} translation + "
          f"{'VOT' if args.no_gyro else 'gyro'} yaw{' (+ the wheels travel)' if args.wheels else ''}")
    print(markdown_table(m, len(data)))
    if args.calibrate:
        cal = fit_calibration(res, truth, dict(params.cov_calibration))
        print("\nfitted cov_calibration:", json.dumps(cal))
        m["fitted_cov_calibration"] = cal
    if args.json:
        Path(args.json).write_text(json.dumps(m, indent=1))
    if args.save:
        flat = {f"{mode}_{k}": np.asarray(v.tolist() if v.dtype == object else v)
                for mode, r in res.items() for k, v in r.items()}
        np.savez_compressed(args.save, truth=truth, action=data.arrays["action"], **flat)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
