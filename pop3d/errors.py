"""Errors that pop3d raises for user mistakes.

Every error message names the file and, where known, the line, column or field,
so the command line can print it as one clear line instead of a traceback.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["Pop3dError", "FormatError", "SpeciesError", "UnsafePickleError"]


class Pop3dError(Exception):
    """Base class of every error caused by user input (files, options, data)."""


class FormatError(Pop3dError, ValueError):
    """A file does not follow its format.

    Parameters
    ----------
    path : str or Path
        The offending file.
    message : str
        What is wrong.
    line : int, optional
        1-based line number in the file.
    column : str or int, optional
        Column name or 1-based column number.
    """

    def __init__(self, path, message: str, line: int | None = None, column=None):
        self.path = Path(path) if path is not None else None
        self.line = line
        self.column = column
        where = str(path) if path is not None else "<input>"
        if line is not None:
            where += f", line {line}"
        if column is not None:
            where += f", column {column!r}" if isinstance(column, str) else f", column {column}"
        super().__init__(f"{where}: {message}")


class SpeciesError(FormatError):
    """A species (body-plan) file is malformed."""


class UnsafePickleError(FormatError):
    """A pickle tried to load something other than numpy arrays and plain containers."""
