"""The release's table: for each (table, row) the release ran again, its figures now against the
same row before the release (the record of the previous checkpoints at the nearest code: the
planner-and-axis records where they exist, else the table's own record as the release found it).

    python results/release_s4pp/summary.py [--before REV]   # REV: the commit before the release
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from release_tables import print_rows  # noqa: E402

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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--before", default="bcccb6b", help="the commit before the release (default %(default)s)")
    args = ap.parse_args()
    print_rows(ROWS, args.before, "before the release")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
