"""Mutations of valid files, for testing that readers are total (tests and benchmarks).

A mutation is a tuple ``(kind, position, argument)``; positions wrap around the data's
length, so any integer is valid. :func:`random_mutations` draws them from a
``random.Random``; the hypothesis tests draw the same kinds from strategies.
"""

from __future__ import annotations

import random

__all__ = ["KINDS", "JUNK", "NUMBERS", "mutate", "random_mutations"]

#: Characters that break naive parsers: separators, BOM, NUL, lone surrogate, non-BMP.
JUNK = "\u2028\u2029\x00\ufeff\x0c\x1c\r\n,;:=\"'[]{}#\\/. \ud800\uffff\u00e9\U0001f426"
#: Replacements for a number: huge, negative, non-finite, not quite numbers.
NUMBERS = (b"99999999", b"1e309", b"-1", b"nan", b"inf", b"-inf", b"1e400", b"0.5", b"-0",
           b"18446744073709551617", b"9" * 400, b"1_000", b"0x10", b"NaN", b"true", b"null")
KINDS = ("flip", "cut", "insert", "text", "number", "dup-line", "drop-line")


def mutate(data: bytes, ops) -> bytes:
    """``data`` with each mutation of ``ops`` applied in turn."""
    buf = bytearray(data)
    for op in ops:
        kind, pos = op[0], op[1] % max(len(buf), 1)
        if kind == "flip" and buf:
            buf[pos] ^= (op[2] % 255) + 1
        elif kind == "cut":
            del buf[pos:]
        elif kind == "insert":
            buf[pos:pos] = op[2]
        elif kind == "text":
            buf[pos:pos] = op[2].encode("utf-8", "surrogatepass")
        elif kind == "number":
            end = pos
            while end < len(buf) and chr(buf[end]) in "0123456789.-e":
                end += 1
            buf[pos:end] = op[2]
        elif kind in ("dup-line", "drop-line"):
            lines = bytes(buf).split(b"\n")
            i = pos % len(lines)
            if kind == "dup-line":
                lines.insert(i, lines[i])
            else:
                del lines[i]
            buf = bytearray(b"\n".join(lines))
    return bytes(buf)


def random_mutations(rng: random.Random, max_ops: int = 4) -> list[tuple]:
    """1 to ``max_ops`` random mutations."""
    ops = []
    for _ in range(rng.randint(1, max_ops)):
        kind, pos = rng.choice(KINDS), rng.randrange(1 << 20)
        if kind == "flip":
            ops.append((kind, pos, rng.randrange(255)))
        elif kind == "insert":
            ops.append((kind, pos, bytes(rng.randrange(256) for _ in range(rng.randint(1, 8)))))
        elif kind == "text":
            ops.append((kind, pos, "".join(rng.choice(JUNK) for _ in range(rng.randint(1, 6)))))
        elif kind == "number":
            ops.append((kind, pos, rng.choice(NUMBERS)))
        else:
            ops.append((kind, pos))
    return ops
