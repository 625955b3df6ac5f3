"""The ``pop3d`` command line.

Sub-commands live in ``pop3d/cli/cmd_*.py``; each module defines
``register(subparsers)`` that adds its commands with ``set_defaults(func=...)``,
where ``func(args) -> int`` is the exit code. User mistakes (``Pop3dError``) are
printed as one line on stderr, never as a traceback, with the exit codes of
DEVELOPERS.md: 0 done; 1 a bug (an unexpected exception); 2 bad input or usage;
3 the environment (disk full, read-only, no display); 4 the step ran but its result
is empty or unusable (:class:`~pop3d.errors.EmptyResultError`).
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys

from .._version import __version__
from ..atomic import environment_problem
from ..errors import EnvironmentProblem, Pop3dError
from ..jsonsafe import dumps
from ..sizes import size_type  # noqa: F401  (moved to the backend; re-exported for the commands)

__all__ = ["main", "build_parser", "print_json", "size_type"]


class _OneLineParser(argparse.ArgumentParser):
    """argparse that reports a usage mistake in one line (exit 2), not the whole usage."""

    def error(self, message: str):  # noqa: D102 - argparse API
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The full parser, with every ``cmd_*`` module's sub-commands."""
    parser = _OneLineParser(
        prog="pop3d", description="Mo-cap + multi-camera video -> keypoint datasets (3D-POP method).")
    parser.add_argument("--version", action="version", version=f"pop3d {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_OneLineParser)
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("cmd_"):
            importlib.import_module(f"{__name__}.{info.name}").register(sub)
    return parser


def print_json(obj) -> None:
    """Print a JSON summary on stdout (strict JSON: numpy converted, NaN as null)."""
    print(dumps(obj))


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


class _ReaderGone:
    """``sys.stdout`` that, once its reader has left (``pop3d run SEQ | head``), drops what is printed rather
    than stopping the command half-way (a run cut after its first step would leave no templates)."""

    def __init__(self, stream) -> None:
        self._stream, self.gone = stream, False

    def write(self, text: str) -> int:
        if not self.gone:
            try:
                return self._stream.write(text)
            except BrokenPipeError:
                self._leave()
        return len(text)

    def flush(self) -> None:
        if not self.gone:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self._leave()

    def _leave(self) -> None:
        self.gone = True
        try:  # whatever the stream still holds goes nowhere when it is flushed at exit
            os.dup2(os.open(os.devnull, os.O_WRONLY), self._stream.fileno())
        except (OSError, ValueError):  # not a real file (a test's capture): nothing to redirect
            pass

    def __getattr__(self, name):
        return getattr(self._stream, name)


def main(argv=None) -> int:
    """Entry point of the ``pop3d`` command."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    stdout, sys.stdout = sys.stdout, _ReaderGone(sys.stdout)
    try:
        return _run(args)
    finally:
        sys.stdout.flush()
        sys.stdout = stdout


def _run(args) -> int:
    try:
        return int(args.func(args) or 0)
    except Pop3dError as exc:
        print(f"pop3d {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return exc.exit_code
    except BrokenPipeError:  # stderr's reader left too (`pop3d ... 2>&1 | head`): not an error
        return 0
    except OSError as exc:
        problem = environment_problem(exc, os.path.dirname(exc.filename or "") or ".")
        if problem is exc or not isinstance(problem, EnvironmentProblem):
            raise
        print(f"pop3d {args.command}: error: {_one_line(problem)}", file=sys.stderr)
        return problem.exit_code
    except KeyboardInterrupt:
        print(f"pop3d {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
