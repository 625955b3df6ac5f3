"""Three-way merge of keyed rows: what a compare-and-swap save does when the file changed on disk.

A save compares the file with what was loaded (its fingerprint). When another
process (the CLI, a batch, a second app) changed it meanwhile, the rows are merged:
a row changed on one side only takes that side's value; a row changed on both sides
to different values is a conflict, and the save is refused listing them.
"""

from __future__ import annotations

__all__ = ["merge_rows"]

_GONE = object()


def merge_rows(base: dict, mine: dict, theirs: dict) -> tuple[dict, list]:
    """Merge two edits of one table.

    Parameters
    ----------
    base : dict key -> value, the rows as loaded
    mine : dict key -> value, the rows now in memory
    theirs : dict key -> value, the rows now on disk

    Returns
    -------
    merged : dict key -> value
    conflicts : list of keys changed on both sides to different values (sorted by repr)
    """
    merged, conflicts = {}, []
    for key in set(base) | set(mine) | set(theirs):
        b, m, t = base.get(key, _GONE), mine.get(key, _GONE), theirs.get(key, _GONE)
        if m == b:
            v = t
        elif t == b or t == m:
            v = m
        else:
            conflicts.append(key)
            v = m
        if v is not _GONE:
            merged[key] = v
    return merged, sorted(conflicts, key=repr)
