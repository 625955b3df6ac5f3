"""Golden outputs of synth -> annotate-sim -> run -> qa -> export coco --no-images.

Guards the speed work of issue 15: every output file of the chain on a 20 s,
3-bird, 960x540 synthetic sequence is summarised (file list, text skeleton with
the numbers taken out, and count / sum / weighted sum / min / max of the
numbers; arrays of the ``.npz`` files the same way) and compared with
``tests/data/golden_outputs.json``, which was generated from the code before
any optimisation.  Numbers may move by at most 1e-6 (mm / px) each; text,
columns, row order and file names must stay the same.

Regenerate (only when an output change is intended, and say so in the commit)::

    POP3D_GOLDEN_UPDATE=1 python -m pytest tests/pipeline/test_golden_outputs.py
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import tempfile
from pathlib import Path

import numpy as np
import pytest

from pop3d.cli import main

GOLDEN = Path(__file__).parents[1] / "data" / "golden_outputs.json"
#: length of the folder path the golden file was generated in: paths are replaced by
#: ``<ROOT>`` in text, but they still set the length of the npz's provenance string (its
#: dtype) and so the npz's size that later fingerprints record; the chain runs in a
#: folder of this length so those match whatever pytest's temporary folder is.
ROOT_LENGTH = 57
TOL = 1e-6  # per number, mm or px
# Keys whose values change from run to run (time stamps, durations, file times,
# hashes of zip containers, interpreter details): dropped before summarising.
VOLATILE = {"created", "command", "software", "python", "seconds", "mtime_ns", "sha256",
            "timings", "elapsed_s", "wall_s"}
NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|\bnan\b|\binf\b")


def _clean(obj):
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items() if k not in VOLATILE}
    if isinstance(obj, list):
        return [_clean(v) for v in obj]
    return obj


def _numbers(values: np.ndarray) -> dict:
    """Count, NaN count, sum, index-weighted sum, |sum|, min, max of numbers."""
    x = np.asarray(values, dtype=np.float64).ravel()
    finite = np.isfinite(x)
    v = x[finite]
    w = 1.0 + (np.flatnonzero(finite) % 7)
    return {"n": int(x.size), "n_nonfinite": int(x.size - v.size),
            "sum": float(v.sum()), "wsum": float((v * w).sum()), "abssum": float(np.abs(v).sum()),
            "min": float(v.min()) if v.size else None, "max": float(v.max()) if v.size else None}


def _text_summary(text: str, root: str) -> dict:
    text = text.replace(root, "<ROOT>")
    nums = [float(m) for m in NUMBER.findall(text)]
    skeleton = NUMBER.sub("#", text)
    first_line = skeleton.split("\n", 1)[0]
    return {"skeleton_sha256": hashlib.sha256(skeleton.encode()).hexdigest(),
            "lines": text.count("\n"), "first_line": first_line[:2000],
            "numbers": _numbers(np.array(nums))}


def _json_text(path: Path) -> str:
    return json.dumps(_clean(json.loads(path.read_text())), sort_keys=True, indent=0)


def _npz_summary(path: Path, root: str) -> dict:
    out = {}
    with np.load(path, allow_pickle=False) as z:
        for key in sorted(z.files):
            a = z[key]
            entry = {"shape": list(a.shape), "dtype": a.dtype.str}
            if a.dtype.kind in "US":
                text = "\n".join(str(s) for s in a.ravel())
                if text.startswith("{"):
                    text = json.dumps(_clean(json.loads(text)), sort_keys=True, indent=0)
                entry.update(_text_summary(text, root))
            else:
                entry["numbers"] = _numbers(a)
            out[key] = entry
    return out


def summarise(folders: dict[str, Path], root: Path) -> dict:
    """Summary of every file under ``folders`` (name -> folder), paths relative."""
    summary = {}
    for label, folder in folders.items():
        for path in sorted(p for p in folder.rglob("*") if p.is_file()):
            rel = f"{label}/{path.relative_to(folder).as_posix()}"
            if path.suffix == ".npz":
                summary[rel] = {"npz": _npz_summary(path, str(root))}
            elif path.suffix == ".png":
                summary[rel] = {"png": True}
            elif path.suffix == ".json":
                summary[rel] = _text_summary(_json_text(path), str(root))
            else:
                summary[rel] = _text_summary(path.read_text(errors="replace"), str(root))
    return summary


def run_chain(tmp: Path) -> dict:
    root = tmp / "root"
    assert main(["synth", str(root), "--birds", "3", "--seconds", "20", "--no-video",
                 "--resolution", "960x540", "--no-progress", "--seed", "7"]) == 0
    seq = next(root.glob("Pigeon*/Sequence*"))
    assert main(["annotate-sim", str(seq)]) == 0
    assert main(["run", str(seq)]) == 0
    assert main(["qa", str(seq)]) == 0
    coco = tmp / "coco"
    assert main(["export", str(seq), "--format", "coco", "--no-images", "--out", str(coco)]) == 0
    return summarise({"workspace": seq / "POP3DAP_Data", "coco": coco}, tmp)


def _close(a, b, n: int) -> bool:
    if a is None or b is None:
        return a is b
    return math.isclose(a, b, rel_tol=1e-12, abs_tol=TOL * max(n, 1) * 7)


def compare(got: dict, want: dict, where: str = "") -> list[str]:
    """Differences between two summaries (empty list: same outputs)."""
    problems = []
    if isinstance(want, dict) and "sum" in want and "n" in want:
        if got.get("n") != want["n"] or got.get("n_nonfinite") != want["n_nonfinite"]:
            return [f"{where}: {got.get('n')}/{got.get('n_nonfinite')} numbers/non-finite, "
                    f"golden {want['n']}/{want['n_nonfinite']}"]
        for key in ("sum", "wsum", "abssum"):
            if not _close(got[key], want[key], want["n"]):
                problems.append(f"{where}.{key}: {got[key]!r} != golden {want[key]!r}")
        for key in ("min", "max"):
            if not _close(got[key], want[key], 1):
                problems.append(f"{where}.{key}: {got[key]!r} != golden {want[key]!r}")
        return problems
    if isinstance(want, dict):
        if set(got) != set(want):
            return [f"{where}: keys {sorted(set(got) ^ set(want))} differ"]
        for key in want:
            problems += compare(got[key], want[key], f"{where}/{key}")
        return problems
    if got != want:
        problems.append(f"{where}: {str(got)[:200]!r} != golden {str(want)[:200]!r}")
    return problems


def _root_of_golden_length(tmp_path: Path) -> Path:
    """A new folder whose absolute path has :data:`ROOT_LENGTH` characters."""
    base = tmp_path if len(str(tmp_path)) <= ROOT_LENGTH - 2 else Path(tempfile.mkdtemp(prefix="g", dir="/tmp"))
    folder = base / ("g" * (ROOT_LENGTH - len(str(base)) - 1))
    folder.mkdir()
    assert len(str(folder)) == ROOT_LENGTH, folder
    return folder


def test_outputs_match_golden(tmp_path):
    got = run_chain(_root_of_golden_length(tmp_path))
    if os.environ.get("POP3D_GOLDEN_UPDATE"):
        GOLDEN.write_text(json.dumps(got, indent=1, sort_keys=True) + "\n")
        pytest.skip(f"golden outputs written to {GOLDEN}")
    want = json.loads(GOLDEN.read_text())
    problems = compare(got, want)
    assert not problems, "outputs changed:\n" + "\n".join(problems[:40])


def test_compare_catches_a_small_change():
    want = {"f": _text_summary("a,b\n1.0,2.0\n", "/x")}
    assert compare(want, want) == []
    moved = {"f": _text_summary("a,b\n1.0,2.001\n", "/x")}
    assert compare(moved, want)
    renamed = {"f": _text_summary("a,c\n1.0,2.0\n", "/x")}
    assert compare(renamed, want)
    assert compare({"g": want["f"]}, want)
