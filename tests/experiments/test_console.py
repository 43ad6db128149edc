"""The progress bar over chunks: compiling is timed apart, and the time left counts running only."""

from __future__ import annotations

import io

import jax
import jax.monitoring
import jax.numpy as jnp
import pytest

from curio.experiments import console

COMPILE = "/jax/core/compile/backend_compile_duration"


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


@pytest.fixture
def clock(monkeypatch):
    c = Clock()
    monkeypatch.setattr(console.time, "perf_counter", c)
    return c


def test_the_time_left_leaves_out_the_compiling(clock):
    out = io.StringIO()
    bar = console.ChunkBar(5, stream=out)
    assert bar.eta_s() is None
    with bar.chunk():
        jax.monitoring.record_event_duration_secs(COMPILE, 40.0)  # as XLA reports a compile
        clock.now += 45.0  # 40 s compiling, 5 s running
    bar.done(1)
    assert bar.compile_s == 40.0 and bar.running_s() == 5.0
    assert bar.eta_s() == 20.0  # 4 chunks of 5 s; counting the compile would say 180
    with bar.chunk():
        clock.now += 7.0
    bar.done(2)
    assert bar.eta_s() == pytest.approx(12.0 / 2 * 3)
    text = out.getvalue()
    assert text.startswith("  compiling the chunk program … 40.0 s\n")
    assert "1/5 chunks,  45.0 s elapsed, ~  20 s left" in text
    assert text.count("compiling") == 1
    for _ in range(3):
        with bar.chunk():
            clock.now += 1.0
    bar.done(5)
    assert out.getvalue().endswith("5/5 chunks,  55.0 s elapsed, ~   0 s left \n")


def test_a_program_loaded_from_the_persistent_cache_says_so(clock):
    out = io.StringIO()
    bar = console.ChunkBar(2, stream=out)
    with bar.chunk():
        jax.monitoring.record_event(console.CACHE_HIT_EVENT)
        jax.monitoring.record_event_duration_secs(COMPILE, 0.5)
        clock.now += 0.6
    assert (
        out.getvalue()
        == "  compiling the chunk program … 0.5 s (loaded from the compilation cache)\n"
    )


def test_programs_loaded_whole_say_so_and_their_loading_counts_as_compiling(clock):
    """Programs loaded whole (`curio.programs`) on another thread emit no compile event in the
    block: the block's wall time is their loading, and the line says they were not compiled."""
    out = io.StringIO()
    bar = console.ChunkBar(3, stream=out)
    with bar.chunk():
        bar.loaded_whole(2)
        clock.now += 0.3
    bar.done(1)
    assert out.getvalue().startswith(
        "  compiling the chunk program … 0.3 s (loaded whole, neither traced nor compiled)\n"
    )
    assert bar.compile_s == pytest.approx(0.3) and bar.running_s() == 0.0


def test_programs_compiled_at_once_count_as_the_time_they_took(clock):
    """Two programs compiled on two threads at once report 6 s and 5 s in 7 s of wall time:
    the compiling is 7 s, not 11, and the running time after it is not below zero."""
    out = io.StringIO()
    bar = console.ChunkBar(3, stream=out)
    with bar.chunk():
        jax.monitoring.record_event_duration_secs(COMPILE, 6.0)
        jax.monitoring.record_event_duration_secs(COMPILE, 5.0)
        clock.now += 7.0
    assert bar.compile_s == 7.0
    assert out.getvalue() == "  compiling the chunk program … 7.0 s\n"
    with bar.chunk():
        clock.now += 2.0
    bar.done(1)
    assert bar.running_s() == 2.0 and bar.eta_s() == 4.0


def test_a_resumed_run_counts_only_its_own_chunks(clock):
    bar = console.ChunkBar(10, first=6, enabled=False)
    with bar.chunk():
        clock.now += 3.0
    bar.done(7)
    assert bar.eta_s() == 9.0  # 3 chunks left at 3 s, not 7 chunks' worth


def test_a_real_compile_is_measured_and_a_cached_one_is_not():
    out = io.StringIO()
    bar = console.ChunkBar(2, stream=out)
    f = jax.jit(lambda x: jnp.sin(x) * 3.0 + 1.25)
    with bar.chunk():
        f(jnp.ones(7)).block_until_ready()
    measured = bar.compile_s
    assert measured > 0.0
    with bar.chunk():
        f(jnp.ones(7)).block_until_ready()
    assert bar.compile_s == measured
    assert out.getvalue().startswith("  compiling the chunk program … ")


def test_a_disabled_bar_writes_nothing_and_bad_counts_are_refused(capsys):
    bar = console.ChunkBar(1, enabled=False)
    with bar.chunk():
        pass
    bar.done(1)
    with console.stage("drawing", enabled=False):
        pass
    assert capsys.readouterr().err == ""
    with pytest.raises(ValueError, match="0 <= first <= total"):
        console.ChunkBar(3, first=4)


def test_a_stage_says_what_it_does_and_how_long_it_took(clock):
    out = io.StringIO()
    with console.stage("drawing figure2.png", stream=out):
        assert out.getvalue() == "  drawing figure2.png … "
        clock.now += 2.5
    assert out.getvalue() == "  drawing figure2.png … 2.5 s\n"
