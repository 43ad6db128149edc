"""The faults the fake Create injects: their names, their parameters (`FaultSpec`) and a run's
plan of them (`plan_faults`). Standard library at the top: `curio robot`'s argument parsing
reads the names without importing the fake (NumPy, JAX); `plan_faults` imports NumPy when it
is called."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

__all__ = ["AGENT_KINDS", "FAULT_KINDS", "SAFETY_KINDS", "FaultSpec", "plan_faults"]

# injected at random times by `--faults all`; each is described in curio.robot.fake
FAULT_KINDS = (
    "noise",
    "checksum",
    "drop",
    "stall",
    "disconnect",
    "camera_freeze",
    "camera_loss",
    "agent_hang",
    "payload",
)

SAFETY_KINDS = ("cliff", "wheel_drop")
AGENT_KINDS = ("agent_hang", "agent_kill")  # done by the agent's process to itself
# each kind's default duration, s, and its parameters with their defaults
_DEFAULTS: dict[str, tuple[float, dict[str, Any]]] = {
    "noise": (0.3, {"burst": 24}),
    "checksum": (0.2, {}),
    "drop": (0.2, {"count": 1}),
    "stall": (0.3, {}),
    "disconnect": (0.5, {}),
    "payload": (0.0, {"kg": 2.3}),
    "cliff": (0.2, {}),
    "wheel_drop": (0.2, {}),
    "camera_freeze": (0.3, {}),
    "camera_loss": (0.3, {}),
    "agent_hang": (0.3, {}),
    "agent_kill": (0.0, {}),
}


@dataclasses.dataclass(frozen=True, init=False)
class FaultSpec:
    """One fault the fake injects: `kind` at `at_s` s after it is ready, for `duration_s` s.

    Attributes:
      kind: one of FAULT_KINDS or SAFETY_KINDS.
      at_s: when, seconds after the fake became ready (≥ 0).
      duration_s: how long (≥ 0); default per kind (stall 0.3 s: over 3 cycles of 30 ms).
      params: the kind's parameters (noise: burst; drop: count; payload: kg).
    """

    kind: str
    at_s: float
    duration_s: float
    params: dict

    def __init__(self, kind: str, at_s: float, duration_s: float | None = None, **params):
        if kind not in _DEFAULTS:
            raise ValueError(f"unknown fault kind {kind!r}; allowed: {sorted(_DEFAULTS)}")
        default_duration, allowed = _DEFAULTS[kind]
        unknown = sorted(set(params) - set(allowed))
        if unknown:
            raise ValueError(
                f"fault {kind!r} takes parameters {sorted(allowed) or 'none'}, got {unknown}"
            )
        duration_s = default_duration if duration_s is None else duration_s
        for name, value in (("at_s", at_s), ("duration_s", duration_s)):
            if isinstance(value, bool) or not isinstance(value, int | float) or not value >= 0:
                raise ValueError(f"fault {kind!r}: {name} must be a number ≥ 0, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"fault {kind!r}: {name} must be finite, got {value!r}")
        merged = {**allowed, **params}
        for name in ("burst", "count"):
            if name in merged and (
                isinstance(merged[name], bool)
                or not isinstance(merged[name], int)
                or not 1 <= merged[name] <= 255
            ):
                raise ValueError(f"fault {kind!r}: {name} must be an int in 1..255")
        if "kg" in merged and not (
            isinstance(merged["kg"], int | float) and 0 <= merged["kg"] <= 50
        ):
            raise ValueError(f"fault {kind!r}: kg must be a number in [0, 50]")
        object.__setattr__(self, "kind", kind)
        object.__setattr__(self, "at_s", float(at_s))
        object.__setattr__(self, "duration_s", float(duration_s))
        object.__setattr__(self, "params", merged)


def plan_faults(kinds: Sequence[str] | str, duration_s: float, seed: int = 0) -> list[FaultSpec]:
    """Faults of `kinds` spread over a run of `duration_s` seconds, one in each equal slot.

    Kind k of K starts near (k + 1)·duration_s/(K + 1), jittered by up to a quarter slot with
    `seed`; the payload, if asked for, comes last (seed A puts it on after learning). Stalls
    last 0.3 s, long enough to trip a watchdog of 3 cycles of 30 ms.

    Args:
      kinds: fault kinds, or "all" for FAULT_KINDS.
      duration_s: the run's length, s.
      seed: the jitter's seed.

    Raises:
      ValueError: an unknown kind, or a run too short to keep the faults apart.
    """
    if isinstance(kinds, str):
        kinds = list(FAULT_KINDS) if kinds == "all" else [k for k in kinds.split(",") if k]
    kinds = list(kinds)
    for kind in kinds:
        if kind not in _DEFAULTS:
            raise ValueError(f"unknown fault kind {kind!r}; allowed: {sorted(_DEFAULTS)} or 'all'")
    if not kinds:
        return []
    kinds = [k for k in kinds if k != "payload"] + [k for k in kinds if k == "payload"]
    slot = float(duration_s) / (len(kinds) + 1)
    longest = max(_DEFAULTS[k][0] for k in kinds)
    if not slot >= 2 * longest + 0.2:
        raise ValueError(
            f"a run of {duration_s} s is too short for {len(kinds)} faults: give at least "
            f"{(2 * longest + 0.2) * (len(kinds) + 1):.1f} s"
        )
    import numpy as np  # here, so that the fault names above load without NumPy

    rng = np.random.default_rng(seed)
    return [
        FaultSpec(kind, at_s=(k + 1) * slot + rng.uniform(-0.25, 0.25) * slot)
        for k, kind in enumerate(kinds)
    ]
