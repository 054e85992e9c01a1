"""Shared base model and field types of the Skytether contract.

Every model forbids unknown fields and rejects NaN and infinity; units are part of field names.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

SCHEMA_VERSION: Literal[1] = 1
"""Version of the bus contract carried by every message (``schema_version``)."""

STANDARD_GRAVITY_M_S2 = 9.80665
"""Standard gravity g (m/s²), the one value every module uses (the paper rounds to 9.81)."""

MAX_MAP_ITEMS = 10_000
"""Most base stations, or no-fly zones, a map may hold."""

PLAN_STALE_S = 1.0
"""A vehicle flies a plan for this long (mission time) after its ``valid_from_s``; with no
fresher plan it loiters (the audit counts a longer gap between plans as a violation)."""

MAX_REPLAN_PERIOD_S = PLAN_STALE_S / 2
"""The longest replan period: a plan that arrives one period late is still fresh."""

IDENTIFIER_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$"
"""Mission, vehicle and item ids: safe inside a Zenoh key expression (no ``/ * $ ? #``)."""

Identifier = Annotated[str, Field(pattern=IDENTIFIER_PATTERN)]
PositiveLength = Annotated[float, Field(gt=0.0)]
NonNegative = Annotated[float, Field(ge=0.0)]


class StrictModel(BaseModel):
    """Base of every model: unknown fields and non-finite numbers are errors."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=False)


class BusMessage(StrictModel):
    """Base of every message on the bus: carries ``schema_version``."""

    schema_version: Literal[1] = SCHEMA_VERSION


class FieldError(ValueError):
    """A cross-field validation error that still names the field it concerns."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


def field_errors(exc: Exception) -> list[tuple[str | None, str]]:
    """(field path, reason) of every problem in a pydantic ``ValidationError``, in its order.

    The field path is dotted (``map.no_fly_zones.3.radius_m``); root errors raised as
    :class:`FieldError` carry their own field.
    """
    errors = getattr(exc, "errors", None)
    items = errors() if errors is not None else []
    if not items:
        return [(None, str(exc))]
    out: list[tuple[str | None, str]] = []
    for err in items:
        loc = ".".join(str(p) for p in err.get("loc", ()))
        cause = (err.get("ctx") or {}).get("error")
        if isinstance(cause, FieldError):
            loc = f"{loc}.{cause.field}" if loc else cause.field
            out.append((loc, str(cause)))
            continue
        msg = str(err.get("msg", "invalid"))
        msg = msg.removeprefix("Value error, ")
        out.append(((loc or None), msg))
    return out


def first_error(exc: Exception) -> tuple[str | None, str]:
    """(field path, reason) of the first problem in a pydantic ``ValidationError``
    (see :func:`field_errors`)."""
    return field_errors(exc)[0]
