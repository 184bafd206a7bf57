"""A log line before numba compiles, so that a fresh install's first build or query does not wait in silence.

On a fresh install (or after a kernel changes, or with a new ``NUMBA_CACHE_DIR``) numba compiles the
kernels on first use: about 10 s before a build's first tile and a few seconds before the first query;
later runs load them from numba's on-disk cache. :func:`install_compile_notice` registers a listener on
numba's compile events (``numba.core.event``) that logs one INFO line when a wave of compilation starts
(the first compilation after a second without any), one more every few seconds while it goes on (naming
the kernel it is at), and, at DEBUG, how long the wave took.
"""

from __future__ import annotations

import logging
import threading
import time

from numba.core import event

__all__ = ["COMPILE_REMINDER", "COMPILE_WAVE_GAP", "install_compile_notice"]

logger = logging.getLogger(__name__)

#: Seconds without compiling after which the next compilation starts a new wave (and a new notice).
COMPILE_WAVE_GAP = 1.0
#: Seconds after a notice when a wave still compiling gets another line (naming the kernel it is at).
COMPILE_REMINDER = 3.0


class _CompileNotice(event.Listener):
    """Logs the start of each wave of numba compilation (outermost compiles only; nested ones are inside)."""

    def __init__(self):
        self._lock = threading.Lock()
        self._depth = 0
        self._wave_start = None
        self._last_end = -float("inf")
        self._last_notice = -float("inf")
        self._compiled = 0

    def on_start(self, event_):
        with self._lock:
            self._depth += 1
            if self._depth > 1:
                return
            now = time.perf_counter()
            continuing = now - self._last_end < COMPILE_WAVE_GAP and self._wave_start is not None
            if continuing:
                self._compiled += 1
                if now - self._last_notice < COMPILE_REMINDER:
                    return
            else:
                self._wave_start, self._compiled = now, 1
            self._last_notice = now
            elapsed = now - self._wave_start
        dispatcher = event_.data.get("dispatcher")
        name = getattr(getattr(dispatcher, "py_func", None), "__qualname__", "a kernel")
        if continuing:
            logger.info("numba is still compiling the kernels (now: %s; %.0f s so far)", name, elapsed)
        else:
            logger.info("numba is compiling the kernels (first: %s): a fresh install or a changed kernel waits up to "
                        "about 10 s here, once; later runs load them from numba's on-disk cache", name)

    def on_end(self, event_):
        with self._lock:
            self._depth = max(0, self._depth - 1)
            if self._depth:
                return
            self._last_end = time.perf_counter()
            start, count = self._wave_start, self._compiled
        if start is not None:
            logger.debug("numba compiled %d kernel(s) in %.1f s so far in this wave", count, self._last_end - start)


_listener: _CompileNotice | None = None
_install_lock = threading.Lock()


def install_compile_notice() -> None:
    """Register the compile-notice listener with numba, once per process (later calls do nothing)."""
    global _listener
    with _install_lock:
        if _listener is None:
            _listener = _CompileNotice()
            event.register("numba:compile", _listener)
