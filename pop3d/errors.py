"""Errors that pop3d raises for user mistakes.

Every error message names the file and, where known, the line, column or field,
so the command line can print it as one clear line instead of a traceback.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["Pop3dError", "FormatError", "SpeciesError", "UnsafePickleError", "EmptyResultError",
           "EnvironmentProblem", "ConflictError", "exit_code"]


class Pop3dError(Exception):
    """Base class of every error caused by user input (files, options, data).

    The command line prints it as one line and exits with :attr:`exit_code`
    (2: bad input or usage; subclasses use 3 and 4, see :func:`exit_code`).
    """

    exit_code = 2


class EnvironmentProblem(Pop3dError):
    """The machine, not the input: disk full, read-only folder, no display (exit 3).

    The message names the folder and the fix (for example ``--workspace DIR``).
    """

    exit_code = 3


class EmptyResultError(Pop3dError):
    """The step ran but its result is empty or unusable (exit 4); the message says why."""

    exit_code = 4


class ConflictError(Pop3dError):
    """A save found the file changed on disk in the same rows it changes (exit 2)."""

    def __init__(self, message: str, conflicts=()):
        self.conflicts = list(conflicts)
        super().__init__(message)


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


def exit_code(exc: BaseException) -> int:
    """The command-line exit code for ``exc`` (DEVELOPERS.md: 1 bug, 2 input, 3 environment, 4 empty)."""
    if isinstance(exc, Pop3dError):
        return exc.exit_code
    return 1
