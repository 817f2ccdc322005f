"""``python -m bbw_sim`` is ``bbw-sim``."""

import sys

from .cli import main

sys.exit(main())
