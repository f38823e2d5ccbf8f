"""``python -m robopid.cli``."""

import sys

from . import main

sys.exit(main())
