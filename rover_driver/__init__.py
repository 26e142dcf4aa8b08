"""rover-driver: double-loop trajectory tracking for differential-drive rovers.

Layers, top to bottom (imports only point down; ``lint-imports`` checks it in CI):
:mod:`rover_driver.cli` (one module per subcommand) → :mod:`rover_driver.app` (the
assembly layer: whole config, stacks, simulations, replay, plots) →
:mod:`rover_driver.service`, :mod:`rover_driver.recording` and :mod:`sim_bridge` →
:mod:`rover_driver.links` and :mod:`rover_driver.tracking` → :mod:`rover_driver.control`
(pure maths) → :mod:`rover_driver.types`, ``errors``, ``params``, ``clock``. docs/development.md's
module map says what each module does.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("rover-driver")
except PackageNotFoundError:  # running from a checkout that was never installed
    __version__ = "0+unknown"

__all__ = ["__version__"]
