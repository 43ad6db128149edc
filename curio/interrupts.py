"""Ctrl-C and SIGTERM that always interrupt, even during a garbage collection.

Python runs a signal handler at the next bytecode of the main thread, and that bytecode may be
inside a garbage-collection callback (JAX registers one): an exception raised there is
swallowed ("Exception ignored in: <function _xla_gc_callback ...>"), and the program goes on
as if Ctrl-C had never been pressed. Measured on `curio robot`: a Ctrl-C during the agent's
compile was lost that way and the run went on for its whole duration.

`Interrupts` turns SIGINT and SIGTERM into KeyboardInterrupt where the program is. A signal
handled inside a garbage-collection callback (the interrupted frame, or one of its callers, is
one of `gc.callbacks`) is remembered and delivered again 5 ms later (`_thread.interrupt_main`
from a short-lived timer thread; a re-delivery from the callback itself would land in it
again), until it lands outside one. `check()` raises it too, for code that wants to be sure at
a given point.

Example:
  >>> with Interrupts() as interrupts:
  ...     interrupts.signalled is None
  True
"""

from __future__ import annotations

import _thread
import gc
import signal
import threading

__all__ = ["Interrupts"]


class Interrupts:
    """A context in which SIGINT and SIGTERM raise KeyboardInterrupt, never inside a collection.

    A no-op off the main thread (signals can only be handled there). On exit, or at
    `release()`, the handlers from before are back.

    Attributes:
      signalled: the last signal's number, or None.
    """

    def __init__(self, signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)) -> None:
        self.signalled: int | None = None
        self._signals = signals
        self._previous: dict = {}

    def __enter__(self) -> Interrupts:
        if threading.current_thread() is threading.main_thread():
            for sig in self._signals:
                self._previous[sig] = signal.signal(sig, self._on_signal)
        return self

    def __exit__(self, *exc) -> None:
        self._restore()

    def check(self) -> None:
        """Raise KeyboardInterrupt if a signal came while this was active."""
        if self.signalled is not None:
            raise KeyboardInterrupt

    def release(self) -> None:
        """Give the signals back their handlers from before, then `check()`."""
        self._restore()
        self.check()

    # --- internals ---------------------------------------------------------------------------

    def _on_signal(self, signum, frame) -> None:
        self.signalled = signum
        if _in_gc_callback(frame):
            # raised here it would be swallowed: again in a moment, after the collection (a
            # signal whose handler is the default by then is not delivered at all)
            threading.Timer(0.005, _thread.interrupt_main, (signum,)).start()
            return
        raise KeyboardInterrupt

    def _restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}


def _in_gc_callback(frame) -> bool:
    """Whether `frame` or one of its callers is a garbage-collection callback's."""
    codes = set()
    for callback in gc.callbacks:
        code = getattr(getattr(callback, "__func__", callback), "__code__", None)
        if code is not None:
            codes.add(code)
    while frame is not None:
        if frame.f_code in codes:
            return True
        frame = frame.f_back
    return False
