"""Shared test setup.

Hypothesis runs derandomised (the same examples every run, no example database), so the
suite is deterministic; ``HYPOTHESIS_PROFILE=explore`` runs it with fresh random examples.
"""

import os

from hypothesis import settings

settings.register_profile("deterministic", derandomize=True, database=None)
settings.register_profile("explore", max_examples=2000)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))


# --- leak guard: every test must close the buses and stop the threads it starts ---------

import threading  # noqa: E402
import time  # noqa: E402
import weakref  # noqa: E402

import can  # noqa: E402
import pytest  # noqa: E402

_buses: "weakref.WeakSet[can.BusABC]" = weakref.WeakSet()
_original_bus_init = can.BusABC.__init__


def _tracking_init(self, *args, **kwargs):  # type: ignore[no-untyped-def]
    _original_bus_init(self, *args, **kwargs)
    _buses.add(self)


can.BusABC.__init__ = _tracking_init  # type: ignore[method-assign]

THREAD_GRACE_S = 2.0
#: process-wide pools a library starts once and keeps, idle, for the process's life
#: (distributed's offload executor): not a test's leak
PROCESS_POOLS = ("Dask-Offload",)


@pytest.fixture(autouse=True)
def in_a_scratch_directory(tmp_path, monkeypatch):
    """Every test runs in its own empty directory, so runs' default logs/ land there."""
    monkeypatch.chdir(tmp_path)


@pytest.fixture(autouse=True)
def no_leaked_buses_or_threads(request):
    """Fails a test that leaves a python-can bus open or a thread running behind it (but
    the process-wide pools, and the threads a module's ``SHARED_THREADS`` prefixes name:
    those of a fixture its tests share)."""
    allowed = PROCESS_POOLS + tuple(getattr(request.module, "SHARED_THREADS", ()))
    threads_before = set(threading.enumerate())
    buses_before = set(_buses)
    yield
    leaked_buses = [b for b in _buses if b not in buses_before and not b._is_shutdown]
    for bus in leaked_buses:
        bus.shutdown()
    deadline = time.monotonic() + THREAD_GRACE_S
    while True:
        leaked_threads = [
            t
            for t in threading.enumerate()
            if t not in threads_before
            and t.is_alive()
            and not t.name.startswith(allowed)
            # a thread Python did not start (foxglove-sdk's Rust runtime logging into Python):
            # threading lists it as alive for ever once it has called in, and no test can
            # start or stop one with threading
            and not isinstance(t, threading._DummyThread)
        ]
        if not leaked_threads or time.monotonic() > deadline:
            break
        time.sleep(0.01)
    assert not leaked_buses, f"test left CAN buses open: {leaked_buses}"
    assert not leaked_threads, f"test left threads running: {leaked_threads}"


# --- logging: a command a test runs (main(...)) gives the root logger a handler on that
# test's captured stderr; it is removed after the test, so a later test's records do not
# go to a closed stream ("--- Logging error ---" and a traceback in that test's output).
# pytest's own capture handlers (module _pytest.logging) are pytest's to add and remove.

import logging  # noqa: E402

_OUR_LOGGERS = ("rover_driver", "sim_bridge")


@pytest.fixture(autouse=True)
def _logging_set_up_restored():
    root = logging.getLogger()
    level = root.level
    ours = {name: logging.getLogger(name).level for name in _OUR_LOGGERS}
    yield
    for handler in list(root.handlers):
        if type(handler).__module__ != "_pytest.logging":
            root.removeHandler(handler)
            handler.close()
    root.setLevel(level)
    for name, was in ours.items():
        logging.getLogger(name).setLevel(was)
