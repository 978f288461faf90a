"""Length units. Everything inside the workbench is in metres; files say which unit they use."""

from __future__ import annotations

from workbench.core.errors import InputError

METRES_PER_UNIT: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "ft": 0.3048}


def unit_scale(unit: str, *, file: str | None = None, field: str = "units") -> float:
    """Metres per ``unit``; an unknown unit is an error naming the file and the field."""
    try:
        return METRES_PER_UNIT[unit]
    except (KeyError, TypeError):
        raise InputError(
            f"unknown unit; expected one of {', '.join(METRES_PER_UNIT)}", file=file, field=field, value=unit
        ) from None
