"""Ctrl-C and SIGTERM interrupt, even when they land where Python swallows exceptions."""

from __future__ import annotations

import gc
import os
import signal
import time

import pytest

from curio.interrupts import Interrupts


def _signal_inside_the_next_collection(sig):
    sent = []

    def during_collection(phase, info):
        if phase == "start" and not sent:
            sent.append(True)
            os.kill(os.getpid(), sig)

    return sent, during_collection


def test_a_signal_raises_keyboardinterrupt_and_the_handlers_come_back():
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt), Interrupts() as interrupts:
        os.kill(os.getpid(), signal.SIGTERM)  # without it, SIGTERM ends the process outright
        time.sleep(1.0)
    assert interrupts.signalled == signal.SIGTERM
    assert signal.getsignal(signal.SIGTERM) is before


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_inside_a_collection_is_not_swallowed_but_raised_after_it(sig):
    # raised inside a gc callback, Python swallows it ("Exception ignored in ..."): JAX's
    # callback made a Ctrl-C during curio robot's compile go unnoticed
    sent, during_collection = _signal_inside_the_next_collection(sig)
    # SIG_IGN where the suite was started in the background, else Python's default
    before = signal.getsignal(signal.SIGINT)
    reached = []
    with pytest.raises(KeyboardInterrupt), Interrupts() as interrupts:
        gc.callbacks.append(during_collection)  # as JAX's: a signal handled inside it
        try:
            gc.collect()
            assert sent and interrupts.signalled == sig  # swallowed there, and remembered
            reached.append("after the collection")
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline:  # the re-delivery comes within milliseconds
                time.sleep(0.001)
            reached.append("never")
        finally:
            gc.callbacks.remove(during_collection)
    assert reached == ["after the collection"]
    with pytest.raises(KeyboardInterrupt):
        interrupts.check()  # and a caller can ask at any point
    assert signal.getsignal(signal.SIGINT) is before


def test_release_hands_the_signals_back_and_says_if_one_came():
    before = signal.getsignal(signal.SIGINT)
    with Interrupts() as interrupts:
        assert signal.getsignal(signal.SIGINT) is not before  # taken over
        interrupts.release()
        assert signal.getsignal(signal.SIGINT) is before
    with Interrupts() as interrupts:
        interrupts.signalled = signal.SIGINT  # as the handler records one
        with pytest.raises(KeyboardInterrupt):
            interrupts.release()


def test_a_signal_swallowed_in_a_weak_reference_callback_is_raised_after_it():
    import weakref

    class Thing:
        pass

    reached = []
    with pytest.raises(KeyboardInterrupt), Interrupts():
        thing = Thing()
        ref = weakref.ref(thing, lambda _: os.kill(os.getpid(), signal.SIGINT))
        del thing  # the callback runs now, and Python swallows what it raises
        reached.append("after the callback")
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            time.sleep(0.001)
        reached.append("never")
    assert reached == ["after the callback"] and ref() is None
