"""Checks for parameter dataclasses: each failure is a ValueError naming the owner, the field and the value.

Every frozen parameter dataclass in the project calls these from ``__post_init__`` so that a value that
makes no sense is refused where it is given, not found later as a NaN in a reward.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any


def _fail(owner: Any, name: str, value: Any, why: str) -> ValueError:
    return ValueError(f"{type(owner).__name__}.{name} = {value!r}: {why}")


def require_finite(owner: Any, names: Iterable[str]) -> None:
    """Every named field is a finite real number."""
    for name in names:
        value = getattr(owner, name)
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise _fail(owner, name, value, "must be a finite number")


def require_positive(owner: Any, names: Iterable[str]) -> None:
    """Every named field is a finite number > 0."""
    names = tuple(names)
    require_finite(owner, names)
    for name in names:
        if getattr(owner, name) <= 0:
            raise _fail(owner, name, getattr(owner, name), "must be > 0")


def require_nonnegative(owner: Any, names: Iterable[str]) -> None:
    """Every named field is a finite number >= 0."""
    names = tuple(names)
    require_finite(owner, names)
    for name in names:
        if getattr(owner, name) < 0:
            raise _fail(owner, name, getattr(owner, name), "must be >= 0")


def require_int_at_least(owner: Any, name: str, minimum: int) -> None:
    """The named field is an int (not a bool) >= minimum."""
    value = getattr(owner, name)
    if isinstance(value, bool) or not isinstance(value, int):
        raise _fail(owner, name, value, "must be an integer")
    if value < minimum:
        raise _fail(owner, name, value, f"must be >= {minimum}")


def require_in_range(
    owner: Any, name: str, low: float, high: float, *, low_open: bool = False, high_open: bool = False
) -> None:
    """The named field lies in the interval from low to high, each end open or closed as asked."""
    require_finite(owner, (name,))
    value = getattr(owner, name)
    below = value <= low if low_open else value < low
    above = value >= high if high_open else value > high
    if below or above:
        interval = f"{'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"
        raise _fail(owner, name, value, f"must lie in {interval}")


def require_enum(owner: Any, name: str, enum_type: type) -> None:
    """The named field is a member of enum_type (a string is refused: say the member)."""
    value = getattr(owner, name)
    if not isinstance(value, enum_type):
        members = ", ".join(f"{enum_type.__name__}.{m.name}" for m in enum_type)
        raise _fail(owner, name, value, f"must be one of {members}")
