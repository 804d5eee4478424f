"""Range checks shared by the navigation config dataclasses (one message format)."""

from __future__ import annotations


def check_range(obj: object, name: str, lo: float, hi: float, *, lo_open: bool = False,
                integer: bool = False) -> None:
    """Raise ValueError naming `type(obj).name`, its value and the allowed range unless
    lo <= value <= hi (lo < value with `lo_open`); `integer` also requires an int."""
    value = getattr(obj, name)
    if integer and (not isinstance(value, int) or isinstance(value, bool)):
        raise ValueError(f"{type(obj).__name__}.{name}: {value!r} must be an integer in [{lo}, {hi}]")
    ok = (lo < value if lo_open else lo <= value) and value <= hi
    if not ok or isinstance(value, bool):
        left = "(" if lo_open else "["
        raise ValueError(f"{type(obj).__name__}.{name}: {value!r} is outside the allowed range {left}{lo}, {hi}]")


def check_bool(obj: object, name: str) -> None:
    """Raise ValueError unless the field is a bool."""
    value = getattr(obj, name)
    if not isinstance(value, bool):
        raise ValueError(f"{type(obj).__name__}.{name}: {value!r} must be true or false")
