"""Read a large JSON object a value at a time: the items of its big lists one by one.

The COCO merge of ``pop3d batch`` (:mod:`pop3d.export.shards`) copies each shard's
``images`` and ``annotations`` into the merged file; a 36,000-frame, 10-bird shard's
``annotations.json`` is about 1.4 million annotations, some 1.5 GB as Python objects when
parsed whole. Here the file is read in blocks and each item decoded alone with the standard
library's own decoder (:meth:`json.JSONDecoder.raw_decode`), so an item is exactly what
``json.loads`` of the whole document holds (same types, same key order), and only one item
and one block are in memory at a time.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Iterator

from ..errors import Pop3dError

__all__ = ["object_head", "list_items"]

_SPACE = re.compile(r"[ \t\n\r]*")
#: characters past a decoded value that must be in the block (longer than any JSON number written)
_LOOKAHEAD = 4096


class _Reader:
    """A JSON text read in blocks of ``block`` characters, decoded a value at a time."""

    def __init__(self, fh, block: int = 1 << 22):
        self.fh, self.block = fh, block
        self.buf, self.pos = "", 0
        self.decoder = json.JSONDecoder()

    def _more(self) -> bool:
        """Append a block (dropping what was consumed); False at the end of the file."""
        text = self.fh.read(self.block)
        if not text:
            return False
        self.buf, self.pos = self.buf[self.pos:] + text, 0
        return True

    def peek(self) -> str:
        """The next character that is not white space ('' at the end)."""
        while True:
            space = _SPACE.match(self.buf, self.pos)          # always matches (maybe empty)
            self.pos = space.end() if space else self.pos
            if self.pos < len(self.buf) or not self._more():
                return self.buf[self.pos:self.pos + 1]

    def expect(self, chars: str) -> str:
        c = self.peek()
        if not c or c not in chars:
            raise ValueError(f"expected one of {chars!r}, found {c or 'the end of the file'!r}")
        self.pos += 1
        return c

    def value(self):
        """The next JSON value.

        A value that ends within :data:`_LOOKAHEAD` characters of the block's end is decoded
        again with the next block appended: a number cut by the block (``12`` of ``125``,
        ``1.5`` of ``1.5e3``) decodes without error as a shorter one.
        """
        self.peek()
        while True:
            try:
                v, end = self.decoder.raw_decode(self.buf, self.pos)
            except ValueError:
                if self._more():
                    continue
                raise
            if len(self.buf) - end < _LOOKAHEAD and self._more():
                continue
            self.pos = end
            return v

    def skip(self) -> None:
        """Read past the next value (a list item by item)."""
        if self.peek() == "[":
            for _ in self.items():
                pass
        else:
            self.value()

    def keys(self) -> Iterator[str]:
        """The keys of the object that starts here; the caller reads each one's value."""
        self.expect("{")
        if self.peek() == "}":
            self.pos += 1
            return
        while True:
            key = self.value()
            if not isinstance(key, str):
                raise ValueError(f"an object key must be a string, found {key!r}")
            self.expect(":")
            yield key
            if self.expect(",}") == "}":
                return

    def items(self) -> Iterator:
        """The items of the list that starts here."""
        self.expect("[")
        if self.peek() == "]":
            self.pos += 1
            return
        while True:
            yield self.value()
            if self.expect(",]") == "]":
                return


def _fail(path: Path, exc: Exception) -> Pop3dError:
    return Pop3dError(f"{path}: unreadable shard file ({type(exc).__name__}: {exc}); rerun the batch "
                      "with --force")


def object_head(path, lists=("images", "annotations")) -> tuple[list[str], dict]:
    """(keys of the file's top-level object in order, values of the keys not in ``lists``).

    The ``lists`` are read item by item and dropped.

    Raises
    ------
    Pop3dError
        Naming the file: unreadable, not a JSON object, or not valid JSON.
    """
    path = Path(path)
    keys, values = [], {}
    try:
        with open(path, encoding="utf-8") as fh:
            r = _Reader(fh)
            for key in r.keys():
                keys.append(key)
                if key in lists:
                    r.skip()
                else:
                    values[key] = r.value()
    except (OSError, ValueError) as exc:
        raise _fail(path, exc) from None
    return keys, values


def list_items(path, key: str) -> Iterator:
    """The items of the list ``key`` of the file's top-level object, one at a time (none without it).

    Raises
    ------
    Pop3dError
        Naming the file, as :func:`object_head`; also when ``key`` is not a list.
    """
    path = Path(path)
    try:
        with open(path, encoding="utf-8") as fh:
            r = _Reader(fh)
            for k in r.keys():
                if k != key:
                    r.skip()
                    continue
                if r.peek() != "[":
                    raise ValueError(f"{key!r} is not a list")
                yield from r.items()
                return
    except (OSError, ValueError) as exc:
        raise _fail(path, exc) from None
