"""Turning validation failures into one-line messages that name the field path and the allowed range."""

from __future__ import annotations

from pydantic import ValidationError


class LiquifabError(ValueError):
    """Base of every error a user can act on (bad input, a target that cannot be met, a file that cannot be
    read): the ``liquifab`` command prints it as ``error: …`` (one line per problem) and exits with 1. Anything
    else reaching the command is a bug (exit 3).

        >>> raise LiquifabError("fixator.uv_source_diameter_mm: 30 mm does not pass ring +z#0; must be ≤ 38 mm")
    """


class SpecError(LiquifabError):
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


def _model_at(model, location: tuple):
    """The pydantic model that holds the last key of ``location`` (walking fields, tuples and lists), or None."""
    import typing

    from pydantic import BaseModel

    current = model
    for part in location[:-1]:
        if isinstance(part, int):
            continue
        if not (isinstance(current, type) and issubclass(current, BaseModel)) or part not in current.model_fields:
            return None
        annotation = current.model_fields[part].annotation
        candidates = [annotation, *typing.get_args(annotation)]
        current = next((c for c in candidates if isinstance(c, type) and issubclass(c, BaseModel)), None)
        if current is None:
            for c in candidates:
                current = next((a for a in typing.get_args(c) if isinstance(a, type) and issubclass(a, BaseModel)), None)
                if current is not None:
                    break
    return current if isinstance(current, type) and issubclass(current, BaseModel) else None


def _unknown_key(model, location: tuple, extra_keys: tuple[str, ...] = ()) -> str:
    import difflib

    holder = _model_at(model, location) if model is not None else None
    if holder is None:
        return "unknown key (not allowed here)"
    allowed = sorted({*holder.model_fields, *(extra_keys if holder is model else ())})
    close = difflib.get_close_matches(str(location[-1]), allowed, n=1)
    hint = f"did you mean {close[0]!r}? " if close else ""
    return f"unknown key ({hint}allowed: {', '.join(allowed)})"


def validation_messages(error: ValidationError, prefix: tuple = (), model=None, extra_keys: tuple[str, ...] = ()) -> list[str]:
    """One message per problem. A validator message may start with ``"<sub.field>: "`` to refine the path.
    Given the ``model`` that was validated, an unknown key's message lists the keys allowed there (with
    ``extra_keys``, taken by the caller before validating, at the top level)."""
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
            message = _unknown_key(model, tuple(item["loc"]), extra_keys)
        messages.append(f"{field_path(location)}: {message}" if location else message)
    return messages
