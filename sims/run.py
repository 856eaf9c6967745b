"""`python sims/run.py`: run PointGoal episodes and print Success, SPL, SoftSPL and distance to goal
per localization mode. The command lives in `sims.experiments.run`; see `python sims/run.py --help`.
"""

import os
import sys

if __package__ in (None, ""):
    # Run as a script, Python puts this folder first on the path, where sims' sub-packages would
    # shadow top-level modules and `import sims` would miss this checkout: put its root there instead.
    _here = os.path.dirname(os.path.abspath(__file__))
    sys.path[:] = [os.path.dirname(_here)] + [p for p in sys.path if os.path.abspath(p or ".") != _here]

from sims.experiments.run import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
