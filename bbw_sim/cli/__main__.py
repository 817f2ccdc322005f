"""``python -m bbw_sim.cli`` is ``bbw-sim`` (the tests run it so)."""

import sys

from . import main

sys.exit(main())
