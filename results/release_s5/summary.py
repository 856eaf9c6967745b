"""The table of results/release_s5: the default localizer's consistency (both modalities, and
with one dropped) on val and test, then each navigation row the release ran again, against the
same row before it (the previous checkpoints, in the table's own record at REV: most rows at the
episode code of the factor's release, results/release_cov_scale; the few run later name theirs).

    python results/release_s5/summary.py [--before REV]   # REV: the commit before the release
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from release_tables import print_consistency, print_rows, release_provenance  # noqa: E402

HERE = Path(__file__).resolve().parent
PREVIOUS = "results/release_cov_scale"
# (label, this run's consistency folder, the before-record: a file at REV)
CONSISTENCY = [
    ("val 30", HERE / "consistency_val", f"{PREVIOUS}/consistency_val/consistency.json"),
    ("test 30", HERE / "consistency_test", f"{PREVIOUS}/consistency_test/consistency.json"),
    ("val 30, RGB dropped", HERE / "consistency_val_drop_rgb", f"{PREVIOUS}/consistency_val_drop_rgb/consistency.json"),
    ("test 30, RGB dropped", HERE / "consistency_test_drop_rgb",
     f"{PREVIOUS}/consistency_test_drop_rgb/consistency.json"),
    ("val 30, depth dropped", HERE / "consistency_val_drop_depth",
     f"{PREVIOUS}/consistency_val_drop_depth/consistency.json"),
    ("test 30, depth dropped", HERE / "consistency_test_drop_depth",
     f"{PREVIOUS}/consistency_test_drop_depth/consistency.json"),
]
# (label, table folder, row): each against the same table at REV
ROWS = [
    ("val 100", "loop_refine", "fused+refine+accel+bg+travel (inv)"),
    ("val 100", "loop_refine", "fused+refine+accel+bg+travel (inv) - rgb"),
    ("val 100", "loop_refine", "fused+refine+accel (inv)"),
    ("val 100", "loop_refine", "fused+refine+accel (inv) - depth"),
    ("val 100", "loop_refine", "fused (inv)"),
    ("val 100", "loop_refine", "fused+refine+accel+compass (inv) - depth"),
    ("val 100", "experiments", "oracle"),
    ("val 100", "experiments", "fused (inv)"),
    ("val 100", "experiments", "vo (inv)"),
    ("val 100", "experiments", "fused (inv) - rgb"),
    ("val 100", "experiments", "fused (inv) - depth"),
    ("val 100", "experiments", "fused (noinv)"),
    ("val 100", "experiments", "vo (noinv)"),
    ("val 100", "experiments", "fused (noinv) - depth"),
    ("val 100", "experiments", "fused+refine+accel (inv)"),
    ("test 50", "test_split", "oracle"),
    ("test 50", "test_split", "fused+refine+accel+bg+travel (inv)"),
    ("test 50", "test_split", "fused+refine+accel+bg+travel (inv) - rgb"),
    ("test 50", "test_split", "fused+refine+accel+compass (inv) - depth"),
]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--before", default="da42101", help="the commit before the release (default %(default)s)")
    args = ap.parse_args()
    print_consistency(CONSISTENCY, args.before, "before")
    print()
    print_rows(ROWS, args.before, "before the release", current=release_provenance())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
