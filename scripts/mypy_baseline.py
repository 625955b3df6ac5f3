"""Run mypy on pop3d/ and compare its errors with the recorded baseline, which may only shrink.

The baseline (``.ci/mypy-baseline.json``) counts errors per (file, error code). A count above
its baseline, or an error in a file or code the baseline does not list, fails the check; a
count below it is reported so that the baseline can be lowered with ``--update``.

    .venv/bin/python scripts/mypy_baseline.py            # check (CI)
    .venv/bin/python scripts/mypy_baseline.py --update   # record the current counts
"""

from __future__ import annotations

import argparse
import collections
import json
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BASELINE = ROOT / ".ci" / "mypy-baseline.json"
LINE = re.compile(r"^(?P<file>[^:]+):\d+: error: .*\[(?P<code>[a-z0-9-]+)\]$")


def current_errors() -> collections.Counter:
    """Count mypy's errors on pop3d/ per ``"file [code]"``."""
    proc = subprocess.run([sys.executable, "-m", "mypy", "pop3d", "--ignore-missing-imports",
                           "--no-error-summary", "--no-color-output"],
                          cwd=ROOT, capture_output=True, text=True)
    if proc.returncode not in (0, 1) or proc.stderr.strip():
        sys.exit(f"mypy did not run: {proc.stderr.strip() or proc.returncode}")
    counts: collections.Counter = collections.Counter()
    for line in proc.stdout.splitlines():
        m = LINE.match(line.strip())
        if m:
            counts[f"{m['file']} [{m['code']}]"] += 1
    return counts


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--update", action="store_true", help="record the current counts as the baseline")
    args = ap.parse_args()
    now = current_errors()
    if args.update:
        BASELINE.write_text(json.dumps(dict(sorted(now.items())), indent=1) + "\n")
        print(f"mypy baseline: {sum(now.values())} errors recorded in {BASELINE.relative_to(ROOT)}")
        return 0
    base = json.loads(BASELINE.read_text())
    worse = {k: (v, base.get(k, 0)) for k, v in now.items() if v > base.get(k, 0)}
    better = sum(max(0, v - now.get(k, 0)) for k, v in base.items())
    for key, (n, b) in sorted(worse.items()):
        print(f"mypy: {key}: {n} errors, baseline {b}")
    total = sum(now.values())
    print(f"mypy: {total} errors on pop3d/ (baseline {sum(base.values())}"
          + (f"; {better} fixed: lower the baseline with --update" if better else "") + ")")
    return 1 if worse else 0


if __name__ == "__main__":
    sys.exit(main())
