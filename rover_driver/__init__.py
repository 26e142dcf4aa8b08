"""rover-driver: double-loop trajectory tracking for differential-drive rovers.

The package is laid out as in ``DESIGN.md``: pure maths in :mod:`rover_driver.control`,
transports in :mod:`rover_driver.links`, the control service in :mod:`rover_driver.service`,
MCAP logs in :mod:`rover_driver.recording` and one module per subcommand in
:mod:`rover_driver.cli`.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("rover-driver")
except PackageNotFoundError:  # running from a checkout that was never installed
    __version__ = "0+unknown"

__all__ = ["__version__"]
