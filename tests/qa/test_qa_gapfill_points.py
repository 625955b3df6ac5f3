"""gapfill-eval removes and fills pop3d's own propagation when it exists (sub-frame sync)."""

import json
import subprocess
import sys

import pytest


def _pop3d(*args):
    return subprocess.run([sys.executable, "-m", "pop3d", *map(str, args)], capture_output=True,
                          text=True, timeout=600)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    import pop3d

    out = tmp_path_factory.mktemp("gapfill")
    return pop3d.synthesize(out, birds=1, seconds=10, seed=4, video=False, progress=False)


def test_points_source_choice(session):
    r = _pop3d("gapfill-eval", session, "--points", "workspace", "--json")
    assert r.returncode == 2 and "run `pop3d run` first" in r.stderr and "Traceback" not in r.stderr
    r = _pop3d("gapfill-eval", session, "--json")  # auto, nothing propagated yet
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["points"] == "published"
    assert _pop3d("annotate-sim", session, "--frames", 6, "--noise-px", 2, "--seed", 1).returncode == 0
    assert _pop3d("run", session).returncode == 0
    r = _pop3d("gapfill-eval", session, "--predictions", session / "Predictions", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["points"].startswith("workspace")


def test_qa_checks_the_annotations_that_export_uses(session):
    # runs after test_points_source_choice (module order): the workspace has a propagation
    r = _pop3d("qa", session, "--predictions", session / "Predictions", "--no-plots", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["points"].startswith("workspace")
    r = _pop3d("qa", session, "--predictions", session / "Predictions", "--no-plots", "--json",
               "--points", "published")
    assert json.loads(r.stdout)["points"] == "published"
