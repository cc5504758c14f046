"""Motion schedules: which rigid motion states are present at each projection view (pure).

A schedule has ``n_states`` rigid motions (each maps reference points to that state's
points, world mm) and a ``(n_views, n_states)`` weight matrix: ``weights[θ, s]`` is the
fraction of view θ's acquisition time spent in state ``s`` (rows sum to 1). The paper's MCAT
mixed acquisition (back and forth between two configurations at every angle) is
``weights[θ] = (0.5, 0.5)``; its anthropomorphic mixed acquisition cycles through four
positions periodically over the views.

Forward model of a motion-present acquisition (paper sec. II.A, their ref. [20]):
``y_θ = Σ_s w_θs H_θ(μ_s) M_s x``, where ``M_s`` moves the object (and ``μ_s`` is the
attenuation map moved the same way).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from gcomreg.errors import InputError
from gcomreg.motion import RigidMotion

__all__ = ["MotionSchedule", "alternating", "check_steps", "periodic", "step_views", "view_states"]


@dataclass(frozen=True)
class MotionSchedule:
    states: tuple[RigidMotion, ...]
    weights: NDArray[np.float64]  # (n_views, n_states), rows sum to 1
    names: tuple[str, ...] = ()
    metadata: dict[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.states:
            raise InputError("a schedule needs at least one motion state")
        if not all(isinstance(m, RigidMotion) for m in self.states):
            raise InputError("schedule states must be rigid motions (RigidMotion), one per state")
        w = np.asarray(self.weights, dtype=float)
        if w.ndim != 2 or w.shape[1] != len(self.states):
            raise InputError(f"schedule weights must be (n_views, {len(self.states)}), got shape {w.shape}")
        if np.any(w < 0) or not np.all(np.isfinite(w)):
            raise InputError("schedule weights must be finite and non-negative")
        if not np.allclose(w.sum(axis=1), 1.0, atol=1e-6):
            raise InputError("schedule weights must sum to 1 at every view")
        object.__setattr__(self, "weights", w)
        names = tuple(self.names) or tuple(f"state{s}" for s in range(len(self.states)))
        if len(names) != len(self.states):
            raise InputError("one name per motion state")
        object.__setattr__(self, "names", names)

    @property
    def n_views(self) -> int:
        return int(self.weights.shape[0])

    @property
    def n_states(self) -> int:
        return len(self.states)

    def with_states(self, states: tuple[RigidMotion, ...]) -> MotionSchedule:
        """The same timing with other motions (e.g. estimated instead of true)."""
        if len(states) != self.n_states:
            raise InputError(f"the schedule has {self.n_states} states, got {len(states)} motions")
        return MotionSchedule(states=tuple(states), weights=self.weights, names=self.names, metadata=self.metadata)


def alternating(states: tuple[RigidMotion, ...], *, n_views: int, names: tuple[str, ...] = ()) -> MotionSchedule:
    """Every state present at every view with equal weight (the paper's MCAT mixed data)."""
    n = len(states)
    return MotionSchedule(states=states, weights=np.full((n_views, n), 1.0 / n), names=names)


def periodic(
    states: tuple[RigidMotion, ...], *, n_views: int, period_views: int = 1, names: tuple[str, ...] = ()
) -> MotionSchedule:
    """State ``(view // period_views) mod n_states`` at each view (a periodic mixed acquisition)."""
    n = len(states)
    w = np.zeros((n_views, n))
    w[np.arange(n_views), (np.arange(n_views) // max(period_views, 1)) % n] = 1.0
    return MotionSchedule(states=states, weights=w, names=names)


def check_steps(step_at: tuple[int, ...] | list[int], *, n_views: int, n_states: int) -> tuple[int, ...]:
    """``step_at`` validated (strictly increasing, within ``1 … n_views − 1``, at most
    ``n_states − 1`` steps); raises :class:`InputError` with the reason otherwise."""
    k = tuple(int(v) for v in step_at)
    if not k:
        raise InputError("a step schedule needs at least one step view")
    if len(k) > n_states - 1:
        raise InputError(f"{len(k)} step(s) need {len(k) + 1} motion states, but there are {n_states}")
    if any(b <= a for a, b in itertools.pairwise(k)):
        raise InputError(f"the step views must be strictly increasing, got {', '.join(map(str, k))}")
    if k[0] < 1 or k[-1] > n_views - 1:
        raise InputError(
            f"step views must lie between 1 and {n_views - 1} (the first view of the next state), "
            f"got {', '.join(map(str, k))}"
        )
    return k


def view_states(schedule: MotionSchedule) -> NDArray[np.int64]:
    """The state of every view of a 0/1 schedule (one state per view); :class:`InputError`
    if some view mixes states (the weights are not 0/1)."""
    w = schedule.weights
    label = np.argmax(w, axis=1)
    one = w[np.arange(w.shape[0]), label]
    if not np.allclose(one, 1.0, atol=1e-6):
        bad = int(np.flatnonzero(~np.isclose(one, 1.0, atol=1e-6))[0])
        raise InputError(
            f"view {bad} of the schedule is shared between states (weights {w[bad].round(3).tolist()}); "
            "a schedule of patient motion has one state per view (0/1 weights)"
        )
    return label.astype(np.int64)


def step_views(labels: NDArray[np.integer]) -> tuple[int, ...]:
    """Views where the state changes (``labels[k] != labels[k − 1]``)."""
    lab = np.asarray(labels)
    return tuple(int(v) for v in np.flatnonzero(lab[1:] != lab[:-1]) + 1)
