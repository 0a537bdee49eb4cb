"""The task an environment declares to controllers.

A controller of this suite is data-driven: it never sees an environment's
dynamics, only what the environment *declares* about the control problem.
That declaration is a :class:`Task`:

* the safe set, a polytope of states ``SafeSet = {x : P x <= q}`` (the
  halfspaces ``p_i . x <= q_i`` of Sec. II-B of the paper, eq. (4e));
* the input set, a polytope ``U = {u : H u <= g}`` (Prop. 3's ``h_i, g_i``),
  expressed in the units of the environment's *action* (the action Box);
* the target state ``x_target`` of the quadratic cost ``J`` of eq. (4a);
* the sampling time ``dt`` in seconds;
* the names of the state and input components (used as table columns);
* optionally their units (``state_units``, ``input_units``: strings such as
  ``"m"``, ``"rad/s"``, ``"-"``), for axis labels and ``task.json``;
* the bounds of the uncertainty the environment injects, if any.

Environments build one with :func:`box_polytope` for box constraints and
expose it as ``env.unwrapped.task``; it always carries the target of the
current episode.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np

# the validators are defined in rkmpc_bench.validation; re-exported here, where they were first defined
from .validation import as_finite_vector, bound_vector, box_bounds, finite_scalar, reset_options

__all__ = ["Task", "box_polytope", "as_finite_vector", "finite_scalar", "bound_vector", "box_bounds",
           "reset_options"]


def box_polytope(lower: Sequence[float], upper: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Halfspace form ``(P, q)`` of the box ``lower <= x <= upper``.

    Infinite bounds are dropped (they constrain nothing). Rows come in the
    order ``x_0 <= upper_0, ..., x_{n-1} <= upper_{n-1}, -x_0 <= -lower_0, ...``.

    Returns
    -------
    P : ndarray, shape (k, n)
    q : ndarray, shape (k,)
    """
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    if lower.shape != upper.shape or lower.ndim != 1:
        raise ValueError(f"box bounds: lower {lower.shape} and upper {upper.shape} must be 1-D of one length")
    if np.any(lower > upper):
        raise ValueError(f"box bounds: lower {lower.tolist()} exceeds upper {upper.tolist()}")
    n = lower.shape[0]
    eye = np.eye(n)
    rows, offs = [], []
    for i in range(n):
        if np.isfinite(upper[i]):
            rows.append(eye[i])
            offs.append(upper[i])
    for i in range(n):
        if np.isfinite(lower[i]):
            rows.append(-eye[i])
            offs.append(-lower[i])
    return np.array(rows, dtype=float).reshape(-1, n), np.array(offs, dtype=float)


@dataclass(frozen=True)
class Task:
    """What an environment declares about its control problem (see module docstring).

    Attributes
    ----------
    P, q : ndarray, shapes (n_s, n) and (n_s,)
        State constraints ``P x <= q`` (the SafeSet).
    H, g : ndarray, shapes (n_u, m) and (n_u,)
        Input constraints ``H u <= g``, in action units.
    target : ndarray, shape (n,)
        Target state.
    dt : float
        Sampling time in seconds.
    state_names, input_names : tuple of str
        Names of the state and input components.
    uncertainty : dict
        Declared bounds of any uncertainty the env injects (empty when none).
    state_units, input_units : tuple of str or None
        Units of the state and input components, one string per name
        (``"-"`` for a dimensionless one); ``None``: not declared.
    """

    P: np.ndarray
    q: np.ndarray
    H: np.ndarray
    g: np.ndarray
    target: np.ndarray
    dt: float
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    uncertainty: dict = field(default_factory=dict)
    state_units: tuple[str, ...] | None = None
    input_units: tuple[str, ...] | None = None

    def __post_init__(self):
        n, m = len(self.state_names), len(self.input_names)
        for name, size, what in (("state_units", n, "state_names"), ("input_units", m, "input_names")):
            units = getattr(self, name)
            if units is None:
                continue
            if isinstance(units, str) or not all(isinstance(u, str) for u in units) or len(units) != size:
                raise ValueError(f"task.{name}: expected {size} strings, one per entry of {what}, got {units!r}")
            object.__setattr__(self, name, tuple(units))
        P = np.array(self.P, dtype=float).reshape(-1, n)  # copies: the task never freezes a caller's array
        H = np.array(self.H, dtype=float).reshape(-1, m)
        object.__setattr__(self, "P", P)
        object.__setattr__(self, "q", as_finite_vector(self.q, P.shape[0], "task.q").copy())
        object.__setattr__(self, "H", H)
        object.__setattr__(self, "g", as_finite_vector(self.g, H.shape[0], "task.g").copy())
        object.__setattr__(self, "target", as_finite_vector(self.target, n, "task.target").copy())
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"task.dt: sampling time must be a positive number of seconds, got {self.dt!r}")
        for arr in (P, H):
            arr.setflags(write=False)
        for name in ("q", "g", "target"):
            getattr(self, name).setflags(write=False)

    @property
    def n(self) -> int:
        """State dimension."""
        return len(self.state_names)

    @property
    def m(self) -> int:
        """Input dimension."""
        return len(self.input_names)

    def constraint_values(self, x) -> np.ndarray:
        """``P x - q``: nonpositive entries are satisfied halfspaces."""
        return self.P @ np.asarray(x, dtype=float) - self.q

    def constraint_violation(self, x) -> float:
        """``max_i (P x - q)_i``; positive means the state violates the SafeSet."""
        vals = self.constraint_values(x)
        return float(vals.max()) if vals.size else -np.inf

    def contains_state(self, x, tol: float = 0.0) -> bool:
        """Whether ``P x <= q + tol`` holds."""
        return bool(self.constraint_violation(x) <= tol)

    def contains_input(self, u, tol: float = 1e-9) -> bool:
        """Whether ``H u <= g + tol`` holds."""
        return bool(np.all(self.H @ np.asarray(u, dtype=float) - self.g <= tol))

    def with_target(self, target) -> "Task":
        """A copy of this task with another target state."""
        return replace(self, target=as_finite_vector(target, self.n, "target"))
