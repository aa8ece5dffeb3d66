"""Turning validation failures into one-line messages that name the field path and the allowed range."""

from __future__ import annotations

from pydantic import ValidationError


class SpecError(ValueError):
    """A specification is invalid; ``str()`` is ``"<field path>: <what is wrong and the allowed range>"``."""

    def __init__(self, field: str, message: str):
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}" if field else message)


def field_path(location: tuple) -> str:
    """``("bricks", 2, "rings", 0, "r_in")`` → ``"bricks[2].rings[0].r_in"``."""
    path = ""
    for part in location:
        if isinstance(part, int):
            path += f"[{part}]"
        else:
            path += ("." if path else "") + str(part)
    return path


def validation_messages(error: ValidationError, prefix: tuple = ()) -> list[str]:
    """One message per problem. A validator message may start with ``"<sub.field>: "`` to refine the path."""
    messages = []
    for item in error.errors():
        location = prefix + tuple(p for p in item["loc"] if not (isinstance(p, str) and "[" in p and p != "[]"))
        # Union members show up as extra location parts such as "float" or "literal[...]": drop them.
        location = tuple(p for p in location
                         if p not in {"float", "int", "str"} and not str(p).startswith(("literal", "function")))
        message = item["msg"].removeprefix("Value error, ").removeprefix("Assertion failed, ")
        head, sep, rest = message.partition(": ")
        if sep and head.replace("_", "").replace(".", "").replace("[", "").replace("]", "").isalnum() and " " not in head:
            location = location + tuple(head.split("."))
            message = rest
        if item["type"] == "extra_forbidden":
            message = "unknown key (not allowed here)"
        messages.append(f"{field_path(location)}: {message}" if location else message)
    return messages
