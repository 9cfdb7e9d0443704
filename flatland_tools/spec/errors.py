"""The one error type of the scene specification, and a safe short ``repr`` for its messages."""

from __future__ import annotations

import reprlib
from typing import Any

MAX_MESSAGE = 300
"""Longest error message the spec raises, characters (longer ones are cut with ``...``)."""
MAX_VALUE_REPR = 60
"""Longest rendering of a user's value inside a message, characters."""


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxtuple, _REPR.maxlist, _REPR.maxdict = 3, 6, 6, 4
_REPR.maxstring = _REPR.maxother = _REPR.maxlong = 40


class SpecError(ValueError):
    """A scene field (or scene file) has an invalid value; the message names the field and the file."""


def short(value: Any, limit: int = MAX_VALUE_REPR) -> str:
    """``repr(value)`` cut to `limit` characters; safe for any value (huge ints, deep nesting)."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 64:
        return f"<an integer of about {int(value.bit_length() * 0.30103) + 1} digits>"
    try:
        text = _REPR.repr(value)
    except Exception:  # a hostile value's repr may raise anything (RecursionError, ValueError)
        return f"<a {type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def cap(message: str, limit: int = MAX_MESSAGE) -> str:
    """`message` on one line, cut to `limit` characters."""
    line = " ".join(message.split())
    return line if len(line) <= limit else line[: limit - 3] + "..."


def short_path(path: object, limit: int = 120) -> str:
    """A quoted file name for messages: the whole path, or its last `limit` characters."""
    text = str(path)
    return repr(text) if len(text) <= limit else repr("..." + text[-(limit - 3) :])
