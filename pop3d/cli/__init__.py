"""The ``pop3d`` command line.

Sub-commands live in ``pop3d/cli/cmd_*.py``; each module defines
``register(subparsers)`` that adds its commands with ``set_defaults(func=...)``,
where ``func(args) -> int`` is the exit code. User mistakes (``Pop3dError``) are
printed as one line on stderr with exit code 2, never as a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import json
import pkgutil
import sys

from .._version import __version__
from ..errors import Pop3dError

__all__ = ["main", "build_parser", "print_json"]


def build_parser() -> argparse.ArgumentParser:
    """The full parser, with every ``cmd_*`` module's sub-commands."""
    parser = argparse.ArgumentParser(
        prog="pop3d", description="Mo-cap + multi-camera video -> keypoint datasets (3D-POP method).")
    parser.add_argument("--version", action="version", version=f"pop3d {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("cmd_"):
            importlib.import_module(f"{__name__}.{info.name}").register(sub)
    return parser


def print_json(obj) -> None:
    """Print a JSON summary on stdout (numpy scalars and paths converted)."""
    def default(o):
        if hasattr(o, "tolist"):
            return o.tolist()
        return str(o)

    print(json.dumps(obj, indent=2, default=default))


def main(argv=None) -> int:
    """Entry point of the ``pop3d`` command."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except Pop3dError as exc:
        print(f"pop3d {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"pop3d {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
