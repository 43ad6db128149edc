"""The live terminal view of `curio robot`: cycle time, compute time, surprise, policy, faults.

A thread of its own reads the loop's `snapshot()` a few times a second and redraws one line on
stderr when it is a terminal (plain lines every few seconds otherwise, e.g. into a log file), so
drawing never costs the loop a cycle.
"""

from __future__ import annotations

import shutil
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["View", "format_line"]

_POLICIES = {-1: "non-reactive"}


def _ms(p: dict[str, float | None], key: str) -> str:
    value = p.get(key)
    return "  -  " if value is None else f"{value:5.1f}"


def format_line(snap: dict[str, Any], gvf_names: Sequence[str], policy_names: Sequence[str]) -> str:
    """One line of the view from a loop snapshot.

    Example:
      >>> snap = {"cycle": 120, "period_ms": {"p50": 30.0, "p99": 30.4}, "compute_ms":
      ...     {"p50": 1.2, "p99": 2.5}, "z": [0.1, 0.25], "policy": 1, "stale_stops": 1,
      ...     "overruns": 0, "parse_errors": 3, "reconnects": 0, "holding": []}
      >>> line = format_line(snap, ["rotation", "forward"], ["rotate", "forward"])
      >>> for part in line.split(" | "):
      ...     print(part)
      cycle    120
      period p50  30.0 p99  30.4 ms
      step p50   1.2 p99   2.5 ms
      Z rotation 0.100 forward 0.250
      policy forward
      stale stops 1 overruns 0 parse errors 3 reconnects 0
    """
    period, compute = snap["period_ms"], snap["compute_ms"]
    parts = [
        f"cycle {snap['cycle']:6d}",
        f"period p50 {_ms(period, 'p50')} p99 {_ms(period, 'p99')} ms",
        f"step p50 {_ms(compute, 'p50')} p99 {_ms(compute, 'p99')} ms",
    ]
    z = snap.get("z")
    if z:
        names = list(gvf_names) + [f"gvf{i}" for i in range(len(gvf_names), len(z))]
        parts.append("Z " + " ".join(f"{n} {v:.3f}" for n, v in zip(names, z, strict=False)))
    policy = snap.get("policy")
    if policy is not None:
        name = _POLICIES.get(policy) or (
            policy_names[policy] if 0 <= policy < len(policy_names) else str(policy)
        )
        parts.append(f"policy {name}")
    parts.append(
        f"stale stops {snap['stale_stops']} overruns {snap['overruns']} "
        f"parse errors {snap['parse_errors']} reconnects {snap['reconnects']}"
    )
    if snap.get("holding"):  # first, so that a narrow terminal never cuts it off
        parts.insert(0, "WHEELS HELD: " + ", ".join(snap["holding"]))
    if snap.get("safety_hold"):
        parts.insert(0, f"SAFETY HOLD ({snap['safety_hold']}): press r to re-arm")
    return " | ".join(parts)


class View:
    """Redraws the loop's numbers on a stream from a thread of its own.

    Args:
      snapshot: `() -> dict`, e.g. `Loop.snapshot`.
      gvf_names, policy_names: for the labels.
      stream: where to draw (stderr).
      interval: s between redraws on a terminal (4 a second).
      plain_interval: s between lines when the stream is not a terminal.
    """

    def __init__(
        self,
        snapshot: Callable[[], dict[str, Any]],
        gvf_names: Sequence[str] = (),
        policy_names: Sequence[str] = (),
        *,
        stream=None,
        interval: float = 0.25,
        plain_interval: float = 5.0,
    ):
        self.snapshot = snapshot
        self.gvf_names, self.policy_names = tuple(gvf_names), tuple(policy_names)
        self.stream = stream if stream is not None else sys.stderr
        isatty = getattr(self.stream, "isatty", None)
        self.tty = bool(isatty and isatty())
        self.interval = interval if self.tty else plain_interval
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.lines = 0

    def draw(self) -> None:
        """Draw once now."""
        try:
            line = format_line(self.snapshot(), self.gvf_names, self.policy_names)
        except Exception as err:  # the view must never take the run down
            line = f"(view: {err!r})"
        if self.tty:
            width = shutil.get_terminal_size((200, 24)).columns - 1
            self.stream.write("\r\x1b[K" + line[:width])
        else:
            self.stream.write(line + "\n")
        self.stream.flush()
        self.lines += 1

    def start(self) -> View:
        def run():
            while not self._stop.wait(self.interval):
                self.draw()

        self._thread = threading.Thread(target=run, name="curio-view", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop redrawing; draw the last numbers and end the line."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
            self.draw()
            if self.tty:
                self.stream.write("\n")
                self.stream.flush()
