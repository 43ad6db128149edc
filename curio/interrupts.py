"""Ctrl-C and SIGTERM that always interrupt, even when they land in a callback Python runs for
itself.

Python runs a signal handler at the next bytecode of the main thread, and that bytecode may be
inside a callback that the interpreter calls on its own: a garbage-collection callback (JAX
registers one), a weak reference's callback, a `__del__`. An exception raised there cannot
propagate: Python hands it to `sys.unraisablehook` ("Exception ignored in: <function
_xla_gc_callback ...>") and the program goes on as if Ctrl-C had never been pressed. Measured
on `curio robot`: a Ctrl-C during the agent's compile was lost that way, and the run went on
for its whole duration.

`Interrupts` turns SIGINT and SIGTERM into KeyboardInterrupt where the program is, and while it
is active it watches `sys.unraisablehook`: its own KeyboardInterrupt arriving there (swallowed)
is delivered again 5 ms later (`_thread.interrupt_main` from a short-lived thread; a
re-delivery from inside the callback would land in it again), until it lands where it can
propagate. A signal handled inside the hook itself (a re-delivery that came while the main
thread was there, on a loaded machine) is swallowed by Python as well, so the hook catches it
and schedules the re-delivery all the same; of the re-deliveries scheduled, only the newest
fires, and none after the context has ended. `check()` raises it too, for code that wants to
be sure at a given point.

Example:
  >>> with Interrupts() as interrupts:
  ...     interrupts.signalled is None
  True
"""

from __future__ import annotations

import _thread
import signal
import sys
import threading
import time

__all__ = ["Interrupts"]


class Interrupts:
    """A context in which SIGINT and SIGTERM raise KeyboardInterrupt, and one that Python
    swallowed (`sys.unraisablehook`) is delivered again.

    A no-op off the main thread (signals can only be handled there). On exit, or at
    `release()`, the handlers from before are back.

    Attributes:
      signalled: the last signal's number, or None.
    """

    def __init__(self, signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)) -> None:
        self.signalled: int | None = None
        self._signals = signals
        self._previous: dict = {}
        self._previous_hook = None
        self._active = False
        self._token = 0  # the newest scheduled re-delivery's

    def __enter__(self) -> Interrupts:
        if threading.current_thread() is threading.main_thread():
            for sig in self._signals:
                self._previous[sig] = signal.signal(sig, self._on_signal)
            self._previous_hook = sys.unraisablehook
            sys.unraisablehook = self._on_unraisable
            self._active = True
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
        raise KeyboardInterrupt

    def _on_unraisable(self, unraisable) -> None:
        try:
            if not (isinstance(unraisable.exc_value, KeyboardInterrupt) and self.signalled):
                (self._previous_hook or sys.__unraisablehook__)(unraisable)
                return
        except KeyboardInterrupt:
            pass  # a signal handled inside this hook: swallowed too, so delivered again below
        # swallowed where it was raised: again in a moment, somewhere it can propagate (a
        # signal whose handler is the default by then is not delivered at all)
        while True:
            self._token += 1
            try:
                _thread.start_new_thread(self._deliver_later, (self._token,))
                return
            except KeyboardInterrupt:
                continue  # one more came in here: the thread scheduled next is the one to fire

    def _deliver_later(self, token: int) -> None:
        time.sleep(0.005)
        if token == self._token and self._active and self.signalled is not None:
            _thread.interrupt_main(self.signalled)

    def _restore(self) -> None:
        self._active = False
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}
        if self._previous_hook is not None:
            if sys.unraisablehook == self._on_unraisable:
                sys.unraisablehook = self._previous_hook
            self._previous_hook = None
