"""``python -m kaplan_fcr_ros.cli``: the same as ``kaplan-fcr``."""

import sys

from . import main

sys.exit(main())
