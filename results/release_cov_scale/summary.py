"""The table of results/release_cov_scale: the default localizer's consistency on val and test,
then each refined row run again with LOOP_COV_SCALE, against the same row at the commit before
the factor (pair-level covariance in the loop, the release of results/release_s4pp).

    python results/release_cov_scale/summary.py [--before REV]
"""

from __future__ import annotations

import argparse
import functools
import json
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
# (label, table folder, row)
ROWS = [
    ("val 100", "loop_refine", "fused+refine+accel+bg+travel (inv)"),
    ("val 100", "loop_refine", "fused+refine+accel+bg+travel (inv) - rgb"),
    ("val 100", "loop_refine", "fused+refine+accel (inv)"),
    ("val 100", "loop_refine", "fused+refine+accel (inv) - depth"),
    ("val 100", "loop_refine", "fused+refine+accel+compass (inv) - depth"),
    ("val 100 (modality-drop table)", "experiments", "fused+refine+accel (inv)"),
    ("test 50", "test_split", "fused+refine+accel+bg+travel (inv)"),
    ("test 50", "test_split", "fused+refine+accel+bg+travel (inv) - rgb"),
    ("test 50", "test_split", "fused+refine+accel+compass (inv) - depth"),
]
# (label, this run's consistency folder, the before-record: a file at REV, or None)
CONSISTENCY = [
    ("val 30", HERE / "consistency_val",
     "results/release_s4pp/consistency_fused_refine_accel_bg_travel/consistency.json"),
    ("test 30", HERE / "consistency_test", None),
    ("val 30, RGB dropped", HERE / "consistency_val_drop_rgb", None),
    ("test 30, RGB dropped", HERE / "consistency_test_drop_rgb", None),
    ("val 30, depth dropped", HERE / "consistency_val_drop_depth", None),
    ("test 30, depth dropped", HERE / "consistency_test_drop_depth", None),
]


def _rows(table: dict) -> dict[str, dict]:
    return {r["row"]: r for r in table["rows"]}


@functools.lru_cache(maxsize=None)
def _show(rev: str, path: str) -> str:
    return subprocess.check_output(["git", "show", f"{rev}:{path}"], cwd=ROOT, text=True)


def _consistency(r: dict, sep: str = " | ") -> str:
    """NEES mean / median, the band shares and the 2-sigma shares of a consistency.json, `sep` between."""
    x, y, yaw = r["two_sigma"]
    return sep.join([f"{r['nees_mean']:.2f} / {r['nees_median']:.2f}",
                     f"{100 * r['band_inside']:.0f} / {100 * r['band_above']:.0f} / {100 * r['band_below']:.0f} %",
                     f"{x:.2f} / {y:.2f} / {yaw:.2f}"])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--before", default="849428e", help="the commit before the factor (default %(default)s)")
    args = ap.parse_args()
    print("| split | default localizer's consistency | NEES mean / median | averaged NEES in band / above / "
          "below | within 2 sigma x / y / yaw | before: the same |")
    print("|---|---|---|---|---|---|")
    for label, folder, before in CONSISTENCY:
        path = folder / "consistency.json"
        if not path.is_file():
            continue
        now = json.loads(path.read_text())
        was = "—" if before is None else _consistency(json.loads(_show(args.before, before)), "; ")
        print(f"| {label} | S {now['success']:.2f}, {now['steps']} steps | {_consistency(now)} | {was} |")
    print()
    print("| split | row | S | SPL | SoftSPL | d_g m | ATE m | goal err m | before: S / SPL / goal err |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---|")
    for label, folder, row in ROWS:
        now = json.loads((ROOT / "results" / folder / "table.json").read_text())
        r = _rows(now).get(row)
        if r is None or row in now.get("stale", {}) or not r.get("complete", False):
            continue  # not run again (yet)
        b = _rows(json.loads(_show(args.before, f"results/{folder}/table.json"))).get(row)
        was = "—" if b is None else f"{b['success']:.3f} / {b['spl']:.3f} / {b['goal_error']:.2f}"
        print(f"| {label} | {row} | {r['success']:.3f} | {r['spl']:.3f} | {r['soft_spl']:.3f} | "
              f"{r['distance_to_goal']:.2f} | {r['ate']:.2f} | {r['goal_error']:.2f} | {was} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
