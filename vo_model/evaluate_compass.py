"""Evaluate the Manhattan-world compass: ``python -m vo_model.evaluate_compass --data DIR``.

For each sample of a collection (written by ``python -m sims.collect``), `vo_model.manhattan`
reads the frame before the action (rgb_t) at its native size, and the reading is compared with
the true heading (pose_t0's yaw) modulo 90 degrees: the simulator's scenes are built on the world
axes, so that is what a right reading gives. Printed: the share of frames with a reading, the
readings' mean, median and 95th-percentile absolute error (deg), the share more than 2 and 5 deg
off, the share within 2 claimed sigma (ideal 0.954), the median claimed sigma, and milliseconds a
frame.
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

from .refine import PrincipalPoint

__all__ = ["run", "metrics", "main"]


def _hfov(root: Path, default: float) -> float:
    """The collection's camera field of view (its manifest's SimConfig), else `default`."""
    try:
        return float(json.loads((root / "manifest.json").read_text())["config"]["camera"]["hfov_deg"])
    except (OSError, KeyError, TypeError, ValueError):
        return default


def run(root: str | Path, params: Any = None, limit: int | None = None, hfov_deg: float = 70.0,
        progress: bool = False, principal_point: Any = "tiny_renderer") -> dict[str, np.ndarray]:
    """Per frame of the collection at `root`: "ok" (a reading), "error" (rad, reading minus the
    true heading modulo 90 degrees; NaN without a reading), "sigma" (rad) and "seconds".
    `principal_point` (a `vo_model.refine.PrincipalPoint`): where the optical axis lies."""
    from .manhattan import ManhattanCompass, wrap_quarter
    from .refine import PinholeIntrinsics
    from .schema import PairCollection

    root = Path(root)
    data = PairCollection(root)
    w, h = data.image_size
    compass = ManhattanCompass(PinholeIntrinsics.from_hfov(w, h, _hfov(root, hfov_deg), principal_point), params)
    n = len(data) if limit is None else min(int(limit), len(data))
    out = {"ok": np.zeros(n, bool), "error": np.full(n, np.nan), "sigma": np.full(n, np.nan),
           "seconds": np.zeros(n)}
    indices = range(n)
    if progress:
        from tqdm import tqdm

        indices = tqdm(indices, desc="compass", unit="frame", file=sys.stderr)
    for i in indices:
        sample = data[i]
        t0 = time.perf_counter()
        r = compass.read(sample["rgb_t"])
        out["seconds"][i] = time.perf_counter() - t0
        if r.ok:
            out["ok"][i] = True
            out["error"][i] = wrap_quarter(r.yaw - float(sample["pose_t0"][2]))
            out["sigma"][i] = r.sigma
    return out


def metrics(res: dict[str, np.ndarray]) -> dict[str, float]:
    """The summary `main` prints (angles in degrees; NaN where no frame had a reading)."""
    ok = res["ok"]
    e = np.degrees(np.abs(res["error"][ok]))
    z = np.abs(res["error"][ok] / res["sigma"][ok])
    nan = math.nan
    return {"frames": int(len(ok)), "reading": float(ok.mean()) if len(ok) else nan,
            "mae_deg": float(e.mean()) if len(e) else nan,
            "median_deg": float(np.median(e)) if len(e) else nan,
            "p95_deg": float(np.percentile(e, 95)) if len(e) else nan,
            "over_2deg": float(np.mean(e > 2.0)) if len(e) else nan,
            "over_5deg": float(np.mean(e > 5.0)) if len(e) else nan,
            "within_2sigma": float(np.mean(z < 2.0)) if len(z) else nan,
            "median_sigma_deg": float(np.degrees(np.median(res["sigma"][ok]))) if len(e) else nan,
            "ms_per_frame": float(1e3 * np.median(res["seconds"])) if len(ok) else nan}


def _parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``NAME=VALUE`` strings -> CompassParams keyword arguments (typed as the field's default)."""
    import dataclasses

    from .manhattan import CompassParams

    fields = {f.name: f for f in dataclasses.fields(CompassParams)}
    out: dict[str, Any] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or name not in fields:
            raise ValueError(f"--set: expected NAME=VALUE with NAME one of {', '.join(fields)}, got {item!r}")
        default = getattr(CompassParams(), name)
        out[name] = int(value) if isinstance(default, int) else float(value)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m vo_model.evaluate_compass", description=__doc__.split("\n\n")[0],
                                 epilog="Example: python -m vo_model.evaluate_compass --data data/vo_val_full")
    ap.add_argument("--data", required=True, help="collection directory (python -m sims.collect)")
    ap.add_argument("--limit", type=int, default=None, help="use the first N samples")
    ap.add_argument("--hfov", type=float, default=70.0,
                    help="horizontal field of view (deg) when the manifest does not say (default 70)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="override a vo_model.manhattan.CompassParams field, e.g. --set min_weight=500 (repeatable)")
    ap.add_argument("--json", default=None, help="write the metrics to this JSON file")
    ap.add_argument("--principal-point", choices=[p.value for p in PrincipalPoint], default="tiny_renderer",
                    help="where the optical axis lies: tiny_renderer (W/2, H/2 - 1), where the simulator "
                         "renders it (default); array_centre ((W-1)/2, (H-1)/2), as older records were made")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    if not (Path(args.data) / "manifest.json").is_file():
        ap.error(f"--data: no collection at {args.data} (no manifest.json)")
    if args.limit is not None and args.limit < 1:
        ap.error(f"--limit must be >= 1, got {args.limit}")
    try:
        from .manhattan import CompassParams

        params = CompassParams(**_parse_overrides(args.set))
    except ValueError as e:
        ap.error(str(e))
    import cv2

    cv2.setNumThreads(1)
    m = metrics(run(args.data, params, args.limit, args.hfov, progress=not args.quiet,
                   principal_point=args.principal_point))
    print(f"{m['frames']} frames, a reading on {100 * m['reading']:.0f} %: MAE {m['mae_deg']:.3f} deg, "
          f"median {m['median_deg']:.3f}, p95 {m['p95_deg']:.2f}; > 2 deg {100 * m['over_2deg']:.1f} %, "
          f"> 5 deg {100 * m['over_5deg']:.1f} %; within 2 sigma {m['within_2sigma']:.3f} "
          f"(median sigma {m['median_sigma_deg']:.2f} deg); {m['ms_per_frame']:.1f} ms a frame")
    if args.json:
        Path(args.json).write_text(json.dumps(m, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
