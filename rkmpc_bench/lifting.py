"""The Hankel (delay-coordinate) lifting of the paper (Sec. II-A).

The lifted state is a window of delayed measurements,

.. math::

    \\Psi_t = [x_t;\\ x_{t-1};\\ \\dots;\\ x_{t-d_x};\\ u_{t-1};\\ \\dots;\\ u_{t-d_u}]
    \\in \\mathbb{R}^N, \\qquad N = n + n d_x + m d_u.

:class:`HankelLifting` builds the initial lifted state, lifts whole
trajectories, gives the shift matrices ``A_fixed``, ``B_fixed`` (the rows of
the model that are known exactly) and the online update. The model fitted on
it is :class:`rkmpc_bench.koopman.KoopmanModel`.

Where this module departs from the printed paper
------------------------------------------------
* ERRATA 1 -- the printed block matrices ``A_fixed``, ``B_fixed`` have wrong
  block sizes. :meth:`HankelLifting.shift_matrices` derives them from the
  definition of ``Psi_t`` instead (see its docstring).
* ERRATA 2 -- the paper sets the history before ``t = 0`` to zero. This is
  offered as ``history="zeros"``; the default ``history="repeat"`` instead
  takes ``x_{-k} = x_0`` (the system is taken to have rested at ``x_0``) and
  ``u_{-k} = 0``. The same rule is applied to every training trajectory and by
  controllers online (through :meth:`HankelLifting.initial`), so that training
  windows and online windows are built alike and no window ever straddles two
  trajectories.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .validation import as_last_axis, as_rows, as_vector, check_count

__all__ = ["HankelLifting", "HISTORY_OPTIONS", "check_history"]

#: Accepted values of the ``history`` option (ERRATA 2).
HISTORY_OPTIONS = ("repeat", "zeros")


def check_history(value) -> str:
    """``value`` if it is one of :data:`HISTORY_OPTIONS`, else a ``ValueError``."""
    if value not in HISTORY_OPTIONS:
        raise ValueError(f"history: must be one of {HISTORY_OPTIONS}, got {value!r}")
    return value


@dataclass(frozen=True)
class HankelLifting:
    """Delay-coordinate (Hankel) lifting of paper Sec. II-A.

    .. math::

        \\Psi_t = [x_t;\\ x_{t-1};\\ \\dots;\\ x_{t-d_x};\\ u_{t-1};\\ \\dots;\\ u_{t-d_u}],
        \\qquad N = n + n d_x + m d_u.

    Block layout (0-based rows of ``Psi``): state block ``k = 0..d_x`` holds
    ``x_{t-k}`` in rows ``k n : (k+1) n``; input block ``k = 1..d_u`` holds
    ``u_{t-k}`` in rows ``n (d_x+1) + (k-1) m : n (d_x+1) + k m``.

    Parameters
    ----------
    n, m : int
        State and input dimensions (``>= 1``).
    d_x, d_u : int
        Number of delayed states and delayed inputs (``>= 0``).
    history : {"repeat", "zeros"}
        How the window is filled before ``t = 0`` (ERRATA 2). ``"repeat"``
        (default): past states equal ``x_0``, past inputs are zero.
        ``"zeros"``: past states and inputs are zero (the paper's wording,
        Sec. II-A: "h_t ... zero vector").
    relative : tuple of int
        State components whose *delayed* copies enter as differences from the
        current value, ``x_{t-k}[i] - x_t[i]`` (a translation-invariant lifting,
        e.g. the positions of a vehicle: absolute positions otherwise get
        spurious coefficients). Empty (default): the paper's lifting.

    With ``relative``, ``Psi = T_rel Psi_abs`` for the invertible matrix
    :attr:`T_rel` (identity but ``-1`` at ``(row of x_{t-k}[i], i)``), and the
    model of an absolute lifting maps to ``A = T_rel [A_data; A_fixed T_rel^-1]``,
    ``B = T_rel [B_data; B_fixed]``, ``E = T_rel [I; 0]`` (:meth:`assemble`):
    still linear, but the model error now also enters the relative history rows.
    """

    n: int
    m: int
    d_x: int
    d_u: int
    history: str = "repeat"
    relative: tuple = ()

    def __post_init__(self):
        object.__setattr__(self, "n", check_count(self.n, "n", 1))
        object.__setattr__(self, "m", check_count(self.m, "m", 1))
        object.__setattr__(self, "d_x", check_count(self.d_x, "d_x", 0))
        object.__setattr__(self, "d_u", check_count(self.d_u, "d_u", 0))
        check_history(self.history)
        try:
            rel = tuple(sorted(int(i) for i in self.relative))
        except (TypeError, ValueError):
            raise ValueError(f"relative: expected a list of state indices, got {self.relative!r}") from None
        if len(set(rel)) != len(rel) or any(i < 0 or i >= self.n for i in rel):
            raise ValueError(f"relative: expected distinct state indices in [0, {self.n}), got {self.relative!r}")
        object.__setattr__(self, "relative", rel)

    @property
    def T_rel(self) -> np.ndarray:
        """``Psi = T_rel Psi_abs`` (identity without ``relative``)."""
        T = np.eye(self.N)
        for k in range(1, self.d_x + 1):
            for i in self.relative:
                T[k * self.n + i, i] = -1.0
        return T

    def _to_relative(self, lifted: np.ndarray) -> np.ndarray:
        """Absolute lifted rows (..., N) to this lifting's coordinates, in place."""
        for k in range(1, self.d_x + 1):
            for i in self.relative:
                lifted[..., k * self.n + i] -= lifted[..., i]
        return lifted

    def _to_absolute(self, lifted: np.ndarray) -> np.ndarray:
        out = np.array(lifted, dtype=float, copy=True)
        for k in range(1, self.d_x + 1):
            for i in self.relative:
                out[..., k * self.n + i] += out[..., i]
        return out

    def assemble(self, A_data, B_data) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The lifted model ``(A, B, E)`` of (2a) from the learned rows (see the class docstring)."""
        A_fixed, B_fixed = self.shift_matrices()
        if not self.relative:
            return np.vstack([A_data, A_fixed]), np.vstack([B_data, B_fixed]), self.E
        T = self.T_rel
        Tinv = np.linalg.inv(T)
        A = T @ np.vstack([A_data, A_fixed @ Tinv])
        B = T @ np.vstack([B_data, B_fixed])
        return A, B, self.E

    # --- dimensions and constant matrices ------------------------------
    @property
    def N(self) -> int:
        """Lifted dimension ``N = n + n d_x + m d_u`` (Sec. II-A)."""
        return self.n + self.n * self.d_x + self.m * self.d_u

    @property
    def n_state_rows(self) -> int:
        """Rows of ``Psi`` holding states, ``n (d_x + 1)``; the inputs follow."""
        return self.n * (self.d_x + 1)

    @property
    def C(self) -> np.ndarray:
        """Projection ``C = [I_n 0]``, shape (n, N): ``x_t = C Psi_t`` (2b)."""
        C = np.zeros((self.n, self.N))
        C[:, : self.n] = np.eye(self.n)
        return C

    @property
    def E(self) -> np.ndarray:
        """Where the model error enters, ``E eps_x`` (2a): ``[I_n; 0]``, times ``T_rel`` with ``relative``."""
        E = self.C.T.copy()
        return self.T_rel @ E if self.relative else E

    def shift_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """The history rows ``(A_fixed, B_fixed)`` of the model (2a).

        Derived from the definition of ``Psi`` (ERRATA 1; the printed blocks
        have wrong sizes). The history of the next lifted state is

        .. math::

            h_{t+1} = [x_t;\\ \\dots;\\ x_{t-d_x+1};\\ u_t;\\ u_{t-1};\\ \\dots;\\ u_{t-d_u+1}]
                    = A_{fixed} \\Psi_t + B_{fixed} u_t,

        i.e. every state block moves down one slot and ``x_{t-d_x}`` is
        dropped; ``u_t`` enters the newest input slot and the input blocks
        move down, dropping ``u_{t-d_u}``. With ``s = n d_x`` and ``N_x = n (d_x + 1)``:

        * ``A_fixed[0:s, 0:s] = I_s`` (states ``x_t .. x_{t-d_x+1}`` copied);
        * ``B_fixed[s:s+m, :] = I_m`` if ``d_u >= 1`` (``u_t`` stored);
        * ``A_fixed[s+m:, N_x:N_x+m(d_u-1)] = I_{m(d_u-1)}`` (inputs
          ``u_{t-1} .. u_{t-d_u+1}`` copied);
        * every other entry is zero.

        ``d_x = 0`` gives no state-history rows and ``d_u = 0`` no input rows;
        with ``d_x = d_u = 0`` both matrices have zero rows.

        Returns
        -------
        A_fixed : ndarray, shape (N - n, N)
        B_fixed : ndarray, shape (N - n, m)
        """
        n, m, dx, du, N = self.n, self.m, self.d_x, self.d_u, self.N
        s, nx = n * dx, self.n_state_rows
        A_fixed = np.zeros((N - n, N))
        B_fixed = np.zeros((N - n, m))
        A_fixed[:s, :s] = np.eye(s)
        if du >= 1:
            B_fixed[s : s + m, :] = np.eye(m)
            k = m * (du - 1)
            A_fixed[s + m :, nx : nx + k] = np.eye(k)
        return A_fixed, B_fixed

    # --- lifted states --------------------------------------------------
    def initial(self, x0) -> np.ndarray:
        """Lifted state ``Psi_0`` at the start of a trajectory (ERRATA 2).

        ``history="repeat"``: ``[x0, x0, ..., x0, 0, ..., 0]``;
        ``history="zeros"``: ``[x0, 0, ..., 0]``.

        Parameters
        ----------
        x0 : array_like, shape (n,)

        Returns
        -------
        ndarray, shape (N,)
        """
        x0 = as_vector(x0, self.n, "x0")
        psi = np.zeros(self.N)
        if self.history == "repeat":
            psi[: self.n_state_rows] = np.tile(x0, self.d_x + 1)
        else:
            psi[: self.n] = x0
        return self._to_relative(psi)

    def equilibrium(self, x_st, u_st) -> np.ndarray:
        """Lifted equilibrium ``Psi_st = [x_st, ..., x_st, u_st, ..., u_st]`` (ERRATA 9).

        It is the fixed point of the shift rows: ``A_fixed Psi_st + B_fixed u_st``
        equals the history of ``Psi_st``.
        """
        x_st = as_vector(x_st, self.n, "x_st")
        u_st = as_vector(u_st, self.m, "u_st")
        return self._to_relative(np.concatenate([np.tile(x_st, self.d_x + 1), np.tile(u_st, self.d_u)]))

    def update(self, psi, u, x_next) -> np.ndarray:
        """Next lifted state given the measured next state.

        ``Psi_{t+1} = [x_{t+1}; A_fixed Psi_t + B_fixed u_t]`` (2a with the
        first ``n`` rows replaced by the measurement). Implemented by slicing,
        which is the same as multiplying by :meth:`shift_matrices`.

        Parameters
        ----------
        psi : array_like, shape (..., N)
        u : array_like, shape (..., m)
        x_next : array_like, shape (..., n)

        Returns
        -------
        ndarray, shape (..., N)
        """
        psi = as_last_axis(psi, self.N, "psi")
        if self.relative:
            psi = self._to_absolute(psi)
        u = as_last_axis(u, self.m, "u")
        x_next = as_last_axis(x_next, self.n, "x_next")
        shape = np.broadcast_shapes(psi.shape[:-1], u.shape[:-1], x_next.shape[:-1])
        n, m, nx, N = self.n, self.m, self.n_state_rows, self.N
        out = np.empty(shape + (N,))
        out[..., :n] = x_next
        out[..., n:nx] = psi[..., : nx - n]  # x_t .. x_{t-d_x+1}
        if self.d_u >= 1:
            out[..., nx : nx + m] = u
            out[..., nx + m :] = psi[..., nx : N - m]  # u_{t-1} .. u_{t-d_u+1}
        return self._to_relative(out) if self.relative else out

    def lift_trajectory(self, states, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Lifted transitions ``(Psi_t, u_t, Psi_{t+1})``, ``t = 0..T-1``, of one trajectory.

        The window before ``t = 0`` is filled by the ``history`` rule of
        :meth:`initial`, so every window uses only this trajectory's data.
        Equivalent to ``Psi_0 = initial(x_0)``, ``Psi_{t+1} = update(Psi_t, u_t, x_{t+1})``.

        Parameters
        ----------
        states : array_like, shape (T + 1, n)
            ``x_0 .. x_T``.
        actions : array_like, shape (T, m)
            ``u_0 .. u_{T-1}``.

        Returns
        -------
        Psi : ndarray, shape (T, N)
        U : ndarray, shape (T, m)
        Psi_next : ndarray, shape (T, N)
        """
        X = as_rows(states, self.n, "states")
        U = np.asarray(actions, dtype=float)
        if U.size == 0:  # a trajectory without transitions
            U = U.reshape(0, self.m)
        U = as_rows(U, self.m, "actions")
        T = U.shape[0]
        if X.shape[0] != T + 1:
            raise ValueError(
                f"states: expected T + 1 = {T + 1} rows for {T} actions, got {X.shape[0]}"
            )
        dx, du = self.d_x, self.d_u
        # Padded sequences: Xp[k] = x_{k - dx}, Up[k] = u_{k - du}.
        x_past = np.tile(X[0], (dx, 1)) if self.history == "repeat" else np.zeros((dx, self.n))
        Xp = np.vstack([x_past, X])
        Up = np.vstack([np.zeros((du, self.m)), U])
        t = np.arange(T + 1)
        blocks = [Xp[t + dx - k] for k in range(dx + 1)]  # x_{t-k}
        blocks += [Up[t + du - k] for k in range(1, du + 1)]  # u_{t-k}
        lifted = np.hstack(blocks) if blocks else np.zeros((T + 1, 0))
        self._to_relative(lifted)
        return lifted[:T].copy(), U.copy(), lifted[1:].copy()
