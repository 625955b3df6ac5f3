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
import math
import os
import pkgutil
import sys

from .._version import __version__
from ..errors import Pop3dError

__all__ = ["main", "build_parser", "print_json", "size_type"]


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


def size_type(text: str) -> tuple[int, int]:
    """argparse ``type=`` for image/window sizes written ``WxH`` (e.g. ``960x540``)."""
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH (e.g. 960x540), got {text!r}") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"sizes must be positive, got {text!r}")
    return w, h


def _plain(o):
    """JSON-ready copy: numpy values to Python, NaN/inf to null (strict JSON), paths to str."""
    if isinstance(o, dict):
        return {str(k): _plain(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_plain(v) for v in o]
    if hasattr(o, "tolist"):
        return _plain(o.tolist())
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if o is None or isinstance(o, (bool, int, str)):
        return o
    return str(o)


def print_json(obj) -> None:
    """Print a JSON summary on stdout (strict JSON: numpy converted, NaN as null)."""
    print(json.dumps(_plain(obj), indent=2, allow_nan=False))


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
    except BrokenPipeError:  # e.g. `pop3d ... --json | head`: the reader left, not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
