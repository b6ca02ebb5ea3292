"""Small text helpers for messages and reports."""

from __future__ import annotations


def plural(n: int, word: str, plural_form: str | None = None) -> str:
    """``"1 face"``, ``"2 faces"``; ``plural_form`` for irregular words (``"vertices"``)."""
    return f"{n} {word}" if n == 1 else f"{n} {plural_form or word + 's'}"
