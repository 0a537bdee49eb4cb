"""Validation of user-facing arguments: a clean value, or a ``ValueError`` naming the field.

Shared by the modules of the suite so that one argument is checked, and
reported, the same way wherever it enters. Every function takes the value
and the name of the field it came from, and returns the value converted
(an ``int``, a ``float``, a float array) or raises a ``ValueError`` whose
message starts with that name.

Scalars: :func:`finite_scalar`, :func:`positive_scalar`,
:func:`nonnegative_scalar`; integers: :func:`check_count`; vectors and
arrays: :func:`as_finite_vector`, :func:`as_vector`, :func:`as_rows`,
:func:`as_last_axis`; boxes: :func:`bound_vector`, :func:`box_bounds`; an
env's ``reset`` options: :func:`reset_options`. :mod:`rkmpc_bench.task`
re-exports the ones it used to define.
"""
from __future__ import annotations

import operator

import numpy as np

__all__ = ["finite_scalar", "positive_scalar", "nonnegative_scalar", "bound_vector", "as_finite_vector", "box_bounds",
           "reset_options", "check_count", "as_vector", "as_rows", "as_last_axis"]


def finite_scalar(value, field_name: str, minimum: float | None = None) -> float:
    """``value`` as a finite float (``>= minimum`` if given), or a ``ValueError`` naming the field."""
    if isinstance(value, bool):
        raise ValueError(f"{field_name}: expected a number, got {value!r}")
    try:
        out = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{field_name}: expected a number, got {value!r}") from exc
    if not np.isfinite(out):
        raise ValueError(f"{field_name}: expected a finite number, got {value!r}")
    if minimum is not None and out < minimum:
        raise ValueError(f"{field_name}: expected a number >= {minimum:g}, got {value!r}")
    return out


def positive_scalar(value, name: str) -> float:
    """``value`` as a finite float ``> 0``, or a ``ValueError`` naming the field."""
    out = finite_scalar(value, name)
    if out <= 0:
        raise ValueError(f"{name}: expected a positive number, got {value!r}")
    return out


def nonnegative_scalar(value, name: str) -> float:
    """``value`` as a finite float ``>= 0``, or a ``ValueError`` naming the field."""
    out = finite_scalar(value, name)
    if out < 0:
        raise ValueError(f"{name}: expected a nonnegative number, got {value!r}")
    return out


def bound_vector(value, size: int, field_name: str) -> np.ndarray:
    """A box corner: ``size`` floats, infinities allowed, NaN not (a copy)."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{field_name}: expected a vector of {size} numbers, got {value!r}") from exc
    if arr.shape != (size,):
        raise ValueError(f"{field_name}: expected a vector of {size} numbers, got shape {arr.shape} ({value!r})")
    if np.any(np.isnan(arr)):
        raise ValueError(f"{field_name}: entries must not be NaN, got {value!r}")
    return arr


def as_finite_vector(value, size: int | None, field_name: str) -> np.ndarray:
    """Return ``value`` as a 1-D float64 array, or raise a ``ValueError`` naming ``field_name``.

    Parameters
    ----------
    value : array_like
        The candidate vector.
    size : int or None
        Required length (``None``: any length).
    field_name : str
        Name of the field, quoted in the error message.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{field_name}: expected a vector of numbers, got {value!r}") from exc
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise ValueError(f"{field_name}: expected a 1-D vector, got shape {arr.shape} ({value!r})")
    if size is not None and arr.shape[0] != size:
        raise ValueError(f"{field_name}: expected {size} entries, got {arr.shape[0]} ({value!r})")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{field_name}: entries must be finite, got {value!r}")
    return arr


def box_bounds(lower, upper, size: int, lower_name: str, upper_name: str) -> tuple[np.ndarray, np.ndarray]:
    """Validated box corners (:func:`bound_vector` each) with ``lower < upper`` in every component."""
    lo = bound_vector(lower, size, lower_name)
    hi = bound_vector(upper, size, upper_name)
    if np.any(lo >= hi):
        raise ValueError(f"{lower_name} {lo.tolist()} must be below {upper_name} {hi.tolist()} in every component")
    return lo, hi


def reset_options(options, allowed) -> dict:
    """The ``options`` of an env's ``reset``, checked: a dict (or ``None``, read as empty) whose keys are all ``allowed``.

    Raises
    ------
    ValueError
        Naming the unknown key and the allowed ones, or the wrong type.
    """
    options = {} if options is None else options
    if not isinstance(options, dict):
        raise ValueError(f"options: expected a dict or None, got {options!r}")
    for key in options:
        if key not in allowed:
            raise ValueError(f"options: unknown key {key!r}; allowed keys are {list(allowed)}")
    return options


def check_count(value, field_name: str, minimum: int) -> int:
    """``value`` as an ``int >= minimum``, or a ValueError naming ``field_name``."""
    if isinstance(value, bool):
        raise ValueError(f"{field_name}: expected an integer, got {value!r}")
    try:
        ivalue = operator.index(value)
    except TypeError:
        raise ValueError(f"{field_name}: expected an integer, got {value!r}") from None
    if ivalue < minimum:
        raise ValueError(f"{field_name}: must be >= {minimum}, got {value!r}")
    return int(ivalue)


def as_vector(value, size: int, field_name: str) -> np.ndarray:
    """``value`` as a finite float vector of shape ``(size,)`` (a scalar counts as one entry)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{field_name}: expected a vector of numbers, got {value!r}") from None
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.shape != (size,):
        raise ValueError(f"{field_name}: expected shape ({size},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{field_name}: entries must be finite, got {arr!r}")
    return arr


def as_rows(value, width: int | None, field_name: str, allow_vector: bool = False) -> np.ndarray:
    """``value`` as a finite 2-D float array ``(k, width)``.

    With ``allow_vector`` a 1-D array of length ``width`` is promoted to one row.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{field_name}: expected an array of numbers, got {value!r}") from None
    if allow_vector and arr.ndim == 1 and (width is None or arr.shape[0] == width):
        arr = arr.reshape(1, -1)
    if arr.ndim != 2 or (width is not None and arr.shape[1] != width):
        want = f"(k, {width})" if width is not None else "(k, d)"
        raise ValueError(f"{field_name}: expected shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{field_name}: entries must be finite")
    return arr


def as_last_axis(value, width: int, field_name: str) -> np.ndarray:
    """Finite float array whose last axis has length ``width`` (scalars allowed if width == 1)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{field_name}: expected an array of numbers, got {value!r}") from None
    if arr.ndim == 0 and width == 1:
        arr = arr.reshape(1)
    if arr.ndim == 0 or arr.shape[-1] != width:
        raise ValueError(f"{field_name}: last axis must have length {width}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{field_name}: entries must be finite")
    return arr
