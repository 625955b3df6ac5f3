#!/usr/bin/env bash
# Static checks, run by CI before the tests: the import contracts (import-linter, in
# pyproject.toml), ruff, and mypy on pop3d/ against its recorded baseline (which only shrinks).
set -euo pipefail
cd "$(dirname "$0")/.."
.venv/bin/lint-imports
.venv/bin/ruff check .
.venv/bin/python scripts/mypy_baseline.py
