"""`python -m sims.experiments`: the modality-drop experiment (see sims.experiments.table)."""

import sys

from sims.experiments.table import main

sys.exit(main())
