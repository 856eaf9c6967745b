"""The release's table: for each (table, row) the release ran again, its figures now against the
same row before the release (the record of the previous checkpoints at the nearest code: the
planner-and-axis records where they exist, else the table's own record as the release found it).

    python results/release_s4pp/summary.py [--before REV]   # REV: the commit before the release
"""

from __future__ import annotations

import argparse
import functools
import json
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# (label, table folder, row, where the row's before-record is: a folder at REV)
ROWS = [
    ("val 100", "loop_refine", "fused+refine+accel+bg+travel (inv)", "release_axis_planner/val"),
    ("val 100", "loop_refine", "fused+refine+accel+bg+travel (inv) - rgb", "loop_refine"),
    ("val 100", "loop_refine", "fused+refine+accel (inv)", "loop_refine"),
    ("val 100", "loop_refine", "fused+refine+accel (inv) - depth", "loop_refine"),
    ("val 100", "loop_refine", "fused+refine+accel+compass (inv) - depth", "loop_refine"),
    ("val 100", "experiments", "oracle", "release_axis_planner/val"),
    ("val 100", "experiments", "fused (inv)", "sitting_s4pp/loop_fused_shipped"),
    ("val 100", "experiments", "vo (inv)", "release_axis_planner/val_vo"),
    ("val 100", "experiments", "fused (inv) - rgb", "experiments"),
    ("val 100", "experiments", "fused (inv) - depth", "experiments"),
    ("val 100", "experiments", "fused (noinv)", "experiments"),
    ("val 100", "experiments", "vo (noinv)", "experiments"),
    ("val 100", "experiments", "fused (noinv) - depth", "experiments"),
    ("val 100", "experiments", "fused+refine+accel (inv)", "experiments"),
    ("test 50", "test_split", "oracle", "release_axis_planner/test"),
    ("test 50", "test_split", "fused+refine+accel+bg+travel (inv)", "release_axis_planner/test"),
    ("test 50", "test_split", "fused+refine+accel+bg+travel (inv) - rgb", "test_split"),
    ("test 50", "test_split", "fused+refine+accel+compass (inv) - depth", "release_axis_planner/test_more"),
]


def _rows(table: dict) -> dict[str, dict]:
    return {r["row"]: r for r in table["rows"]}


@functools.lru_cache(maxsize=None)
def _table_at(rev: str, folder: str) -> dict[str, dict]:
    """The rows of results/FOLDER/table.json as commit `rev` has it."""
    text = subprocess.check_output(["git", "show", f"{rev}:results/{folder}/table.json"], cwd=ROOT)
    return _rows(json.loads(text))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--before", default="bcccb6b", help="the commit before the release (default %(default)s)")
    args = ap.parse_args()
    print("| split | row | S | SPL | SoftSPL | d_g m | ATE m | goal err m | before the release: S / SPL / goal err |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---|")
    for label, folder, row, before in ROWS:
        now = json.loads((ROOT / "results" / folder / "table.json").read_text())
        r = _rows(now).get(row)
        if r is None or row in now.get("stale", {}) or not r.get("complete", False):
            continue  # not run again (yet) at this release
        b = _table_at(args.before, before).get(row)
        was = "—" if b is None else f"{b['success']:.3f} / {b['spl']:.3f} / {b['goal_error']:.2f}"
        print(f"| {label} | {row} | {r['success']:.3f} | {r['spl']:.3f} | {r['soft_spl']:.3f} | "
              f"{r['distance_to_goal']:.2f} | {r['ate']:.2f} | {r['goal_error']:.2f} | {was} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
