"""The table of results/release_cov_scale: the default localizer's consistency on val and test,
then each refined row run again with LOOP_COV_SCALE, against the same row at the commit before
the factor (pair-level covariance in the loop, the release of results/release_s4pp).

    python results/release_cov_scale/summary.py [--before REV]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from release_tables import print_consistency, print_rows  # noqa: E402

HERE = Path(__file__).resolve().parent
# (label, table folder, row): each against its own table at REV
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--before", default="849428e", help="the commit before the factor (default %(default)s)")
    args = ap.parse_args()
    print_consistency(CONSISTENCY, args.before, "before")
    print()
    print_rows(ROWS, args.before, "before")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
