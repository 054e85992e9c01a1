"""Messages of the web console's WebSocket (``/ws``, docs/console.md).

The page sends :class:`ConsoleCommand`; the console answers each with a
:class:`ConsoleReply` carrying the same ``ref``. A mission request inside a command is kept as
a raw JSON object here and validated by the console with the bus codec, so a bad request gets
exactly the :class:`~schemas.messages.ErrorReply` the bus gives for the same payload.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, model_validator

from schemas.common import BusMessage, FieldError, Identifier, StrictModel
from schemas.messages import ErrorReply

CommandType = Literal["validate", "submit", "abort", "select", "map"]

MAX_SEED = 2**32 - 1


class ConsoleCommand(BusMessage):
    """One command from the page.

    - ``validate``: check ``request`` as a MissionRequest; the reply lists every bad field.
    - ``submit``: validate ``request``, then submit it on the bus.
    - ``abort``: abort ``mission_id`` on the bus.
    - ``select``: the details of ``mission_id`` (request, guidance route, trail, last plan).
    - ``map``: the built-in scenario map of ``seed``.
    """

    type: CommandType
    ref: int = Field(default=0, ge=0, le=2**53)
    """Chosen by the page; echoed in the reply."""
    request: dict[str, Any] | None = None
    mission_id: Identifier | None = None
    seed: int | None = Field(default=None, ge=0, le=MAX_SEED)

    @model_validator(mode="after")
    def _needs(self) -> ConsoleCommand:
        need = {"validate": "request", "submit": "request", "abort": "mission_id",
                "select": "mission_id", "map": "seed"}[self.type]
        if getattr(self, need) is None:
            raise FieldError(need, f"the {self.type!r} command needs {need!r}")
        return self


class FieldProblem(StrictModel):
    """One bad field of a request: dotted path (None for the whole request) and reason."""

    field: str | None
    message: str


class ConsoleReply(BusMessage):
    """The answer to one command: ``result`` when it worked, else ``error`` (the bus's
    ErrorReply) and, for ``validate``/``submit``, ``problems`` (every bad field found)."""

    type: Literal["reply"] = "reply"
    ref: int = Field(ge=0, le=2**53)
    command: CommandType | None = None
    ok: bool
    result: Any = None
    error: ErrorReply | None = None
    problems: list[FieldProblem] = Field(default_factory=list)
