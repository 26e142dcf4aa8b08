"""Shared test setup.

Hypothesis runs derandomised (the same examples every run, no example database), so the
suite is deterministic; ``HYPOTHESIS_PROFILE=explore`` runs it with fresh random examples.
"""

import os

from hypothesis import settings

settings.register_profile("deterministic", derandomize=True, database=None)
settings.register_profile("explore", max_examples=2000)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))
