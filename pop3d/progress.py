"""Progress bars for the command line: tqdm on stderr, and only when stderr is a terminal.

A bar redrawn with ``\\r`` floods a log file or a CI log with thousands of lines,
so :func:`progress_bar` shows nothing unless its stream is a terminal, whatever
the caller asked. It takes tqdm's arguments, so a call site only changes its
import (``from ..progress import progress_bar as tqdm``).
"""

from __future__ import annotations

import sys

__all__ = ["progress_bar", "on_terminal"]


def on_terminal(stream=None) -> bool:
    """True when ``stream`` (default stderr) is an interactive terminal."""
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed file
        return False


def progress_bar(*args, disable=None, file=None, **kwargs):
    """A ``tqdm`` bar on ``file`` (default stderr), disabled unless ``file`` is a terminal.

    ``disable=True`` keeps it off on a terminal too (``--json``, ``progress=False``).
    Takes every other ``tqdm`` argument; a disabled bar still counts and iterates.
    """
    from tqdm import tqdm  # deferred: +0.09 s on `pop3d --help`

    file = sys.stderr if file is None else file
    return tqdm(*args, file=file, disable=bool(disable) or not on_terminal(file), **kwargs)
