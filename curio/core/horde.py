"""The horde: many GVF questions learned in parallel with GTD(λ) from one stream of experience.

A question names its cumulant (a signal), its termination (a constant γ, set to 0 while a named
signal is non-zero: "0 on bump, else 0.95"), its target policy, its feature group and its step
sizes. Questions that share a feature group are stacked into one batched learner state and advanced
together by one vectorised update on the group's active feature indices.

Example:
    >>> import jax.numpy as jnp
    >>> from curio.core import horde
    >>> spec = horde.HordeSpec(
    ...     signals=("current", "one", "bump"),
    ...     policies=("rotate", "forward"),
    ...     features={"trace": (16, 1), "pixels": (1600, 100)},
    ...     questions=(
    ...         horde.Question("rotation", cumulant="current", policy="rotate",
    ...                        features="trace", gamma=0.8),
    ...         horde.Question("forward", cumulant="one", policy="forward",
    ...                        features="pixels", gamma=0.95, terminal="bump"),
    ...     ),
    ... )
    >>> h = horde.Horde(spec)
    >>> state = h.init()
    >>> x = {"trace": jnp.array([3]), "pixels": jnp.arange(0, 1600, 16)}
    >>> pi = jnp.eye(5)[jnp.array([4, 0])]        # rotate ccw, forward: [P, A]
    >>> state, info = h.update(state, x=x, x_next=x, signals=jnp.array([-500.0, 1.0, 0.0]),
    ...                        signals_next=jnp.array([-480.0, 1.0, 0.0]), pi=pi,
    ...                        action=jnp.array(0), mu=jnp.array(1.0))
    >>> info.rho.tolist(), info.delta.tolist()
    ([0.0, 1.0], [-480.0, 1.0])
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from curio.core import engine, gtd, progress, surprise
from curio.core._checks import check_range, check_scalar, check_shape

__all__ = [
    "GroupParams",
    "GroupState",
    "Horde",
    "HordeInfo",
    "HordeSpec",
    "HordeState",
    "Question",
    "product_spec",
]


@dataclasses.dataclass(frozen=True)
class Question:
    """One GVF question.

    Attributes:
      name: unique name of the GVF.
      cumulant: name of the signal whose value at t+1 is the cumulant cₜ₊₁.
      policy: name of the target policy π.
      features: name of the feature group its features come from.
      gamma: the discount γ in [0, 1] while not terminated.
      terminal: optional name of a signal; while that signal is non-zero, γ(x) = 0.
      alpha: step size of w per unit of active-feature norm (divided by the group's active count).
      beta: step size of h per unit of active-feature norm (divided likewise).
      lam: trace decay λ in [0, 1].
    """

    name: str
    cumulant: str
    policy: str
    features: str
    gamma: float
    terminal: str | None = None
    alpha: float = 0.05
    beta: float = 0.0005
    lam: float = 0.9


@dataclasses.dataclass(frozen=True)
class HordeSpec:
    """What a horde learns: its signals, target policies, feature groups and questions.

    Attributes:
      signals: names of the entries of the signal vector passed to `Horde.update`.
      policies: names of the target policies, in the row order of `pi` passed to the update.
      features: feature group name -> (num_features, num_active); the group's features arrive as
        `num_active` indices of binary features (a repeated index counts twice).
      questions: the GVFs; outputs follow this order.
      surprise_decay: κ of `surprise.update` (0.01 in the paper).
      surprise_eps: ε of `surprise.update`.
      unsigned_surprise: report |Z| (White's UDE) instead of Z.
      surprise_on_policy: update a GVF's surprise statistics only on steps with ρ > 0, the
        steps on which its target policy could have acted; on the others its Z stays as it was.
        Off-policy, a TD error after an action the target never takes (ρ = 0) says nothing
        about the prediction it is learning, yet it moves δ̄ and var[δ].
      progress_decay: β₀ of `progress.update` (RUPEE's averaging rate).
    """

    signals: tuple[str, ...]
    policies: tuple[str, ...]
    features: Mapping[str, tuple[int, int]]
    questions: tuple[Question, ...]
    surprise_decay: float = 0.01
    surprise_eps: float = 1e-8
    unsigned_surprise: bool = False
    progress_decay: float = 0.001
    surprise_on_policy: bool = False


def product_spec(
    *,
    signals: Sequence[str],
    policies: Sequence[str],
    features: Mapping[str, tuple[int, int]],
    gammas: Sequence[float] = (),
    horizons: Sequence[float] = (),
    cumulants: Sequence[str] | None = None,
    feature_group: str | None = None,
    terminal: str | None = None,
    alpha: float = 0.05,
    beta: float = 0.0005,
    lam: float = 0.9,
    **options,
) -> HordeSpec:
    """Every cumulant × every target policy × every time scale, as nexting asks its questions.

    Three lines give thousands of GVFs:

        spec = product_spec(signals=sensor_names, policies=("forward", "rotate"),
                            horizons=(1, 2, 4, 8, 16, 32), features={"pixels": (1600, 100)})
        fast = FastHorde(spec)      # or Horde(spec)
        state = fast.init()

    A GVF is named "<cumulant>/<policy>/γ=<γ>" and asks: how much of the cumulant will arrive,
    discounted by γ, while following the policy? A horizon T (in steps) is the time scale
    γ = 1 − 1/T (T = 1 gives γ = 0: the next value).

    Args:
      signals: names of the signal vector's entries.
      policies: names of the target policies (rows of `pi`).
      features: feature groups, name -> (num_features, num_active).
      gammas: discounts in [0, 1].
      horizons: time scales in steps, each >= 1; joined to `gammas`.
      cumulants: the signals that are cumulants (default: all of them).
      feature_group: the group every question learns on (needed when `features` has several).
      terminal: optional signal that ends every question (γ = 0 while it is non-zero).
      alpha, beta, lam: GTD(λ) numbers of every question (α, β per unit of active-feature norm).
      **options: further HordeSpec fields (surprise_decay, progress_decay, ...).

    Returns:
      HordeSpec with len(cumulants) × len(policies) × (len(gammas) + len(horizons)) questions,
      cumulant-major.

    References:
      Modayil, White & Sutton, "Multi-timescale nexting in a reinforcement learning robot", 2014.
    """
    bad = [h for h in horizons if not h >= 1]
    if bad:
        raise ValueError(f"product_spec: horizons must be >= 1 step, got {bad}")
    scales = [float(g) for g in gammas] + [1.0 - 1.0 / float(h) for h in horizons]
    if not scales:
        raise ValueError("product_spec: give at least one of gammas or horizons")
    if len(set(scales)) != len(scales):
        raise ValueError(f"product_spec: time scales repeat: γ = {scales}")
    cumulants = tuple(signals) if cumulants is None else tuple(cumulants)
    if feature_group is None:
        if len(features) != 1:
            raise ValueError(
                f"product_spec: features has groups {list(features)}; name the one the "
                "questions learn on with feature_group="
            )
        feature_group = next(iter(features))
    questions = tuple(
        Question(
            f"{c}/{p}/γ={g:g}",
            cumulant=c,
            policy=p,
            features=feature_group,
            gamma=g,
            terminal=terminal,
            alpha=alpha,
            beta=beta,
            lam=lam,
        )
        for c in cumulants
        for p in policies
        for g in scales
    )
    return HordeSpec(
        signals=tuple(signals),
        policies=tuple(policies),
        features=dict(features),
        questions=questions,
        **options,
    )


class GroupParams(NamedTuple):
    """Per-GVF numbers of one feature group, each [M_g]; constant while learning."""

    cumulant: jax.Array  # int32, index into the signal vector
    terminal: jax.Array  # int32, index into the signal vector, -1 for none
    policy: jax.Array  # int32, index into the target policies
    gamma: jax.Array  # γ while not terminated
    alpha: jax.Array  # step size of w, already divided by the group's active count
    beta: jax.Array  # step size of h, already divided likewise
    lam: jax.Array  # λ


class GroupState(NamedTuple):
    """The learners of one feature group, stacked along a leading axis of size M_g.

    Attributes:
      learner: GTDState, each [M_g, n_g].
      surprise: SurpriseState, each [M_g].
      progress: ProgressState, dex [M_g, n_g], weight [M_g].
      diverged: bool [M_g], set once a learner's state stops being finite; sticky.
      params: GroupParams, each [M_g].
    """

    learner: gtd.GTDState
    surprise: surprise.SurpriseState
    progress: progress.ProgressState
    diverged: jax.Array
    params: GroupParams


class HordeState(NamedTuple):
    """All learners of a horde: one GroupState per feature group, in `Horde.groups` order."""

    groups: tuple[GroupState, ...]


class HordeInfo(NamedTuple):
    """What one horde step reports, per GVF in question order, and per target policy.

    Attributes:
      delta: TD error δₜ, [M].
      z: surprise Zₜ (or |Zₜ|), NaN for a diverged learner, [M].
      rupee: RUPEE, NaN for a diverged learner, [M].
      mspbe: the online MSPBE estimate, NaN for a diverged learner, [M].
      prediction: the new prediction wₜ₊₁ᵀxₜ₊₁, [M].
      rho: the importance-sampling ratio used, [M].
      skipped: bool, this step's δ, ρ or eₜᵀhₜ was not finite, so it was not learned from, [M].
      diverged: bool, the learner's state stopped being finite (sticky; see `update`), [M].
      policy_z: for each target policy the largest Z among its non-diverged GVFs (-inf when it
        has none), [P]: the score `behavior.switch` takes.
    """

    delta: jax.Array
    z: jax.Array
    rupee: jax.Array
    mspbe: jax.Array
    prediction: jax.Array
    rho: jax.Array
    skipped: jax.Array
    diverged: jax.Array
    policy_z: jax.Array


@dataclasses.dataclass(frozen=True)
class _Group:
    name: str
    num_features: int
    num_active: int
    questions: tuple[int, ...]  # indices into spec.questions


def _fail(message: str) -> None:
    raise ValueError(f"HordeSpec: {message}")


def _validate(spec: HordeSpec) -> None:
    for what, names in (("signals", spec.signals), ("policies", spec.policies)):
        if not names:
            _fail(f"{what} is empty; name at least one")
        if len(set(names)) != len(names):
            _fail(f"{what} has repeated names: {list(names)}")
    if not spec.features:
        _fail("features is empty; name at least one group as name -> (num_features, num_active)")
    for name, size in spec.features.items():
        if (
            not isinstance(size, tuple | list)
            or len(size) != 2
            or not all(isinstance(v, int) for v in size)
        ):
            _fail(f"features[{name!r}] must be (num_features, num_active) ints, got {size!r}")
        n, m = size
        if n < 1 or not 1 <= m:
            _fail(f"features[{name!r}] = {size!r}: need num_features >= 1 and num_active >= 1")
    if not spec.questions:
        _fail("questions is empty")
    names = [q.name for q in spec.questions]
    if len(set(names)) != len(names):
        _fail("question names must be unique")
    for i, q in enumerate(spec.questions):
        where = f"questions[{i}] ({q.name!r})"
        for field, value, allowed in (
            ("cumulant", q.cumulant, spec.signals),
            ("policy", q.policy, spec.policies),
            ("features", q.features, tuple(spec.features)),
        ):
            if value not in allowed:
                _fail(f"{where}.{field} = {value!r} is not one of {list(allowed)}")
        if q.terminal is not None and q.terminal not in spec.signals:
            _fail(f"{where}.terminal = {q.terminal!r} is not None or one of {list(spec.signals)}")
        for field in ("gamma", "lam"):
            value = getattr(q, field)
            if not 0 <= value <= 1:
                _fail(f"{where}.{field} must be in [0, 1], got {value}")
        for field in ("alpha", "beta"):
            value = getattr(q, field)
            if not 0 <= value < float("inf"):
                _fail(f"{where}.{field} must be finite and >= 0, got {value}")
    if not 0 < spec.surprise_decay <= 1:
        _fail(f"surprise_decay must be in (0, 1], got {spec.surprise_decay}")
    if not 0 < spec.progress_decay <= 1:
        _fail(f"progress_decay must be in (0, 1], got {spec.progress_decay}")
    if not spec.surprise_eps >= 0:
        _fail(f"surprise_eps must be >= 0, got {spec.surprise_eps}")


class Horde:
    """A validated horde: the static layout of a HordeSpec and its jittable update.

    The object is hashable and holds no arrays, so `jax.jit(horde.update)` compiles once per
    horde and a horde can be closed over inside `lax.scan`.

    Note:
      STYLE.md prefers module-level `init`/`update`; the horde is a class because its layout
      (which GVFs share a feature group, the order of the outputs) is static structure worked out
      once from the spec, while everything numeric lives in the HordeState arrays.

    Example:
      See the module docstring.
    """

    def __init__(self, spec: HordeSpec):
        _validate(spec)
        self.spec = spec
        groups = []
        for name, (n, m) in spec.features.items():
            members = tuple(i for i, q in enumerate(spec.questions) if q.features == name)
            if members:
                groups.append(_Group(name, n, m, members))
        self.groups: tuple[_Group, ...] = tuple(groups)
        order = np.concatenate([np.asarray(g.questions) for g in self.groups])
        # outputs are computed group by group; `out[..., inverse]` gathers them back into
        # question order (every engine that works in group order uses it)
        self.inverse = np.argsort(order).astype(np.int32)

    @property
    def num_gvfs(self) -> int:
        return len(self.spec.questions)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(q.name for q in self.spec.questions)

    def init(self, dtype=jnp.float32) -> HordeState:
        """Zero weights, traces and statistics for every GVF, with its numbers as arrays.

        Args:
          dtype: floating dtype of the learners (float64 needs `jax_enable_x64`).

        Returns:
          HordeState: one GroupState per feature group; each group's GroupParams hold its GVFs'
          γ, λ, signal indices and step sizes already divided by the group's active count.
        """
        spec = self.spec
        signal = {s: i for i, s in enumerate(spec.signals)}
        policy = {p: i for i, p in enumerate(spec.policies)}
        groups = []
        for g in self.groups:
            qs = [spec.questions[i] for i in g.questions]
            size = len(qs)

            def column(values, dtype_=dtype):
                return jnp.asarray(np.asarray(values), dtype_)

            params = GroupParams(
                cumulant=column([signal[q.cumulant] for q in qs], jnp.int32),
                terminal=column(
                    [-1 if q.terminal is None else signal[q.terminal] for q in qs], jnp.int32
                ),
                policy=column([policy[q.policy] for q in qs], jnp.int32),
                gamma=column([q.gamma for q in qs]),
                alpha=column([q.alpha / g.num_active for q in qs]),
                beta=column([q.beta / g.num_active for q in qs]),
                lam=column([q.lam for q in qs]),
            )

            def zeros(*shape):  # a new buffer each, so the state can be donated
                return jnp.zeros(shape, dtype)

            n = g.num_features
            groups.append(
                GroupState(
                    learner=gtd.GTDState(w=zeros(size, n), h=zeros(size, n), e=zeros(size, n)),
                    surprise=surprise.init((size,), dtype),
                    progress=progress.ProgressState(dex=zeros(size, n), weight=zeros(size)),
                    diverged=jnp.zeros((size,), bool),
                    params=params,
                )
            )
        return HordeState(groups=tuple(groups))

    def check(self, state, x, x_next, signals, signals_next, pi, action, mu) -> None:
        """Raise a ValueError naming the argument when a step's inputs do not fit this horde
        (shapes, index dtypes and ranges, ρ's parts); concrete values are range-checked, traced
        ones only by shape. Every engine over this layout checks its inputs with it."""
        if len(state.groups) != len(self.groups):
            raise ValueError(
                f"state: has {len(state.groups)} groups, this horde has {len(self.groups)}"
            )
        for name, feats in (("x", x), ("x_next", x_next)):
            if not isinstance(feats, Mapping):
                raise ValueError(f"{name}: expected a mapping of feature group name -> indices")
            for g in self.groups:
                if g.name not in feats:
                    raise ValueError(f"{name}: no indices for feature group {g.name!r}")
                where = f"{name}[{g.name!r}]"
                check_shape(where, feats[g.name], (g.num_active,), "active count")
                if not jnp.issubdtype(jnp.asarray(feats[g.name]).dtype, jnp.integer):
                    raise ValueError(f"{where}: expected integer feature indices")
                check_range(where, feats[g.name], 0, g.num_features, closed_high=False)
        num_signals = len(self.spec.signals)
        check_shape("signals", signals, (num_signals,), f"one value per signal {self.spec.signals}")
        check_shape("signals_next", signals_next, (num_signals,), "as signals")
        if jnp.ndim(pi) != 2 or jnp.shape(pi)[0] != len(self.spec.policies):
            raise ValueError(
                f"pi: expected shape ({len(self.spec.policies)}, num_actions), one row "
                f"π(·|xₜ) per target policy {self.spec.policies}, got {jnp.shape(pi)}"
            )
        check_scalar("action", action)
        check_range("action", action, 0, jnp.shape(pi)[1], closed_high=False)
        check_scalar("mu", mu)
        check_range("mu", mu, 0.0, 1.0, closed_low=False)
        check_range("pi", pi, 0.0, 1.0)

    def update(
        self, state: HordeState, *, x, x_next, signals, signals_next, pi, action, mu
    ) -> tuple[HordeState, HordeInfo]:
        """Advance every GVF by one GTD(λ) step on the transition (xₜ, Aₜ, xₜ₊₁).

        For GVF i on feature group g, with binary features given as active indices:

            ρᵢ = πᵢ(Aₜ|xₜ) / μ(Aₜ|xₜ)
            γᵢ(x) = 0 if its terminal signal is non-zero at x, else γᵢ
            cᵢ = signals_next[cumulant of i]
            (wᵢ, hᵢ, eᵢ), δᵢ = gtd.update with αᵢ = α/m_g, βᵢ = β/m_g   (m_g active features)
            Zᵢ = surprise.update(δᵢ),  RUPEEᵢ, MSPBEᵢ = progress.update(δᵢ, eᵢ, hᵢ)
            policy_z[p] = max over non-diverged i with πᵢ = p of Zᵢ

        Args:
          state: HordeState from `init` or a previous update.
          x: feature group name -> int32 [m_g] active indices at t.
          x_next: the same at t+1.
          signals: float [S], the signals at t (decide γₜ).
          signals_next: float [S], the signals at t+1 (the cumulant and γₜ₊₁).
          pi: [P, A], each target policy's action distribution π(·|xₜ).
          action: int [], the action Aₜ the behaviour took.
          mu: [], μ(Aₜ|xₜ) as reported by the behaviour that took it, in (0, 1].

        Returns:
          (new state, HordeInfo).

        Note:
          Equal to `gtd.update` on the dense features to floating-point rounding: the tests hold
          it to 1e-5 relative to the size of the weights in float32 and 1e-10 in float64. The
          scalars of the step come from gathers at the active indices (wᵀx is a sum of m
          weights) and eₜᵀhₜ = ργλ·eₜ₋₁ᵀhₜ + ρ·xₜᵀhₜ, so each vector is rewritten in one pass.

          Bad steps and divergence are told apart:
          - a step whose δ, ρ or eₜᵀhₜ is not finite while the learner's state is (a NaN or
            infinite sensor reading, a μ of 0) is `skipped`: w, h, ⟨δe⟩ and the surprise
            statistics stay as they were, the trace is cut (the chain of experience is broken
            there), and the learner goes on learning at the next step;
          - a learner whose state is no longer finite (an update overflowed) is flagged
            `diverged` on its next step, for good: it reports NaN for z, rupee and mspbe, takes
            no further steps and no longer counts in `policy_z`. `Horde.reset` clears it.
          Concrete indices and actions are range-checked. A traced index outside [0, n) is read
          by JAX's indexing rules (a negative one wraps, a large one is clamped) in the gathers
          and the scatter alike, so δ and the trace still agree.

        References:
          Sutton, Modayil, Delp, Degris, Pilarski, White & Precup, "Horde: a scalable real-time
          architecture for learning knowledge from unsupervised sensorimotor interaction", 2011.
          White, Modayil & Sutton, "Surprise and Curiosity for Big Data Robotics", 2014.
        """
        self.check(state, x, x_next, signals, signals_next, pi, action, mu)
        spec = self.spec
        outputs, groups = [], []
        for g, gs in zip(self.groups, state.groups, strict=True):
            dtype = gs.learner.w.dtype
            sig = jnp.asarray(signals, dtype)
            sig_next = jnp.asarray(signals_next, dtype)
            pi_a = jnp.asarray(pi, dtype)[:, jnp.asarray(action, jnp.int32)]
            new, out = _group_update(
                gs,
                idx=jnp.asarray(x[g.name], jnp.int32),
                idx_next=jnp.asarray(x_next[g.name], jnp.int32),
                signals=sig,
                signals_next=sig_next,
                pi_a=pi_a,
                mu=jnp.asarray(mu, dtype),
                spec=spec,
            )
            groups.append(new)
            outputs.append(out)
        return HordeState(groups=tuple(groups)), self.info(outputs)

    def info(self, outputs) -> HordeInfo:
        """HordeInfo in question order from each group's (δ, z, rupee, mspbe, prediction, ρ,
        skipped, diverged, policy) outputs, with the surprise of each target policy."""
        cat = [jnp.concatenate(parts)[self.inverse] for parts in zip(*outputs, strict=True)]
        delta, z, rupee, mspbe, prediction, rho, skipped, diverged, policy = cat
        live_z = jnp.where(diverged | jnp.isnan(z), -jnp.inf, z)
        policy_z = jax.ops.segment_max(live_z, policy, num_segments=len(self.spec.policies))
        return HordeInfo(
            delta=delta,
            z=z,
            rupee=rupee,
            mspbe=mspbe,
            prediction=prediction,
            rho=rho,
            skipped=skipped,
            diverged=diverged,
            policy_z=policy_z,
        )

    def reset(self, state: HordeState, which) -> HordeState:
        """Zero the weights, traces and statistics of the GVFs where `which` is True.

        Args:
          state: HordeState.
          which: bool [M], in question order; for example `info.diverged`.

        Returns:
          The state with those GVFs as `init` made them (their `diverged` flag cleared) and the
          others untouched.
        """
        check_shape("which", which, (self.num_gvfs,), "one flag per GVF")
        which = jnp.asarray(which, bool)
        groups = []
        for g, gs in zip(self.groups, state.groups, strict=True):
            mask = which[jnp.asarray(g.questions)]

            def clear(leaf, mask=mask):
                shaped = mask.reshape(mask.shape + (1,) * (leaf.ndim - 1))
                return jnp.where(shaped, jnp.zeros_like(leaf), leaf)

            learned = (gs.learner, gs.surprise, gs.progress, gs.diverged)
            learner, surp, prog, diverged = jax.tree.map(clear, learned)
            groups.append(
                gs._replace(learner=learner, surprise=surp, progress=prog, diverged=diverged)
            )
        return HordeState(groups=tuple(groups))


def _group_update(gs: GroupState, *, idx, idx_next, signals, signals_next, pi_a, mu, spec):
    """The batched GTD(λ) step of one feature group on shared active indices.

    Every per-GVF scalar of the step (δ, ρ, eₜᵀhₜ, ...) is found first, from gathers at the active
    indices and one reduction over the old state; then w, h, e and ⟨δe⟩ are each rewritten once,
    as the old vector plus scalar multiples of eₜ and of the shared features. A learner that does
    not learn on this step gets coefficients that leave it as it was (and cut its trace).
    """
    p = gs.params
    w, h, e = gs.learner
    n = w.shape[1]
    dtype = w.dtype
    # the shared binary features as a [1, n] row, duplicates counted; clamped like the gathers
    x = jnp.zeros((1, n), dtype).at[0, idx].add(1, mode="clip")
    x_next = jnp.zeros((1, n), dtype).at[0, idx_next].add(1, mode="clip")

    rho = pi_a[p.policy] / mu
    gamma = engine.terminated_gamma(p, signals)
    gamma_next = engine.terminated_gamma(p, signals_next)
    cumulant = signals_next[p.cumulant]
    lam = p.lam

    # scalars from the old state: wᵀxₜ, wᵀxₜ₊₁ and xₜᵀh by gathers, eₜ₋₁ᵀh by one reduction
    wx = jnp.sum(w[:, idx], axis=1)
    wx_next = jnp.sum(w[:, idx_next], axis=1)
    xh = jnp.sum(h[:, idx], axis=1)
    e_dot_h = jnp.sum(e * h, axis=1)
    decay = rho * gamma * lam  # eₜ = decay·eₜ₋₁ + ρ·xₜ
    eh = decay * e_dot_h + rho * xh  # eₜᵀhₜ, without forming eₜ first
    delta = cumulant + gamma_next * wx_next - wx

    # a non-finite element of w makes Σw non-finite, and one of e or h makes e·h non-finite
    # (∞·0 is NaN), so a state that overflowed on an earlier step is caught here
    state_finite = jnp.isfinite(jnp.sum(w, axis=1)) & jnp.isfinite(e_dot_h)
    diverged, skipped, learn = engine.step_flags(gs.diverged, state_finite, delta, rho, eh)

    def coef(value, otherwise=0.0):
        return jnp.where(learn, value, otherwise)[:, None]

    e_new = coef(decay, jnp.where(skipped, 0.0, 1.0)) * e + coef(rho) * x
    w_new = w + coef(p.alpha * delta) * e_new
    w_new = w_new + coef(-p.alpha * gamma_next * (1 - lam) * eh) * x_next
    h_new = h + coef(p.beta * delta) * e_new + coef(-p.beta * xh) * x
    learner = gtd.GTDState(w=w_new, h=h_new, e=e_new)

    delta_ok = jnp.where(learn, delta, 0.0)
    surp, z = engine.surprise_step(gs.surprise, delta_ok, learn=learn, rho=rho, spec=spec)

    # progress.update for every GVF, written out so ⟨δe⟩ is rewritten in the same single pass
    weight, rate = engine.progress_rate(gs.progress.weight, learn, decay=spec.progress_decay)
    dex = (1 - rate)[:, None] * gs.progress.dex + (rate * delta_ok)[:, None] * e_new
    mspbe = jnp.sum(dex * h_new, axis=1)
    prog = progress.ProgressState(dex=dex, weight=weight)

    z, rupee, mspbe = engine.report(z, mspbe, diverged)
    prediction = jnp.sum(w_new[:, idx_next], axis=1)

    new = gs._replace(learner=learner, surprise=surp, progress=prog, diverged=diverged)
    out = (delta, z, rupee, mspbe, prediction, rho, skipped, diverged, p.policy)
    return new, out
