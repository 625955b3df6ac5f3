"""pop3d must never import Qt, VTK or pyqtgraph (checked in a clean subprocess)."""

import subprocess
import sys


def test_importing_pop3d_loads_no_gui_toolkit():
    code = (
        "import sys, pkgutil, importlib, pop3d\n"
        "import pop3d.cli\n"
        "for m in pkgutil.walk_packages(pop3d.__path__, 'pop3d.'):\n"
        "    if not m.name.endswith('__main__'): importlib.import_module(m.name)\n"
        "pop3d.cli.build_parser()\n"
        "bad = sorted(n for n in sys.modules if n.split('.')[0] in "
        "('PySide6', 'PyQt5', 'PyQt6', 'shiboken6', 'vtk', 'vtkmodules', 'pyqtgraph', 'superqt'))\n"
        "print(','.join(bad))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() == "", f"GUI modules imported by pop3d: {r.stdout.strip()}"
