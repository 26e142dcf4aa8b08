"""``python -m rover_driver`` is ``rover-driver``."""

import sys

from rover_driver.cli import main

sys.exit(main())
