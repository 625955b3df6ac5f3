#!/usr/bin/env bash
# Run the whole test suite headless: a virtual X server (Xvfb) with Qt's xcb
# platform and Mesa llvmpipe GL, so the VTK panel really renders. GL-dependent
# tests fail (not skip) here because REQUIRE_VTK_GL=1.
set -euo pipefail
cd "$(dirname "$0")/.."
unset QT_QPA_PLATFORM  # never mix Xvfb with the offscreen platform
export REQUIRE_VTK_GL=1
export MPLBACKEND=Agg
exec xvfb-run -a -s "-screen 0 1920x1080x24" .venv/bin/python -m pytest "$@"
