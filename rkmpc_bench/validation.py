"""Validation of user-facing arguments: a clean value, or a ``ValueError`` naming the field.

Shared by the modules of the suite so that one argument is checked, and
reported, the same way wherever it enters. Every function takes the value
and the name of the field it came from, and returns the value converted
(an ``int``, a ``float``, a float array) or raises a ``ValueError`` whose
message starts with that name.
"""
from __future__ import annotations

import operator

import numpy as np

__all__ = ["check_count", "as_vector", "as_rows", "as_last_axis"]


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
