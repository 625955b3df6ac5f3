"""Which mo-cap columns belong to the sync object (the LED wand or board that sync video and mo-cap)."""

from __future__ import annotations

from pop3d.errors import Pop3dError

__all__ = ["sync_columns"]


def sync_columns(labels, name: str) -> list[int]:
    """Columns of the sync object's markers (``NAME:marker`` or ``NAME_marker``).

    Raises :class:`~pop3d.errors.Pop3dError` naming the subjects in the file when there are none.
    """
    cols = [i for i, lab in enumerate(labels) if lab.startswith(name + ":") or lab.startswith(name + "_")]
    if not cols:
        subjects = sorted({lab.split(":")[0] if ":" in lab else lab.rsplit("_", 1)[0] for lab in labels})
        raise Pop3dError(f"no markers of sync object {name!r}; subjects in the file: {', '.join(subjects)}")
    return cols
