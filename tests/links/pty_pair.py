"""Two serial ports joined by a null-modem cable, made of pseudo-terminals: what
``socat pty,raw pty,raw`` does, in a thread, so serial links are tested without hardware."""

from __future__ import annotations

import contextlib
import os
import select
import threading
import tty
from collections.abc import Iterator


@contextlib.contextmanager
def pty_pair() -> Iterator[tuple[str, str]]:
    """Yields two device paths (``/dev/pts/N``); bytes written to one come out of the other."""
    (m1, s1), (m2, s2) = os.openpty(), os.openpty()
    for fd in (s1, s2):
        tty.setraw(fd)
    stop = threading.Event()

    def forward() -> None:
        peer = {m1: m2, m2: m1}
        while not stop.is_set():
            ready, _, _ = select.select([m1, m2], [], [], 0.02)
            for fd in ready:
                try:
                    data = os.read(fd, 4096)
                except OSError:
                    continue  # no reader on that side just now
                os.write(peer[fd], data)

    thread = threading.Thread(target=forward, name="pty null modem", daemon=True)
    thread.start()
    try:
        yield os.ttyname(s1), os.ttyname(s2)
    finally:
        stop.set()
        thread.join(timeout=2.0)
        for fd in (m1, s1, m2, s2):
            os.close(fd)
