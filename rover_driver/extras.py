"""The optional parts of the install, and the extra each comes with.

The service's core (``pip install .``: pymavlink, python-can, numpy, mcap, pyserial, ...)
drives a rover and records its logs. Figures, the live view and campaigns come with
extras, so a companion computer does not carry them: ``[plot]`` (matplotlib), ``[live]``
(foxglove-sdk), ``[campaign]`` (Dask), ``[identify]`` (SciPy's least squares for
``rover-driver identify``); ``[all]`` is the four. A command that needs one
that is missing says which, in one line (:func:`need`), instead of a traceback."""

from __future__ import annotations

import importlib
from types import ModuleType

from rover_driver.errors import MissingExtraError

__all__ = ["EXTRAS", "need"]

#: each extra and what it installs (pyproject.toml's [project.optional-dependencies])
EXTRAS = {
    "plot": "matplotlib",
    "live": "foxglove-sdk",
    "campaign": "dask[distributed]",
    "identify": "scipy",
}


def need(module: str, extra: str, what: str) -> ModuleType:
    """``module``, imported; if it is not installed, a :class:`MissingExtraError` naming
    ``what`` needs it and the extra that brings it."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtraError(
            f"{what} needs {EXTRAS[extra]}, which this install does not have: "
            f"pip install 'rover-driver[{extra}]' (from a clone: pip install -e '.[{extra}]')"
        ) from exc
