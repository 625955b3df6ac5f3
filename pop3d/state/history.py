"""Undo history of data edits, with no Qt: the CLI, tests and the GUI share it.

A command is any object with ``text`` (shown as "Undo <text>"), ``redo()`` (apply)
and ``undo()`` (revert); it holds references to what it edits and remembers what
it replaced. Optionally ``merge_key`` (hashable or None) and ``merge(other) -> bool``
let a stream of commands of one gesture (a drag) fold into one undo step:
a pushed command whose ``merge_key`` equals the top command's is applied and then
offered to the top's ``merge``; if that returns True it is not stacked.

``History.changed`` (psygnal) fires after every push, undo, redo, clean-mark
change or clear, so menus update without polling.

Observers (:meth:`History.observe`) see every step *before* it is applied and
again after: ``observer(stage, event, payload)`` with ``stage`` ``"before"`` or
``"after"`` and ``event`` one of ``push`` (payload: the command), ``undo`` /
``redo`` (the command about to be undone / redone), ``group_begin`` (the text),
``group_end`` / ``group_abort`` (the Group), ``seal``, ``clear``. The edit
journal (:mod:`pop3d.review.journal`) is such an observer: it writes each step
to disk before the History applies it. An observer that raises in ``before``
stops the step (nothing is applied).
"""

from __future__ import annotations

import contextlib
from typing import Protocol, runtime_checkable

from psygnal import Signal

__all__ = ["Command", "History", "Group"]


@runtime_checkable
class Command(Protocol):
    """What :class:`History` needs from a command."""

    text: str

    def redo(self) -> None:
        """Apply (again)."""

    def undo(self) -> None:
        """Revert."""


class Group:
    """Several commands applied, undone and redone as one step."""

    merge_key = None

    def __init__(self, text: str, commands=None):
        self.text = text
        self.commands = list(commands or [])

    def redo(self) -> None:
        """Redo every command in order."""
        for c in self.commands:
            c.redo()

    def undo(self) -> None:
        """Undo every command in reverse order."""
        for c in reversed(self.commands):
            c.undo()


class History:
    """A linear undo/redo stack.

    Parameters
    ----------
    limit : int, optional
        Keep at most this many undo steps (oldest dropped first).
    """

    changed = Signal()

    def __init__(self, limit: int | None = None):
        self._undo: list = []
        self._redo: list = []
        self._limit = limit
        self._clean_index: int | None = 0
        self._group: Group | None = None
        self._sealed = False
        self._observers: list = []

    # ----- observers ---------------------------------------------------------
    def observe(self, observer) -> None:
        """Call ``observer(stage, event, payload)`` around every step (see the module docstring)."""
        self._observers.append(observer)

    def unobserve(self, observer) -> None:
        """Stop calling ``observer``."""
        if observer in self._observers:
            self._observers.remove(observer)

    def _notify(self, stage: str, event: str, payload=None) -> None:
        for obs in list(self._observers):
            obs(stage, event, payload)

    @property
    def in_group(self) -> bool:
        """True inside :meth:`group`."""
        return self._group is not None

    @property
    def top(self):
        """The command the next undo reverts (None when none)."""
        return self._undo[-1] if self._undo else None

    # ----- queries -----------------------------------------------------------
    @property
    def can_undo(self) -> bool:
        """Something to undo."""
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        """Something to redo."""
        return bool(self._redo)

    @property
    def undo_text(self) -> str:
        """Text of the next undo step ("" when none)."""
        return self._undo[-1].text if self._undo else ""

    @property
    def redo_text(self) -> str:
        """Text of the next redo step ("" when none)."""
        return self._redo[-1].text if self._redo else ""

    @property
    def is_clean(self) -> bool:
        """True when the data equals what was last marked clean (saved)."""
        return self._clean_index == len(self._undo)

    def __len__(self) -> int:
        return len(self._undo)

    # ----- edits -------------------------------------------------------------
    def push(self, cmd) -> None:
        """Apply ``cmd`` and put it on the undo stack (clears the redo stack).

        If ``cmd.redo()`` raises, nothing is stacked and the error propagates.
        """
        self._notify("before", "push", cmd)
        cmd.redo()
        if self._group is not None:
            self._group.commands.append(cmd)
            self._notify("after", "push", cmd)
            return
        self._stack(cmd)
        self._notify("after", "push", cmd)
        self.changed.emit()

    def _stack(self, cmd) -> None:
        if self._redo:
            if self._clean_index is not None and self._clean_index > len(self._undo):
                self._clean_index = None  # the saved state can no longer be reached
            self._redo.clear()
        top = self._undo[-1] if self._undo else None
        key = getattr(cmd, "merge_key", None)
        if (top is not None and key is not None and not self._sealed and getattr(top, "merge_key", None) == key
                and self._clean_index != len(self._undo) and hasattr(top, "merge") and top.merge(cmd)):
            return
        self._sealed = False
        self._undo.append(cmd)
        if self._limit is not None and len(self._undo) > self._limit:
            self._undo.pop(0)
            self._clean_index = None if self._clean_index in (None, 0) else self._clean_index - 1

    def seal(self) -> None:
        """End the current gesture: the next push never merges into the top command."""
        if not self._sealed:
            self._notify("before", "seal")
        self._sealed = True

    @contextlib.contextmanager
    def group(self, text: str):
        """Fold every push inside the block into one step; roll back if the block raises."""
        if self._group is not None:  # nested: join the outer group
            yield self._group
            return
        self._notify("before", "group_begin", text)
        self._group = grp = Group(text)
        try:
            yield grp
        except BaseException:
            self._group = None
            self._notify("before", "group_abort", grp)
            grp.undo()
            raise
        self._notify("before", "group_end", grp)
        self._group = None
        if grp.commands:
            self._sealed = True
            self._stack(grp)
            self._sealed = True
            self._notify("after", "group_end", grp)
            self.changed.emit()

    def undo(self) -> bool:
        """Undo one step; False when there is nothing to undo."""
        if not self._undo:
            return False
        self._notify("before", "undo", self._undo[-1])
        cmd = self._undo.pop()
        cmd.undo()
        self._redo.append(cmd)
        self._notify("after", "undo", cmd)
        self._sealed = True
        self.changed.emit()
        return True

    def redo(self) -> bool:
        """Redo one step; False when there is nothing to redo."""
        if not self._redo:
            return False
        self._notify("before", "redo", self._redo[-1])
        cmd = self._redo.pop()
        cmd.redo()
        self._undo.append(cmd)
        self._notify("after", "redo", cmd)
        self._sealed = True
        self.changed.emit()
        return True

    def set_clean(self) -> None:
        """Mark the current state as saved."""
        self._clean_index = len(self._undo)
        self._sealed = True
        self.changed.emit()

    def clear(self) -> None:
        """Forget every step (the data stays as it is, and counts as clean)."""
        self._notify("before", "clear")
        self._undo.clear()
        self._redo.clear()
        self._clean_index = 0
        self.changed.emit()
