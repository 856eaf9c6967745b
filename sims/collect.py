"""`python -m sims.collect`: collect VO training pairs. The command lives in `sims.data.collection`;
see `python -m sims.collect --help`."""

import sys

from sims.data.collection import main

if __name__ == "__main__":
    sys.exit(main())
