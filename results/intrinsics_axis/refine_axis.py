"""`python -m vo_model.evaluate_refine` with the refiner's intrinsics at the renderer's optical axis.

pybullet's TinyRenderer casts pixel column j through image coordinate j, so its optical axis is at
column W/2 and row H/2 - 1 of the array (results/mirror_axis), while
`vo_model.refine.PinholeIntrinsics.from_hfov`, which the evaluation builds its refiner with, puts it
at the array's centre ((W - 1)/2, (H - 1)/2). This runs the same evaluation with the principal
point moved to (W/2, H/2 - 1); nothing else changes (the VOT's start and its own pre-warp are as
shipped). Arguments are evaluate_refine's, e.g.

    python results/intrinsics_axis/refine_axis.py --data data/vo_val_341x192 --size 170x96 \
        --modes rgbd,depth --json results/intrinsics_axis/val_renderer_axis.json
"""

import math
import sys

from vo_model import evaluate_refine
from vo_model.refine import PinholeIntrinsics


def _from_hfov_renderer_axis(cls, width: int, height: int, hfov_deg: float = 70.0) -> PinholeIntrinsics:
    f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    return cls(int(width), int(height), f, f, width / 2.0, height / 2.0 - 1.0)


if __name__ == "__main__":
    PinholeIntrinsics.from_hfov = classmethod(_from_hfov_renderer_axis)
    sys.exit(evaluate_refine.main(sys.argv[1:]))
