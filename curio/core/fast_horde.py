"""The horde's fast path: GTD(λ) for thousands of GVFs with rank-one updates deferred over a window.

A horde step on dense weights rewrites every GVF's w, h, e and ⟨δe⟩ (4·n numbers each), so
at 10,000 GVFs × 1,600 features it moves half a gigabyte per step and is bound by memory
bandwidth. Yet every change a step makes to those vectors is a scalar multiple of the trace, of
the step's binary features xₜ or of its next features xₜ₊₁. `FastHorde` keeps each vector as

    v = v₀ + c·e₀ + Σⱼ Cⱼ·uⱼ          (d = dd·d₀ + c·e₀ + Σⱼ Cⱼ·uⱼ for ⟨δe⟩; e = c·e₀ + Σⱼ Cⱼ·uⱼ)

where v₀, e₀, d₀ are the vectors at the start of the GVF's window, c, dd, Cⱼ are per-GVF
coefficients and uⱼ are the shared binary feature vectors of the last steps (a ring of 2·W
slots: xₜ and xₜ₊₁ of each of the last W steps). A step then needs only

- gathers of v₀, e₀ and d₀ at the m active indices (wᵀxₜ, wᵀxₜ₊₁, hᵀxₜ, ...), laid out
  feature-major so that each gather reads m contiguous rows; in a stream (xₜ the last step's
  xₜ₊₁) the sums at xₜ are the last step's at xₜ₊₁, kept (`carry`), so only those at xₜ₊₁ are
  read;
- the overlaps uⱼᵀxₜ of the ring with the new features (2·W numbers shared by all GVFs) and one
  product of them with each coefficient matrix;
- the scalars eₜ₋₁ᵀhₜ, ‖eₜ₋₁‖², ⟨δe⟩ₜᵀeₜ₋₁ and ⟨δe⟩ₜᵀhₜ (the MSPBE), kept up to date by
  recursions that are exact in real arithmetic (see `_step`);
- the materialisation of one W-th of the GVFs: each step the next slice of GVFs applies its
  window's coefficients to its vectors (one [n, 2W] × [2W, M/W] product per vector), starts a
  new window and recomputes its scalars exactly from the vectors. Every step does the same
  work, so no step is slower than the others, and rounding in the recursions lives at most W
  steps.

The results equal `Horde.update` (and so the contract's `gtd.update` on dense features) in real
arithmetic; the tests hold them to 1e-9 in float64 and to a few parts in 10⁴ of the size of the
numbers in float32 (`tests/core/test_fast_horde.py`). Outputs, skipping and divergence follow
`Horde.update`, except that a state that overflows is caught when its slice is materialised or
when one of its coefficients stops being finite, so up to W steps later.

Example:
    >>> import jax.numpy as jnp
    >>> from curio.core import horde
    >>> from curio.core.fast_horde import FastHorde
    >>> spec = horde.product_spec(signals=("current", "one"), policies=("rotate", "forward"),
    ...                           gammas=(0.0, 0.9), features={"x": (64, 4)})
    >>> fast = FastHorde(spec, window=4)
    >>> state = fast.init()
    >>> x = {"x": jnp.array([1, 9, 20, 33])}
    >>> pi = jnp.eye(5)[jnp.array([4, 0])]
    >>> state, info = fast.update(state, x=x, x_next=x, signals=jnp.array([-500.0, 1.0]),
    ...                           signals_next=jnp.array([-480.0, 1.0]), pi=pi,
    ...                           action=jnp.array(0), mu=jnp.array(1.0))
    >>> fast.num_gvfs, info.delta.shape
    (8, (8,))
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import NamedTuple

import jax
import jax.numpy as jnp

from curio.core import engine, gtd, progress, surprise
from curio.core.horde import (
    GroupParams,
    GroupState,
    Horde,
    HordeInfo,
    HordeSpec,
    HordeState,
)

__all__ = ["FastGroupState", "FastHorde", "FastHordeState", "default_window"]


class FastGroupState(NamedTuple):
    """The learners of one feature group in deferred form (G slices of B GVFs, S = 2W slots).

    Shapes: n features; G = W slices (flush groups) of B GVFs each, padded; S = 2·G ring slots.
    Every per-GVF array has the GVF axes [G, B] (last, except in v0).

    Attributes:
      v0: w₀, e₀, h₀ and d₀, the vectors at the start of each GVF's window, stacked in that
        order, feature-major: [n, G, 4, B]. The sums at the active features read m
        contiguous rows (only w₀ and e₀ for xₜ₊₁), and a slice's four vectors are n
        contiguous chunks of 4·B numbers, rewritten in place by one update.
      c: the coefficients of e₀ in w, e, h and ⟨δe⟩, [4, G, B]; dd: of d₀ in ⟨δe⟩, [G, B].
      C: the coefficients of the ring's slots in w, e, h and ⟨δe⟩, four arrays [S, G, B] in
        that order (not one: the update of each then reads only its own element and the new
        trace's, so XLA writes all four in place without first copying them).
      ring: the ring's binary feature vectors, counts (a repeated index counts twice), [S, n].
      eh: eₜ₋₁ᵀhₜ; ee: ‖eₜ₋₁‖²; dexe: ⟨δe⟩ₜᵀeₜ₋₁; mspbe: ⟨δe⟩ₜᵀhₜ; each [G, B].
      surprise: SurpriseState, each [G, B]; weight: RUPEE's bias-correction weight, [G, B].
      diverged: bool [G, B], sticky; params: GroupParams, each [G, B].
      t: steps taken, int32 []: step t materialises slice t mod G and writes slots 2(t mod G)
        and 2(t mod G) + 1.
      next_sums: Σ of v0's rows at the last step's xₜ₊₁, all four vectors, [4, G, B], as v0
        stands now (its restarted slice summed from its new vectors): the next step's sums at
        xₜ in a stream. next_idx: that xₜ₊₁, int32 [m]. `init` makes them −1 and zero (the
        sums of v0's zero rows at any index, so a first step reads them right whatever its
        indices); without `carry` neither is written or read.
    """

    v0: jax.Array
    c: jax.Array
    dd: jax.Array
    C: tuple[jax.Array, jax.Array, jax.Array, jax.Array]
    ring: jax.Array
    eh: jax.Array
    ee: jax.Array
    dexe: jax.Array
    mspbe: jax.Array
    surprise: surprise.SurpriseState
    weight: jax.Array
    diverged: jax.Array
    params: GroupParams
    t: jax.Array
    next_sums: jax.Array
    next_idx: jax.Array


class FastHordeState(NamedTuple):
    """All learners of a FastHorde: one FastGroupState per feature group."""

    groups: tuple[FastGroupState, ...]


@dataclasses.dataclass(frozen=True)
class _Layout:
    slices: int  # G, the window W in steps
    per_slice: int  # B
    size: int  # M_g, real GVFs of the group


class FastHorde:
    """A horde with the same questions, inputs and outputs as `Horde`, for thousands of GVFs.

    Args:
      spec: HordeSpec, validated as `Horde` validates it.
      window: W, the steps a rank-one update waits before it is applied to the vectors (each
        step applies those of 1/W of the GVFs). Larger windows move fewer bytes per step in the
        vectors and more in the coefficients. None: `default_window` of each group's features and
        size (64 above 2,048 features; up to that 32, or 48 from 2,000 GVFs on; the best measured
        in BENCHMARKS.md). A group with fewer than W GVFs uses a window of its size.
      shards: the GVFs of each slice are padded to a multiple of this, so the learner axis can
        be split evenly over that many devices (see `shard`).
      carry: keep each step's sums of v₀ at xₜ₊₁ for the next step, which in a stream (its xₜ
        the last step's xₜ₊₁, as on a robot or a replayed log) then reads the active rows of
        four vectors instead of six. Steps that do not follow each other are checked for and
        summed as without it. The outputs are the same either way, to the rounding in which
        XLA may compute two programs' reductions apart. False: sum afresh every step.

    The object is hashable and holds no arrays: `jax.jit(fast.update)` compiles once per horde.
    """

    def __init__(
        self, spec: HordeSpec, *, window: int | None = None, shards: int = 1, carry: bool = True
    ):
        if not isinstance(carry, bool):
            raise ValueError(f"carry: expected True or False, got {carry!r}")
        if window is not None and (not isinstance(window, int) or window < 1):
            raise ValueError(f"window: expected None or an int >= 1 (steps), got {window!r}")
        if not isinstance(shards, int) or shards < 1:
            raise ValueError(f"shards: expected an int >= 1 (devices), got {shards!r}")
        self.horde = Horde(spec)  # validation, grouping, output order and input checks
        self.spec = spec
        self.window = window
        self.shards = shards
        self.carry = carry
        layouts = []
        for g in self.horde.groups:
            size = len(g.questions)
            w = window if window is not None else default_window(g.num_features, size)
            slices = min(w, size)
            per_slice = shards * math.ceil(size / (slices * shards))
            layouts.append(_Layout(slices, per_slice, size))
        self._layouts = tuple(layouts)

    @property
    def groups(self):
        return self.horde.groups

    @property
    def num_gvfs(self) -> int:
        return self.horde.num_gvfs

    @property
    def names(self) -> tuple[str, ...]:
        return self.horde.names

    def bytes_per_gvf(self, dtype=jnp.float32) -> float:
        """State bytes per GVF: four n-vectors plus 4·2W coefficients and the scalars, padded."""
        item = jnp.dtype(dtype).itemsize
        total = 0
        for g, lay in zip(self.groups, self._layouts, strict=True):
            slots = 2 * lay.slices
            per = (4 * g.num_features + 4 * slots + 24) * item
            total += per * lay.slices * lay.per_slice + slots * g.num_features * item
        return total / self.num_gvfs

    def init(self, dtype=jnp.float32) -> FastHordeState:
        """Zero weights, traces and statistics, laid out for the fast path.

        Args:
          dtype: floating dtype (float64 needs `jax_enable_x64`).

        Returns:
          FastHordeState.
        """
        dense = self.horde.init(dtype)
        groups = []
        for g, lay, gs in zip(self.groups, self._layouts, dense.groups, strict=True):
            G, B, n = lay.slices, lay.per_slice, g.num_features
            pad = G * B - lay.size
            padding = GroupParams(
                cumulant=jnp.zeros(pad, jnp.int32),
                terminal=jnp.full(pad, -1, jnp.int32),
                policy=jnp.zeros(pad, jnp.int32),
                gamma=jnp.zeros(pad, dtype),
                alpha=jnp.zeros(pad, dtype),
                beta=jnp.zeros(pad, dtype),
                lam=jnp.zeros(pad, dtype),
            )
            params = jax.tree.map(
                lambda a, b, G=G, B=B: jnp.concatenate([a, b]).reshape(G, B), gs.params, padding
            )

            def zeros(*shape):  # a new buffer each, so the state can be donated
                return jnp.zeros(shape, dtype)

            def ones(*shape):
                return jnp.ones(shape, dtype)

            S = 2 * G
            groups.append(
                FastGroupState(
                    v0=zeros(n, G, 4, B),
                    c=zeros(4, G, B).at[_E].set(1.0),
                    dd=ones(G, B),
                    C=tuple(zeros(S, G, B) for _ in range(4)),
                    ring=zeros(S, n),
                    eh=zeros(G, B),
                    ee=zeros(G, B),
                    dexe=zeros(G, B),
                    mspbe=zeros(G, B),
                    surprise=surprise.init((G, B), dtype),
                    weight=zeros(G, B),
                    diverged=jnp.zeros((G, B), bool),
                    params=params,
                    t=jnp.zeros((), jnp.int32),
                    next_sums=zeros(4, G, B),
                    next_idx=jnp.full((g.num_active,), -1, jnp.int32),
                )
            )
        return FastHordeState(groups=tuple(groups))

    def update(
        self, state: FastHordeState, *, x, x_next, signals, signals_next, pi, action, mu
    ) -> tuple[FastHordeState, HordeInfo]:
        """Advance every GVF by one GTD(λ) step; arguments and outputs as `Horde.update`.

        Args:
          state: FastHordeState from `init` or a previous update.
          x, x_next: feature group name -> int32 [m_g] active indices at t and t+1.
          signals, signals_next: float [S], the signals at t and t+1.
          pi: [P, A], each target policy's π(·|xₜ); action: int []; mu: μ(Aₜ|xₜ) in (0, 1].

        Returns:
          (new state, HordeInfo) with the same meaning, order and shapes as `Horde.update`.
        """
        if len(state.groups) != len(self.groups):
            raise ValueError(
                f"state: has {len(state.groups)} groups, this horde has {len(self.groups)}"
            )
        self.horde.check(state, x, x_next, signals, signals_next, pi, action, mu)
        spec = self.spec
        outputs, groups = [], []
        for g, lay, gs in zip(self.groups, self._layouts, state.groups, strict=True):
            dtype = gs.v0.dtype
            restarted, g_new, v_new = _restart(gs)
            idx_next = jnp.asarray(x_next[g.name], jnp.int32)
            new, out = _step(
                restarted,
                old=gs,
                idx=jnp.asarray(x[g.name], jnp.int32),
                idx_next=idx_next,
                signals=jnp.asarray(signals, dtype),
                signals_next=jnp.asarray(signals_next, dtype),
                pi_a=jnp.asarray(pi, dtype)[:, jnp.asarray(action, jnp.int32)],
                mu=jnp.asarray(mu, dtype),
                spec=spec,
                carry=self.carry,
            )
            if self.carry:  # the restarted slice's sums at xₜ₊₁ from its new vectors
                fixed = _slice_sums(gs.v0, v_new, idx_next)
                new = new._replace(next_sums=_set(new.next_sums, fixed, g_new, 1))
            # the only write to the big array, after every read of it: the barrier keeps XLA
            # from fusing those reads past the write, which would make it copy the array
            v0, v_new, new, out = jax.lax.optimization_barrier((gs.v0, v_new, new, out))
            groups.append(new._replace(v0=_write(v0, v_new, g_new)))
            outputs.append(tuple(v.reshape(-1)[: lay.size] for v in out))
        return FastHordeState(groups=tuple(groups)), self.horde.info(outputs)

    def to_horde_state(self, state: FastHordeState) -> HordeState:
        """The same learners as a plain `HordeState`: every deferred update applied.

        Useful to inspect weights, to checkpoint in the plain layout or to go on with `Horde`.
        Costs a pass over all vectors, like W steps' worth of materialisation at once.
        """
        groups = []
        for lay, fs in zip(self._layouts, state.groups, strict=True):
            w, e, h, d = jnp.moveaxis(_materialize_all(fs), 1, 0)

            def rows(a, lay=lay):  # [n, G, B] -> [M, n], or [G, B] -> [M]
                if a.ndim == 3:
                    a = jnp.moveaxis(a, 0, -1)
                return a.reshape((-1, *a.shape[2:]))[: lay.size]

            groups.append(
                GroupState(
                    learner=gtd.GTDState(w=rows(w), h=rows(h), e=rows(e)),
                    surprise=jax.tree.map(rows, fs.surprise),
                    progress=progress.ProgressState(dex=rows(d), weight=rows(fs.weight)),
                    diverged=rows(fs.diverged),
                    params=jax.tree.map(rows, fs.params),
                )
            )
        return HordeState(groups=tuple(groups))

    def reset(self, state: FastHordeState, which) -> FastHordeState:
        """Zero the weights, traces and statistics of the GVFs where `which` is True.

        Args:
          state: FastHordeState.
          which: bool [M], in question order; for example `info.diverged`.

        Returns:
          The state with those GVFs as `init` made them and the others untouched.
        """
        from curio.core._checks import check_shape

        check_shape("which", which, (self.num_gvfs,), "one flag per GVF")
        which = jnp.asarray(which, bool)
        groups = []
        for g, lay, fs in zip(self.groups, self._layouts, state.groups, strict=True):
            mask = which[jnp.asarray(g.questions)]
            mask = jnp.concatenate([mask, jnp.zeros(lay.slices * lay.per_slice - lay.size, bool)])
            mask = mask.reshape(lay.slices, lay.per_slice)

            def clear(leaf, value=0.0, mask=mask):  # the GVF axes [G, B] are the last two
                shaped = mask.reshape((1,) * (leaf.ndim - 2) + mask.shape)
                return jnp.where(shaped, jnp.asarray(value, leaf.dtype), leaf)

            v0_mask = mask[None, :, None, :]  # v0 is [n, G, 4, B]

            c_init = jnp.zeros_like(fs.c).at[_E].set(1.0)
            fs = fs._replace(
                v0=jnp.where(v0_mask, jnp.zeros((), fs.v0.dtype), fs.v0),
                c=jnp.where(mask[None], c_init, fs.c),
                dd=clear(fs.dd, 1.0),
                C=tuple(clear(a) for a in fs.C),
                eh=clear(fs.eh),
                ee=clear(fs.ee),
                dexe=clear(fs.dexe),
                mspbe=clear(fs.mspbe),
                surprise=jax.tree.map(clear, fs.surprise),
                weight=clear(fs.weight),
                diverged=clear(fs.diverged, False),
                next_sums=clear(fs.next_sums),
            )
            groups.append(fs)
        return FastHordeState(groups=tuple(groups))

    def shardings(self, mesh, axis: str = "gvf", dtype=jnp.float32):
        """The `NamedSharding` of every array of this horde's state on `mesh`.

        Every per-GVF array is split along its GVF axis (the last one: the GVFs of a slice);
        the ring of shared features, the last step's indices and the step counter are
        replicated. With it a state too
        big for one device is made where it lives:

            state = jax.jit(fast.init, out_shardings=fast.shardings(mesh))()

        Args:
          mesh: a `jax.sharding.Mesh`; the size of `axis` must divide the GVFs of every slice,
            which `shards=` of the constructor arranges.
          axis: the mesh axis name to split GVFs over.
          dtype: the state's dtype (as `init`).

        Returns:
          A FastHordeState-shaped pytree of NamedSharding.
        """
        from jax.sharding import NamedSharding
        from jax.sharding import PartitionSpec as P

        size = mesh.shape[axis]
        for lay in self._layouts:
            if lay.per_slice % size:
                raise ValueError(
                    f"mesh axis {axis!r} has {size} devices; build the FastHorde with "
                    f"shards={size} (or a multiple) so each slice's {lay.per_slice} GVFs split "
                    "evenly"
                )
        shapes = jax.eval_shape(lambda: self.init(dtype))
        replicated = NamedSharding(mesh, P())

        def split(leaf):  # every per-GVF array, v0 included, ends in the axis B
            return NamedSharding(mesh, P(*([None] * (leaf.ndim - 1)), axis))

        groups = []
        for fs in shapes.groups:
            shared = dict.fromkeys(("ring", "t", "next_idx"))
            placed = jax.tree.map(split, fs._replace(**shared))
            groups.append(placed._replace(**dict.fromkeys(shared, replicated)))
        return FastHordeState(groups=tuple(groups))

    def shard(self, state: FastHordeState, mesh, axis: str = "gvf") -> FastHordeState:
        """Place `state` on `mesh`, its GVF axis split over the mesh axis `axis`.

        `jax.jit(fast.update)` then runs each device's GVFs where they live: the only traffic
        between devices is the [P] reduction of `policy_z` and the gathering of the [M]
        outputs. See `shardings` for a state made sharded from the start.

        Args:
          state: FastHordeState (for example from `init`).
          mesh: a `jax.sharding.Mesh`.
          axis: the mesh axis name to split GVFs over.

        Returns:
          The state with `NamedSharding`s.
        """
        dtype = state.groups[0].v0.dtype
        return jax.device_put(state, self.shardings(mesh, axis, dtype))


def default_window(num_features: int, num_gvfs: int | None = None) -> int:
    """The window W used when none is given: 64 above 2,048 features; up to 2,048 features, 32
    for a group of fewer than 2,000 GVFs and 48 for larger ones (32 when `num_gvfs` is None).

    A larger window moves fewer bytes per step in the slice it materialises and more in the
    coefficients. Measured on this project's 2-core CPU boxes (BENCHMARKS.md), each pair timed
    step by step in one process: at 1,600 features, W = 48 against 32 is +0.14 ms at 1,000 GVFs,
    −0.11 ms at 3,000, −0.3 ms at 10,000 and −5 ms (of 65) at 100,000; W = 64 is slower than
    48 at 10,000 and 100,000. At 6,065 features and 6,000 GVFs, 64 beats 48 and 96 (32 took
    twice as long).
    """
    if num_features > 2048:
        return 64
    return 48 if num_gvfs is not None and num_gvfs >= 2000 else 32


def _dyn(a, g, axis):
    return jax.lax.dynamic_index_in_dim(a, g, axis, keepdims=False)


def _set(a, value, g, axis):
    return jax.lax.dynamic_update_index_in_dim(a, value, g, axis)


# the order of the four vectors in v0, c and C: w and e first, the two read at xₜ₊₁
_W, _E, _H, _D = 0, 1, 2, 3


def _apply(v0, c, dd, pending):
    """w, h, e and ⟨δe⟩ from the window's start, [n, 4, ...], its coefficients c [4, ...] and
    dd [...], and the ring's terms Σⱼ Cⱼ·uⱼ, [n, 4, ...]."""
    e0 = v0[:, _E]
    c = c[None]
    vectors = {
        _W: v0[:, _W] + c[:, _W] * e0 + pending[:, _W],
        _E: c[:, _E] * e0 + pending[:, _E],
        _H: v0[:, _H] + c[:, _H] * e0 + pending[:, _H],
        _D: dd[None] * v0[:, _D] + c[:, _D] * e0 + pending[:, _D],
    }
    return jnp.stack([vectors[k] for k in range(4)], axis=1)


def _materialize_all(fs: FastGroupState):
    """Every slice's w, h, e and ⟨δe⟩ with its deferred updates applied, [n, 4, G, B]."""
    pending = jnp.einsum("sn,skgb->nkgb", fs.ring, jnp.stack(fs.C, axis=1))
    return _apply(jnp.moveaxis(fs.v0, 2, 1), fs.c, fs.dd, pending)


def _write(v0, vectors: dict, g):
    """v0 with slice g's vectors replaced, one in-place update per vector."""
    zero = jnp.zeros((), jnp.int32)
    for k, v in vectors.items():
        v0 = jax.lax.dynamic_update_slice(v0, v[:, None, None, :], (zero, g, jnp.int32(k), zero))
    return v0


# rows of at most this many numbers are summed with a gather, longer ones with a loop
_SMALL_ROW = int(os.environ.get("CURIO_FAST_HORDE_SMALL_ROW", 8192))
# and the loop sums this many rows a trip
_ROWS_PER_TRIP = int(os.environ.get("CURIO_FAST_HORDE_ROWS_PER_TRIP", 8))


def _loop_sums(read, m: int, sums):
    """sums + Σᵢ read(i) over i < m, a tuple of arrays each: a loop of k = 8 rows a trip.

    The k rows are summed first, then added to the sums: one pass over the sums a trip, where
    a row a trip (or the loop unrolled, which chains the additions) reads and writes them once
    a row. The last trip's rows past m count 0. Each element is summed in the same order
    whatever `read` returns beside it, so the same rows give the same sums to the bit.
    """
    k = max(1, min(_ROWS_PER_TRIP, m))
    trips = -(-m // k)

    def body(trip, sums):
        acc = None
        for j in range(k):
            i = trip * k + j
            rows = read(jnp.minimum(i, m - 1))
            if (trips * k > m) and j >= m - (trips - 1) * k:
                keep = i < m
                rows = tuple(jnp.where(keep, r, 0) for r in rows)
            acc = rows if acc is None else tuple(a + r for a, r in zip(acc, rows, strict=True))
        return tuple(s + a for s, a in zip(sums, acc, strict=True))

    return jax.lax.fori_loop(0, trips, body, sums)


def _long_rows(v0) -> bool:
    """Whether v0's rows are summed by `_loop_sums` (long) or by a gather (short)."""
    _, G, _, B = v0.shape
    return G * 4 * B > _SMALL_ROW


def _row_sums(v0, parts):
    """Σ over each part's active indices of v0's rows: `parts` is a sequence of (idx [m],
    the number of leading vectors read: 2 for w₀ and e₀, 4 for all four); one [k, G, B]
    array a part.

    Long rows: a loop of m contiguous row additions (`_loop_sums`), every part in the same
    loop; XLA's CPU gather of the same rows followed by a sum is some 50 times slower at 10⁴
    GVFs. Short rows: that gather, which beats a loop's per-row overhead. Indices are clamped
    into [0, n).
    """
    _, G, _, B = v0.shape
    if not _long_rows(v0):
        return tuple(jnp.moveaxis(jnp.sum(v0[idx, :, :k], 0), 1, 0) for idx, k in parts)

    def row(i, k):  # the first k vectors of row i, [G, k, B]
        if k == 4:
            return jax.lax.dynamic_index_in_dim(v0, i, 0, keepdims=False)
        zero = jnp.zeros((), i.dtype)
        return jax.lax.dynamic_slice(v0, (i, zero, zero, zero), (1, G, k, B))[0]

    def read(i):
        return tuple(row(idx[i], k) for idx, k in parts)

    sums = tuple(jnp.zeros((G, k, B), v0.dtype) for _, k in parts)
    sums = _loop_sums(read, parts[0][0].shape[0], sums)
    return tuple(jnp.moveaxis(a, 1, 0) for a in sums)


def _slice_sums(v0, vectors: dict, idx):
    """Σ over idx of the rows of one slice's vectors (each [n, B]), [4, B]: the sums
    `_row_sums` would give for that slice, to the bit, once they are written into v0."""
    if not _long_rows(v0):
        return jnp.stack([jnp.sum(vectors[k][idx], 0) for k in range(4)])

    def read(i):
        return tuple(jax.lax.dynamic_index_in_dim(vectors[k], idx[i], 0, False) for k in range(4))

    B = vectors[0].shape[1]
    sums = tuple(jnp.zeros((B,), v0.dtype) for _ in range(4))
    return jnp.stack(_loop_sums(read, idx.shape[0], sums))


def _stream_sums(fs: FastGroupState, idx, idx_next, *, carry: bool):
    """v0's row sums at xₜ ([4, G, B]) and xₜ₊₁ (only w₀ and e₀, [2, G, B], unless `carry`).

    With `carry`, all four vectors are summed at xₜ₊₁, to be kept for the next step; in a
    stream (xₜ is the last step's xₜ₊₁) the sums at xₜ are the last step's sums at xₜ₊₁
    (`fs.next_sums`, its restarted slice summed anew), so the step reads m rows of four
    vectors where it would read m rows of six. The first step, and transitions that do not
    follow each other, sum at xₜ as well.
    """
    if not carry:
        return _row_sums(fs.v0, ((idx, 4), (idx_next, 2)))
    (xn,) = _row_sums(fs.v0, ((idx_next, 4),))
    follows = jnp.all(idx == fs.next_idx)
    x = jax.lax.cond(
        follows, lambda v0, s: s, lambda v0, s: _row_sums(v0, ((idx, 4),))[0], fs.v0, fs.next_sums
    )
    return x, xn


def _restart(fs: FastGroupState):
    """Apply slice g = t mod G's window to its vectors and start it afresh.

    The slice's window covers the steps t−G … t−1, whose features fill the whole ring; after
    this its coefficients are zero (`_step` zeros its ring coefficients C as it updates them),
    so the ring slots of step t−G can be overwritten. Its scalars are recomputed exactly from
    the vectors (the recursions of `_step` carry them between restarts).

    Returns:
      (the state with slice g's coefficients c, dd reset and its exact scalars, but v0 and C
      as they were;
      g; slice g's new vectors, each [n, B], by their index in v0, for `_write` to put into v0
      once every read of v0 in the step is done, so that XLA updates it in place).
    """
    G = fs.v0.shape[1]
    g = fs.t % G
    c = _dyn(fs.c, g, 1)  # [4, B]
    dd = _dyn(fs.dd, g, 0)
    S, B = fs.C[0].shape[0], fs.C[0].shape[2]
    C_g = jnp.stack([_dyn(a, g, 1) for a in fs.C], axis=1)  # [S, 4, B]
    pending = (fs.ring.T @ C_g.reshape(S, 4 * B)).reshape(-1, 4, B)  # [n, 4, B]

    def materialize(k):
        """Slice k's vectors, each [n, B], k a Python int. XLA's CPU loops read a slice of v0
        at a traced offset several times slower than at a static one (BENCHMARKS.md), so the
        step runs one of G such programs, picked by `lax.switch` (at G = 32 and 64 that makes
        the step's compile about 3 times longer)."""

        def slice_k(v0, pending, c, dd):
            v0 = v0[:, k]  # [n, 4, B]
            e0 = v0[:, _E]
            # each vector on its own (XLA's CPU fusion of them stacked is several times slower)
            w = v0[:, _W] + c[None, _W] * e0 + pending[:, _W]
            e = c[None, _E] * e0 + pending[:, _E]
            h = v0[:, _H] + c[None, _H] * e0 + pending[:, _H]
            d = dd[None] * v0[:, _D] + c[None, _D] * e0 + pending[:, _D]
            return w, e, h, d

        return slice_k

    w, e, h, d = jax.lax.switch(g, [materialize(k) for k in range(G)], fs.v0, pending, c, dd)
    # the exact scalars, from the vectors (the recursions in `_step` carry them between
    # flushes); outside the switch, where they read the vectors it wrote, measured faster
    scalars = jnp.stack(
        [
            jnp.sum(e * h, axis=0),
            jnp.sum(e * e, axis=0),
            jnp.sum(d * e, axis=0),
            jnp.sum(d * h, axis=0),
        ]
    )
    finite = jnp.isfinite(jnp.sum(w, axis=0) + jnp.sum(scalars, axis=0))
    v = {_W: w, _E: e, _H: h, _D: d}
    div = _dyn(fs.diverged, g, 0)
    old = jnp.stack([_dyn(a, g, 0) for a in (fs.eh, fs.ee, fs.dexe, fs.mspbe)])
    eh, ee, dexe, mspbe = jnp.where(div[None], old, scalars)  # a diverged learner keeps its own
    c_new = jnp.zeros_like(c).at[_E].set(1.0)
    restarted = fs._replace(
        c=_set(fs.c, c_new, g, 1),
        dd=_set(fs.dd, jnp.ones_like(c[0]), g, 0),
        eh=_set(fs.eh, eh, g, 0),
        ee=_set(fs.ee, ee, g, 0),
        dexe=_set(fs.dexe, dexe, g, 0),
        mspbe=_set(fs.mspbe, mspbe, g, 0),
        diverged=_set(fs.diverged, div | ~finite, g, 0),
    )
    return restarted, g, v


def _step(
    fs: FastGroupState,
    *,
    old: FastGroupState,
    idx,
    idx_next,
    signals,
    signals_next,
    pi_a,
    mu,
    spec: HordeSpec,
    carry: bool,
):
    """One GTD(λ) step of every GVF of the group, on the deferred representation.

    The dot products come from `old`, the representation before this step's restart (it holds
    the same vectors); the coefficients are then updated from `fs`, the restarted one.

    With xₜ, xₜ₊₁ the shared features, eₜ = dₑ·eₜ₋₁ + ρₑ·xₜ (dₑ = ργλ and ρₑ = ρ while
    learning), hₜ₊₁ = hₜ + a_h·eₜ + b_h·xₜ and ⟨δe⟩ₜ₊₁ = (1 − r)·⟨δe⟩ₜ + rδ·eₜ, the scalars
    follow from dot products with xₜ (gathers plus ring overlaps):

        ‖eₜ‖²        = dₑ²‖eₜ₋₁‖² + 2dₑρₑ·eₜ₋₁ᵀxₜ + ρₑ²‖xₜ‖²
        eₜᵀhₜ        = dₑ·eₜ₋₁ᵀhₜ + ρₑ·xₜᵀhₜ
        eₜᵀhₜ₊₁      = eₜᵀhₜ + a_h‖eₜ‖² + b_h·eₜᵀxₜ
        ⟨δe⟩ₜᵀeₜ     = dₑ·⟨δe⟩ₜᵀeₜ₋₁ + ρₑ·⟨δe⟩ₜᵀxₜ
        ⟨δe⟩ₜ₊₁ᵀeₜ   = (1 − r)·⟨δe⟩ₜᵀeₜ + rδ‖eₜ‖²
        ⟨δe⟩ₜ₊₁ᵀhₜ₊₁ = (1 − r)(⟨δe⟩ₜᵀhₜ + a_h·⟨δe⟩ₜᵀeₜ + b_h·⟨δe⟩ₜᵀxₜ) + rδ·eₜᵀhₜ₊₁
    """
    p = fs.params
    n, G = fs.v0.shape[0], fs.v0.shape[1]
    dtype = fs.v0.dtype
    slot = 2 * (fs.t % G)

    def counts(i):
        return jnp.zeros((n,), dtype).at[i].add(1, mode="clip")

    count_x, count_xn = counts(idx), counts(idx_next)
    xx = jnp.sum(count_x[idx])  # ‖xₜ‖² (a repeated index counts twice)
    x_xn = jnp.sum(count_x[idx_next])  # xₜᵀxₜ₊₁
    xnxn = jnp.sum(count_xn[idx_next])

    # the dot products with xₜ and xₜ₊₁ of every GVF's w, h, e and ⟨δe⟩ as they stand: gathers of
    # m rows of v₀ ([4, G, B]) plus the ring's overlaps uⱼᵀx times the coefficients
    o_x = jnp.sum(old.ring[:, idx], axis=1)  # [S]
    o_xn = jnp.sum(old.ring[:, idx_next], axis=1)
    v0x, v0xn = _stream_sums(old, idx, idx_next, carry=carry)
    # one pass over the coefficients for both overlaps and their sum over the slots (whether
    # they are finite), where three passes and a copy of half of them took a third of a step
    # at 10⁵ GVFs (BENCHMARKS.md)
    overlaps = jnp.stack([o_x, o_xn, jnp.ones_like(o_x)])
    ring = jnp.stack([jnp.einsum("os,sgb->ogb", overlaps, a) for a in old.C], axis=1)
    ring_x, ring_xn, slot_sums = ring[0], ring[1], ring[2]
    cw, ce, ch, cd = old.c
    e0x, e0xn = v0x[_E], v0xn[_E]
    wx = v0x[_W] + cw * e0x + ring_x[_W]
    wxn = v0xn[_W] + cw * e0xn + ring_xn[_W]
    hx = v0x[_H] + ch * e0x + ring_x[_H]
    ex = ce * e0x + ring_x[_E]  # eₜ₋₁ᵀxₜ
    exn = ce * e0xn + ring_xn[_E]  # eₜ₋₁ᵀxₜ₊₁
    dx = old.dd * v0x[_D] + cd * e0x + ring_x[_D]  # ⟨δe⟩ₜᵀxₜ

    # from here on, the restarted coefficients: slice g's window starts with this step
    ring = _set(_set(fs.ring, count_x, slot, 0), count_xn, slot + 1, 0)
    cw, ce, ch, cd = fs.c

    rho = pi_a[p.policy] / mu
    gamma = engine.terminated_gamma(p, signals)
    gamma_next = engine.terminated_gamma(p, signals_next)
    cumulant = signals_next[p.cumulant]
    lam = p.lam
    decay = rho * gamma * lam
    eh = decay * fs.eh + rho * hx  # eₜᵀhₜ
    delta = cumulant + gamma_next * wxn - wx

    # the restarted slice's coefficients are zero now; where they were not finite before its
    # restart, its materialised vectors are not finite either, and `_restart` flags it
    restarted = (jnp.arange(G) == fs.t % G)[:, None]
    c_sums = jnp.where(restarted, 0.0, jnp.sum(slot_sums, axis=0))
    coefficients = (jnp.sum(fs.c, axis=0) + fs.dd + fs.eh + fs.ee + fs.dexe + fs.mspbe) + c_sums
    diverged, skipped, learn = engine.step_flags(
        fs.diverged, jnp.isfinite(coefficients), delta, rho, eh
    )
    zero = jnp.zeros_like(delta)

    # the trace: eₜ = dₑ·eₜ₋₁ + ρₑ·xₜ (cut when skipped, frozen when diverged)
    d_e = jnp.where(learn, decay, jnp.where(skipped, zero, 1.0))
    r_e = jnp.where(learn, rho, zero)
    ce = d_e * ce
    ee = d_e * d_e * fs.ee + 2 * d_e * r_e * ex + r_e * r_e * xx
    ex_new = d_e * ex + r_e * xx  # eₜᵀxₜ
    exn_new = d_e * exn + r_e * x_xn  # eₜᵀxₜ₊₁
    eh = d_e * fs.eh + r_e * hx

    # w ← w + αδ·eₜ − αγₜ₊₁(1 − λ)(eₜᵀhₜ)·xₜ₊₁ ;  h ← h + βδ·eₜ − β(xₜᵀhₜ)·xₜ
    a_w = jnp.where(learn, p.alpha * delta, zero)
    b_w = jnp.where(learn, -p.alpha * gamma_next * (1 - lam) * eh, zero)
    a_h = jnp.where(learn, p.beta * delta, zero)
    b_h = jnp.where(learn, -p.beta * hx, zero)
    cw = cw + a_w * ce
    ch = ch + a_h * ce

    # RUPEE's ⟨δe⟩ ← (1 − r)⟨δe⟩ + rδ·eₜ with its bias-corrected rate (progress.update)
    weight, rate = engine.progress_rate(fs.weight, learn, decay=spec.progress_decay)
    delta_ok = jnp.where(learn, delta, zero)
    rd = rate * delta_ok
    dd = (1 - rate) * fs.dd
    cd = (1 - rate) * cd + rd * ce

    # the ring's coefficients, [S, G, B] each: slice g's start afresh (zero) with this step, in
    # the same pass over each of the four as the step's update; the slots' terms as selects,
    # so the pass is elementwise and XLA writes each array in place. The per-GVF factors go
    # in through a barrier: fused into the pass, XLA would compute each of them again for
    # every one of the S slots
    factors = jax.lax.optimization_barrier(jnp.stack([d_e, r_e, a_w, b_w, a_h, b_h, 1 - rate, rd]))
    f_de, f_re, f_aw, f_bw, f_ah, f_bh, f_keep, f_rd = (factors[i][None] for i in range(8))
    Cw, Ce, Ch, Cd = (jnp.where(restarted[None], 0.0, a) for a in fs.C)
    slots = jnp.arange(Ce.shape[0])[:, None, None]
    Ce = f_de * Ce + jnp.where(slots == slot, f_re, 0.0)
    Cw = Cw + f_aw * Ce + jnp.where(slots == slot + 1, f_bw, 0.0)
    Ch = Ch + f_ah * Ce + jnp.where(slots == slot, f_bh, 0.0)
    Cd = f_keep * Cd + f_rd * Ce

    # the scalars, carried to the next step
    eh_next = eh + a_h * ee + b_h * ex_new  # eₜᵀhₜ₊₁
    dexe_t = d_e * fs.dexe + r_e * dx  # ⟨δe⟩ₜᵀeₜ
    mspbe = (1 - rate) * (fs.mspbe + a_h * dexe_t + b_h * dx) + rd * eh_next
    dexe = (1 - rate) * dexe_t + rd * ee
    prediction = wxn + a_w * exn_new + b_w * xnxn  # wₜ₊₁ᵀxₜ₊₁

    surp, z = engine.surprise_step(fs.surprise, delta_ok, learn=learn, rho=rho, spec=spec)
    z, rupee, mspbe_out = engine.report(z, mspbe, diverged)

    new = fs._replace(
        c=jnp.stack([cw, ce, ch, cd]),
        dd=dd,
        C=(Cw, Ce, Ch, Cd),
        ring=ring,
        eh=eh_next,
        ee=ee,
        dexe=dexe,
        mspbe=mspbe,
        surprise=surp,
        weight=weight,
        diverged=diverged,
        t=fs.t + 1,
        **(dict(next_sums=v0xn, next_idx=idx_next) if carry else {}),
    )
    out = (delta, z, rupee, mspbe_out, prediction, rho, skipped, diverged, p.policy)
    return new, out
