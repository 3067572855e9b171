"""JSON value types, shared by every package that writes or reads JSON (logs, weights files).

``JsonValue`` is what ``json.loads`` returns and ``json.dumps`` takes (after the writer's own
cleaning); readers narrow it with ``isinstance`` before use.
"""

from __future__ import annotations

from typing import TypeAlias

__all__ = ["JsonObject", "JsonValue"]

#: a JSON value
JsonValue: TypeAlias = "bool | int | float | str | list[JsonValue] | dict[str, JsonValue] | None"
#: a JSON object (one log record, one config table)
JsonObject: TypeAlias = "dict[str, JsonValue]"
