"""Errors raised by softocc: GL errors carry the GL error name, bad input is a ValueError."""

from __future__ import annotations

GL_ERROR_NAMES = ("INVALID_ENUM", "INVALID_VALUE", "INVALID_OPERATION")


class GLError(RuntimeError):
    """A GL error, as ``glGetError`` would report it.

    ``name`` is the GL error name (``"INVALID_OPERATION"``, ``"INVALID_VALUE"`` or
    ``"INVALID_ENUM"``); the message says which call broke which rule.
    """

    def __init__(self, name: str, message: str) -> None:
        if name not in GL_ERROR_NAMES:
            raise ValueError(f"unknown GL error name {name!r}")
        super().__init__(f"GL_{name}: {message}")
        self.name = name
