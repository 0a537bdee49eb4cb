"""Bounded uncertainty an environment can inject, shared by the suite's envs.

:class:`Uncertainty` parses and validates four optional constructor
arguments of an environment and applies them during an episode. All four
default to ``None`` (off); an env with every option off draws no random
number and computes exactly what it computed before the options existed.

=====================  ==========================================================  ==================================
Option                 Value                                                       Effect
=====================  ==========================================================  ==================================
``process_noise``      half-widths ``w`` (a number or one per state), ``w >= 0``   ``x_{k+1} = F(x_k, u_k) + w_k``,
                                                                                   ``w_k ~ U[-w, w]`` i.i.d.
``measurement_noise``  half-widths ``v`` (a number or one per state), ``v >= 0``   ``obs_k = x_k + v_k``,
                                                                                   ``v_k ~ U[-v, v]``; the true state
                                                                                   evolves without it
``input_disturbance``  a number / vector ``d`` (constant), or                      ``d`` is added to the physical
                       ``{"value": d, "start": t0, "end": t1}``                    input while ``t0 <= t_k < t1``
``parameter_drift``    ``{"param": name, "value": p1, "start": t0,                 the model parameter ``name`` moves
                       "duration": T}``                                            from its nominal value to ``p1``
=====================  ==========================================================  ==================================

Time is the start of the sampling interval: step ``k`` (the ``k``-th call of
``step`` after ``reset``, counted from 0) covers ``[k dt, (k + 1) dt)`` and
uses the disturbance and parameter values at ``t_k = k dt``, held over the
whole interval (zero-order hold, like the input). A parameter drift with
``duration = 0`` (the default) is a jump: steps with ``t_k >= t0`` use
``p1``. With ``duration = T > 0`` it is a linear ramp,
``p(t_k) = p0 + (p1 - p0) * clip((t_k - t0) / T, 0, 1)``. ``start`` defaults
to 0 and ``end`` to "never".

Random draws come from the generator the env passes in (its ``np_random``),
so ``reset(seed=...)`` reproduces them. Per step the env draws the process
noise first, then the measurement noise of the new observation; at reset
only the measurement noise of the first observation.

:meth:`Uncertainty.declared` is what an env puts in ``task.uncertainty``:
only the active options, as plain lists / floats / strings (YAML- and
JSON-friendly)::

    {"process_noise": [w1, w2], "measurement_noise": [v1, v2],
     "input_disturbance": {"value": [d], "start": t0},           # "end" only if given
     "parameter_drift": {"param": "d", "nominal": -0.5, "value": -0.2,
                         "start": 3.0, "duration": 0.0}}

A noise whose half-widths are all zero counts as off (it is not declared
and draws nothing), and so does an input disturbance of value zero.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from rkmpc_bench.validation import finite_scalar

__all__ = ["Uncertainty", "UNCERTAINTY_OPTIONS"]

#: Names of the constructor arguments handled by :class:`Uncertainty`.
UNCERTAINTY_OPTIONS = ("process_noise", "measurement_noise", "input_disturbance", "parameter_drift")

_DISTURBANCE_KEYS = ("value", "start", "end")
_DRIFT_KEYS = ("param", "value", "start", "duration")

# Tolerance, in sampling intervals, for deciding whether ``k * dt`` reached a
# switching time (``30 * 0.1`` is ``3.0000000000000004`` but ``0.7 / 0.1`` is not 7).
_TIME_TOL = 1e-9



def _vector(value, size: int, name: str, nonnegative: bool) -> np.ndarray:
    """A number (broadcast) or a ``size``-vector of finite floats."""
    if isinstance(value, bool) or isinstance(value, (str, dict)):
        raise ValueError(f"{name}: expected a number or a list of {size} numbers, got {value!r}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected a number or a list of {size} numbers, got {value!r}") from exc
    if arr.ndim == 0:
        arr = np.full(size, float(arr))
    if arr.shape != (size,):
        raise ValueError(f"{name}: expected a number or a list of {size} numbers, got {value!r}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: entries must be finite, got {value!r}")
    if nonnegative and np.any(arr < 0):
        raise ValueError(f"{name}: half-widths must be >= 0, got {value!r}")
    return arr


def _mapping(value, allowed, name: str) -> Mapping:
    if not isinstance(value, Mapping):
        raise ValueError(f"{name}: expected a mapping with keys {list(allowed)}, got {value!r}")
    for key in value:
        if key not in allowed:
            raise ValueError(f"{name}: unknown key {key!r} (value {value[key]!r}); allowed keys are {list(allowed)}")
    return value


class Uncertainty:
    """Validated uncertainty options of one environment (see the module docstring).

    Parameters
    ----------
    n_states, n_inputs : int
        State and (physical) input dimensions.
    dt : float
        Sampling time in seconds (converts the option times into steps).
    parameters : mapping of str to float
        The env's model parameters that ``parameter_drift`` may change, with
        their nominal values.
    process_noise, measurement_noise, input_disturbance, parameter_drift
        The options; ``None`` is off.

    Raises
    ------
    ValueError
        Naming the option (and key) of any malformed value.
    """

    def __init__(self, *, n_states: int, n_inputs: int, dt: float, parameters: Mapping[str, float],
                 process_noise=None, measurement_noise=None, input_disturbance=None, parameter_drift=None):
        self.n_states, self.n_inputs, self.dt = int(n_states), int(n_inputs), float(dt)
        self.nominal = {str(k): float(v) for k, v in parameters.items()}

        self.process_noise = self._noise(process_noise, "process_noise")
        self.measurement_noise = self._noise(measurement_noise, "measurement_noise")

        self.disturbance_value: np.ndarray | None = None
        self.disturbance_start, self.disturbance_end = 0.0, None
        if input_disturbance is not None:
            self._parse_disturbance(input_disturbance)

        self.drift: dict[str, Any] | None = None
        if parameter_drift is not None:
            self._parse_drift(parameter_drift)

    # ------------------------------------------------------------- parsing
    def _noise(self, value, name: str) -> np.ndarray | None:
        if value is None:
            return None
        w = _vector(value, self.n_states, name, nonnegative=True)
        return w if np.any(w > 0) else None

    def _parse_disturbance(self, value) -> None:
        name = "input_disturbance"
        if isinstance(value, Mapping):
            _mapping(value, _DISTURBANCE_KEYS, name)
            if "value" not in value:
                raise ValueError(f"{name}: missing key 'value' in {dict(value)!r}")
            d = _vector(value["value"], self.n_inputs, f"{name}.value", nonnegative=False)
            start = finite_scalar(value.get("start", 0.0), f"{name}.start", minimum=0.0)
            end = value.get("end")
            if end is not None:
                end = finite_scalar(end, f"{name}.end")
                if end <= start:
                    raise ValueError(f"{name}.end: must exceed start = {start:g}, got {end!r}")
        else:
            d, start, end = _vector(value, self.n_inputs, name, nonnegative=False), 0.0, None
        if np.any(d != 0):
            self.disturbance_value, self.disturbance_start, self.disturbance_end = d, start, end

    def _parse_drift(self, value) -> None:
        name = "parameter_drift"
        _mapping(value, _DRIFT_KEYS, name)
        for key in ("param", "value"):
            if key not in value:
                raise ValueError(f"{name}: missing key {key!r} in {dict(value)!r}")
        param = value["param"]
        if param not in self.nominal:
            raise ValueError(f"{name}.param: unknown parameter {param!r}; this env's parameters are {list(self.nominal)}")
        self.drift = {
            "param": str(param),
            "nominal": self.nominal[param],
            "value": finite_scalar(value["value"], f"{name}.value"),
            "start": finite_scalar(value.get("start", 0.0), f"{name}.start", minimum=0.0),
            "duration": finite_scalar(value.get("duration", 0.0), f"{name}.duration", minimum=0.0),
        }

    # ----------------------------------------------------------- queries
    @property
    def active(self) -> bool:
        """Whether any option is on."""
        return bool(self.declared())

    def declared(self) -> dict:
        """The active options as plain data, for ``task.uncertainty``."""
        out: dict[str, Any] = {}
        if self.process_noise is not None:
            out["process_noise"] = self.process_noise.tolist()
        if self.measurement_noise is not None:
            out["measurement_noise"] = self.measurement_noise.tolist()
        if self.disturbance_value is not None:
            dist: dict[str, Any] = {"value": self.disturbance_value.tolist(), "start": self.disturbance_start}
            if self.disturbance_end is not None:
                dist["end"] = self.disturbance_end
            out["input_disturbance"] = dist
        if self.drift is not None:
            out["parameter_drift"] = dict(self.drift)
        return out

    def time(self, step: int) -> float:
        """``t_k = k dt``, the start of sampling interval ``step``."""
        return step * self.dt

    def _reached(self, step: int, t: float) -> bool:
        return step * self.dt >= t - _TIME_TOL * self.dt

    def disturbance(self, step: int) -> np.ndarray | None:
        """The input disturbance during step ``step``, or ``None`` if there is none then."""
        if self.disturbance_value is None or not self._reached(step, self.disturbance_start):
            return None
        if self.disturbance_end is not None and self._reached(step, self.disturbance_end):
            return None
        return self.disturbance_value

    def parameter(self, name: str, step: int) -> float:
        """Value of parameter ``name`` during step ``step``."""
        nominal = self.nominal[name]
        drift = self.drift
        if drift is None or drift["param"] != name or not self._reached(step, drift["start"]):
            return nominal
        if drift["duration"] == 0.0:
            return drift["value"]
        frac = min(1.0, (step * self.dt - drift["start"]) / drift["duration"])
        return nominal + (drift["value"] - nominal) * max(frac, 0.0)

    # ----------------------------------------------------------- sampling
    def sample_process_noise(self, rng: np.random.Generator) -> np.ndarray | None:
        """One draw of the process noise (``None`` when off: nothing is drawn)."""
        if self.process_noise is None:
            return None
        return rng.uniform(-self.process_noise, self.process_noise)

    def measure(self, x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The observation of state ``x``: a copy, plus measurement noise when it is on."""
        obs = np.array(x, dtype=np.float64, copy=True)
        if self.measurement_noise is not None:
            with np.errstate(invalid="ignore", over="ignore"):
                obs = obs + rng.uniform(-self.measurement_noise, self.measurement_noise)
        return obs
