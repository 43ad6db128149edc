"""What a long run says on stderr while it works: a progress bar over its chunks that tells
compiling apart from running, and a line for each stage that takes a while (drawing figures).

The first chunk a process runs compiles the chunk program before it runs it: on a 2-core CPU
that is most of a minute, many times the time a chunk takes to run. Counted in the rate, it
makes the first estimate of the time left several times too long. So the bar times what JAX
reports as compiling (its tracing, lowering and backend-compile durations, through
`jax.monitoring`) on a line of its own, and estimates the time left from the running time
alone, chunk by chunk:

      compiling the chunk program … 41.3 s
      [###...........................] 2/17 chunks, 47.9 s elapsed, ~50 s left
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Iterator
from typing import TextIO

import jax.monitoring

__all__ = ["CACHE_HIT_EVENT", "COMPILE_EVENTS", "ChunkBar", "stage"]

# JAX's count of programs loaded from its persistent compilation cache rather than compiled
CACHE_HIT_EVENT = "/jax/compilation_cache/cache_hits"

# the durations JAX reports for turning a Python function into an executable
COMPILE_EVENTS = frozenset(
    {
        "/jax/core/compile/jaxpr_trace_duration",
        "/jax/core/compile/jaxpr_to_mlir_module_duration",
        "/jax/core/compile/backend_compile_duration",
    }
)


class ChunkBar:
    """A progress bar over chunks `first .. total - 1`, on `stream` (default stderr).

    Use it as: `with bar.chunk(): out = jitted(...)` around the call that may compile (JAX
    compiles inside the call that needs it, before dispatching), then `bar.done(index + 1)`
    once the chunk's results are in hand.

    Args:
      total: chunks in the whole run.
      first: chunks already done (a resumed run starts there).
      enabled: False draws nothing (and still times).
      stream: where to write; default `sys.stderr` at each write.
      width: characters of the bar.
    """

    def __init__(
        self,
        total: int,
        *,
        first: int = 0,
        enabled: bool = True,
        stream: TextIO | None = None,
        width: int = 30,
    ):
        if total < 1 or not 0 <= first <= total:
            raise ValueError(f"need total >= 1 and 0 <= first <= total, got {total}, {first}")
        self.total, self.first, self.enabled = total, first, enabled
        self._stream, self._width = stream, width
        self.started = time.perf_counter()
        self.compile_s = 0.0  # every compile inside `chunk()` so far
        self.cache_hits = 0  # programs loaded from JAX's persistent compilation cache instead
        self.program_hits = 0  # programs loaded whole from `curio.programs` (`loaded_whole`)
        self.done_count = first
        self._said_compiling = False

    def _write(self, text: str) -> None:
        if self.enabled:
            stream = self._stream or sys.stderr
            stream.write(text)
            stream.flush()

    def _listener(self, event: str, duration: float, **kwargs) -> None:
        if event in COMPILE_EVENTS:
            self.compile_s += duration

    def _counter(self, event: str, **kwargs) -> None:
        if event == CACHE_HIT_EVENT:
            self.cache_hits += 1

    @contextlib.contextmanager
    def chunk(self) -> Iterator[None]:
        """Time the compiling that happens inside the block; the first chunk says it compiles."""
        first = not self._said_compiling
        self._said_compiling = True
        if first:
            self._write("  compiling the chunk program … ")
        before, hits, whole = self.compile_s, self.cache_hits, self.program_hits
        began = time.perf_counter()
        jax.monitoring.register_event_duration_secs_listener(self._listener)
        jax.monitoring.register_event_listener(self._counter)
        try:
            yield
        finally:
            jax.monitoring.unregister_event_duration_listener(self._listener)
            jax.monitoring.unregister_event_listener(self._counter)
        # programs compiled at once on several threads report durations that overlap: the
        # block's compiling is at most its wall time
        wall = time.perf_counter() - began
        if self.program_hits > whole:  # loaded whole: the block's time is the loading
            self.compile_s = max(self.compile_s, before + wall)
        self.compile_s = before + min(self.compile_s - before, wall)
        if first:
            # loaded whole, compiled here, loaded from the persistent cache, or already
            # compiled in this process
            took = self.compile_s - before
            if self.program_hits > whole:
                said = f"{took:.1f} s (loaded whole, neither traced nor compiled)\n"
            elif not took:
                said = "none (compiled earlier in this process)\n"
            elif self.cache_hits > hits:
                said = f"{took:.1f} s (loaded from the compilation cache)\n"
            else:
                said = f"{took:.1f} s\n"
            self._write(said)

    def loaded_whole(self, count: int = 1) -> None:
        """`count` programs came whole from `curio.programs` (perhaps loaded on another thread
        before the block began), so the first chunk's line says they were neither traced nor
        compiled."""
        self.program_hits += count

    def running_s(self) -> float:
        """Seconds since the bar began, less the compiling."""
        return max(0.0, time.perf_counter() - self.started - self.compile_s)

    def eta_s(self) -> float | None:
        """Seconds left at the running rate so far; None before a chunk has finished."""
        done = self.done_count - self.first
        if done <= 0:
            return None
        return self.running_s() / done * (self.total - self.done_count)

    def done(self, count: int) -> None:
        """`count` chunks are done; redraw the bar (and end its line after the last)."""
        self.done_count = count
        filled = int(self._width * count / self.total)
        eta = self.eta_s()
        left = "" if eta is None else f", ~{eta:4.0f} s left"
        self._write(
            f"\r  [{'#' * filled}{'.' * (self._width - filled)}] {count}/{self.total} chunks, "
            f"{time.perf_counter() - self.started:5.1f} s elapsed{left} "
        )
        if count == self.total:
            self._write("\n")


@contextlib.contextmanager
def stage(text: str, *, enabled: bool = True, stream: TextIO | None = None) -> Iterator[None]:
    """Say `text …` before the block and how long it took after it, on one line of stderr."""
    started = time.perf_counter()
    out = stream or sys.stderr
    if enabled:
        out.write(f"  {text} … ")
        out.flush()
    yield
    if enabled:
        out.write(f"{time.perf_counter() - started:.1f} s\n")
        out.flush()
