"""The service's wall clock: a stop request from a signal handler wakes its sleep, and can
never block it (it once took ``threading.Event``'s lock, which the main thread holds around
its own sleep: a SIGHUP landing there left ``run`` blocked for ever, seen once in CI)."""

import subprocess
import sys
import textwrap
import threading
import time

from rover_driver.clock import MonotonicClock

#: a signal every 0.2 ms into 20,000 sleeps of 0.5 ms, each handler interrupting the clock: the
#: Event-based clock deadlocked (or overflowed its stack with blocked nested handlers) in
#: every one of 3 tries
SIGNAL_STORM = textwrap.dedent(
    """
    import signal
    from rover_driver.clock import MonotonicClock

    clock = MonotonicClock()
    signal.signal(signal.SIGALRM, lambda signum, frame: clock.interrupt())
    signal.setitimer(signal.ITIMER_REAL, 0.0002, 0.0002)
    for _ in range(20000):
        clock.sleep_until(clock.now() + 0.0005)
    signal.setitimer(signal.ITIMER_REAL, 0, 0)
    signal.signal(signal.SIGALRM, signal.SIG_IGN)
    print("slept through the storm")
    """
)


def test_interrupts_from_a_signal_handler_never_block_the_sleeping_main_thread() -> None:
    done = subprocess.run(
        [sys.executable, "-c", SIGNAL_STORM],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == "slept through the storm"


def test_an_interrupt_wakes_a_long_sleep_and_only_that_one() -> None:
    clock = MonotonicClock()
    waker = threading.Timer(0.05, clock.interrupt)
    waker.start()
    start = time.monotonic()
    clock.sleep_until(start + 30.0)
    woken_after_s = time.monotonic() - start
    waker.join()
    assert woken_after_s < 10.0  # woken (within a 20 ms slice), not 30 s later
    start = time.monotonic()
    clock.sleep_until(start + 0.1)  # the interrupt was taken: this sleep runs its course
    assert time.monotonic() - start >= 0.1
