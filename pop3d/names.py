"""Names that become paths: bird, camera, sequence, body-part and mo-cap labels.

Every name read from a data file that pop3d later uses as (part of) a file name is
checked here, at the reader, and every writer resolves its target inside its root
with :func:`inside_root`. A real identifier such as ``452_0107`` or ``Cam1`` is
valid; ``../x``, ``a/b``, absolute paths, control characters and names longer than
a file system allows are refused with a one-line :class:`~pop3d.errors.FormatError`.
"""

from __future__ import annotations

import os
import re
import unicodedata
from pathlib import Path

from .errors import FormatError, Pop3dError

__all__ = ["MAX_NAME_LENGTH", "camera_name", "check_name", "is_safe_name", "inside_root"]

#: Longest accepted name, in UTF-8 bytes. File systems allow 255 bytes per component;
#: pop3d adds prefixes and suffixes (``<trial>-<camera>-<name>.csv``), so keep room.
MAX_NAME_LENGTH = 100

_ALLOWED = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.+\- ]*$")
_RESERVED = {"CON", "PRN", "AUX", "NUL", *(f"COM{i}" for i in range(10)), *(f"LPT{i}" for i in range(10))}


def _problem(name) -> str | None:
    if not isinstance(name, str):
        return f"must be text, not {type(name).__name__}"
    if not name:
        return "is empty"
    if len(name.encode("utf-8", "surrogatepass")) > MAX_NAME_LENGTH:
        return f"is longer than {MAX_NAME_LENGTH} bytes ({len(name)} characters)"
    if name != name.strip():
        return "starts or ends with white space"
    if any(unicodedata.category(ch).startswith("C") for ch in name):
        return "contains a control or unassigned character"
    if name in (".", "..") or "/" in name or "\\" in name or ":" in name:
        return "contains a path separator or is a relative path ('..', '/', '\\', ':')"
    if not _ALLOWED.match(name):
        return "may contain only letters, digits, '_', '-', '.', '+' and spaces, and start with a letter, digit or '_'"
    if name.split(".")[0].upper() in _RESERVED:
        return "is a reserved device name"
    return None


def is_safe_name(name) -> bool:
    """Whether ``name`` can be used as one path component (see :func:`check_name`)."""
    return _problem(name) is None


def check_name(name, kind: str, where=None, line: int | None = None, column=None) -> str:
    """Return ``name`` if it is a safe single path component, else raise.

    Parameters
    ----------
    name : str
        The name as read (bird ID, camera, sequence, body part, mo-cap label).
    kind : str
        What it names, for the message (``"bird"``, ``"camera"``...).
    where : str or Path, optional
        The file it was read from; ``line``/``column`` locate it there.

    Raises
    ------
    FormatError
        Naming the file, line or field, the offending name and the rule.
    """
    problem = _problem(name)
    if problem is not None:
        raise FormatError(where, f"{kind} name {name!r} {problem}", line=line, column=column)
    return name


def inside_root(root: str | Path, *parts, follow_symlinks: bool = False) -> Path:
    """``root / parts...`` after checking that it stays inside ``root``.

    The target is resolved (``..`` collapsed, and symbolic links followed for every
    component that exists); it must be ``root`` itself or below it. A symbolic link
    that points out of ``root`` is refused, so a writer never follows one out.

    Parameters
    ----------
    root : str or Path
        The folder a writer owns (a workspace, an export folder).
    parts : str or Path
        Components below it; they may contain ``/`` (relative sub-paths).

    Raises
    ------
    Pop3dError
        When the target would be outside ``root``.
    """
    root_p = Path(root)
    target = root_p.joinpath(*[str(p) for p in parts])
    if any(Path(str(p)).is_absolute() for p in parts):
        raise Pop3dError(f"{target}: refusing to write outside {root_p} (absolute path)")
    real_root = Path(os.path.realpath(root_p))
    real_target = Path(os.path.realpath(target))
    if real_target != real_root and real_root not in real_target.parents:
        raise Pop3dError(f"{target}: refusing to write outside {root_p}"
                         + (" (a symbolic link points out of it)" if ".." not in target.parts else ""))
    return target


_CAM_IN_PATH = re.compile(r"(?i)(?:^|[^a-z0-9])cam(?:era)?[ _-]?0*(\d+)(?![0-9])")


def camera_name(name: str | None, source) -> str:
    """The camera a board source belongs to: ``name`` if given, else ``CamN`` read from the path.

    The nearest path component naming a camera wins (``board/Cam2/``, ``T-Cam2.mp4``,
    ``camera_3``). Raises Pop3dError when neither gives one: defaulting every camera
    to Cam1 made the calibrations of a rig overwrite each other.
    """
    if name is not None:
        return check_name(name, "camera", "--name")
    parts = Path(source).parts
    for part in reversed(parts):
        stem = Path(part).stem if part == parts[-1] else part
        m = _CAM_IN_PATH.search(stem)
        if m and int(m.group(1)) > 0:
            return f"Cam{int(m.group(1))}"
    raise Pop3dError(f"{source}: the path names no camera (such as board/Cam2/ or T-Cam2.mp4); "
                     "pass --name CamN")
