"""pop3d.qa.plots.import_matplotlib_in_background: the import runs on its own thread and is joined
before the first figure."""

import subprocess
import sys


def test_matplotlib_is_imported_in_the_background_and_joined_before_drawing():
    code = ("import sys, threading\n"
            "from pop3d.qa import plots\n"
            "assert 'matplotlib.figure' not in sys.modules\n"
            "plots.import_matplotlib_in_background()\n"
            "assert [t.name for t in plots._importing] == ['pop3d-qa-import-matplotlib']\n"
            "fig = plots._figure()\n"
            "assert plots._importing == [] and 'matplotlib.backends.backend_agg' in sys.modules\n"
            "assert not any(t.name == 'pop3d-qa-import-matplotlib' for t in threading.enumerate())\n"
            "plots.import_matplotlib_in_background()\n"
            "assert plots._importing == []\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
