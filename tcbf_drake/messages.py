"""Error messages of one line and bounded length, whatever the input echoed in them."""

from __future__ import annotations

#: Longest error line a command prints [characters] (every ``tcbf-drake ...: error:`` line is
#: cut to it, whatever value it quotes).
MESSAGE_LIMIT = 400


def cut(text: str, limit: int = 200) -> str:
    """``text`` on one line (runs of whitespace, newlines included, become one space) and cut
    to about ``limit`` characters, saying how long it was, for error messages."""
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 15] + f"… ({len(text)} chars)"


def show(value, limit: int = 200) -> str:
    """``repr(value)`` cut to about ``limit`` characters (:func:`cut`), for error messages."""
    return cut(repr(value), limit)
