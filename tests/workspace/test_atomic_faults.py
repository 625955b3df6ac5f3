"""Disk full and read-only folders: exit 3 in one line, no .tmp files, no mixed outputs.

CI runs as root, where ``chmod`` cannot make a folder read-only, so ENOSPC and EROFS
are injected at the atomic writer (:func:`pop3d.atomic.inject_fault`).
"""

import errno
import shutil

import numpy as np
import pytest

import pop3d
from pop3d.atomic import inject_fault
from pop3d.cli import main
from pop3d.errors import EnvironmentProblem
from pop3d.io.pipeline_files import write_raw_tracking
from pop3d.mocap import MocapData

from pop3d.synth.builder import small_sequence

SYNTH = ["--birds", "1", "--seconds", "2", "--resolution", "960x540", "--no-video", "--no-progress"]


def _snapshot(root):
    return {str(p.relative_to(root)): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def _tmp_files(root):
    return [p for p in root.rglob("*") if p.name.endswith(".tmp")]


def _one_error_line(err: str, command: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.startswith(f"pop3d {command}: error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize("code, what", [(errno.ENOSPC, "the disk is full"),
                                        (errno.EROFS, "read-only file system")])
@pytest.mark.parametrize("after", [0, 7, 29])
def test_write_sequence_commits_all_or_nothing(tmp_path, code, what, after):
    old = small_sequence(n_frames=4)
    pop3d.write_sequence(old, tmp_path)
    before = _snapshot(tmp_path)
    new = small_sequence(n_frames=4, seed=5)
    with inject_fault(code, after=after), pytest.raises(EnvironmentProblem) as e:
        pop3d.write_sequence(new, tmp_path)
    msg = str(e.value)
    assert e.value.exit_code == 3 and "\n" not in msg
    assert what in msg and "--workspace DIR" in msg and str(tmp_path) in msg
    assert _snapshot(tmp_path) == before  # the previous files, every one of them
    assert _tmp_files(tmp_path) == []
    pop3d.write_sequence(new, tmp_path)  # and the next try works
    assert np.allclose(pop3d.read_sequence(tmp_path).points3d, new.points3d, equal_nan=True)


def test_fault_at_the_commit_record_leaves_no_tmp_files(tmp_path):
    n_files = 4 * 7 + 2  # per camera 3 pickles + 4 tables, the sidecar and the metadata
    with inject_fault(errno.ENOSPC, after=n_files), pytest.raises(EnvironmentProblem):
        pop3d.write_sequence(small_sequence(n_frames=3), tmp_path)
    assert _tmp_files(tmp_path) == []


@pytest.mark.parametrize("after", [0, 3, 31])
def test_synth_on_a_full_disk_exits_3_in_one_line(tmp_path, capsys, after):
    with inject_fault(errno.ENOSPC, after=after):
        rc = main(["synth", str(tmp_path / "out"), *SYNTH])
    assert rc == 3
    line = _one_error_line(capsys.readouterr().err, "synth")
    assert "the disk is full" in line and "--workspace DIR" in line and str(tmp_path / "out") in line
    assert _tmp_files(tmp_path) == []
    # the published layout was committed as one set: all of its calibration or none
    assert len(list(tmp_path.rglob("CalibrationInfo/*.p"))) in (0, 12)


@pytest.fixture(scope="module")
def annotated(tmp_path_factory):
    root = tmp_path_factory.mktemp("faults") / "data"
    assert main(["synth", str(root), *SYNTH, "--seed", "4"]) == 0
    seq = next(root.glob("Pigeon01/Sequence*"))
    assert main(["annotate-sim", str(seq)]) == 0
    return root


@pytest.mark.parametrize("code, what, after", [(errno.EROFS, "read-only file system", 0),
                                               (errno.ENOSPC, "the disk is full", 5),
                                               (errno.EROFS, "read-only file system", 10)])
def test_run_on_a_read_only_or_full_disk_exits_3_in_one_line(annotated, tmp_path, capsys, code,
                                                             what, after):
    root = tmp_path / "data"
    shutil.copytree(annotated, root)
    seq = next(root.glob("Pigeon01/Sequence*"))
    capsys.readouterr()
    with inject_fault(code, after=after):
        rc = main(["run", str(seq)])
    assert rc == 3
    line = _one_error_line(capsys.readouterr().err, "run")
    assert what in line and "--workspace DIR" in line and str(seq / "POP3DAP_Data") in line
    assert _tmp_files(root) == []
    assert main(["run", str(seq)]) == 0  # nothing left behind blocks the next run


def test_import_mocap_on_a_full_disk_exits_3(tmp_path, capsys):
    m = MocapData(["452_0107_hd1"], np.zeros((5, 1, 3)), np.arange(1, 6))
    src = write_raw_tracking(tmp_path / "src" / "Raw3DTrackingData.csv", m)
    with inject_fault(errno.ENOSPC):
        rc = main(["import-mocap", str(src), "--out", str(tmp_path / "out" / "Raw3DTrackingData.csv")])
    assert rc == 3
    assert "--workspace DIR" in _one_error_line(capsys.readouterr().err, "import-mocap")
    assert _tmp_files(tmp_path) == [] and not (tmp_path / "out" / "Raw3DTrackingData.csv").exists()


def test_video_index_is_kept_in_memory_when_no_sidecar_can_be_written(tmp_path, monkeypatch):
    from pop3d.video.index import load_index, sidecar_path
    from pop3d.video.testvideo import write_test_video

    monkeypatch.setenv("POP3D_CACHE_DIR", str(tmp_path / "cache"))
    video = write_test_video(tmp_path / "v.mp4", 6, (64, 48), gop=3)
    with inject_fault(errno.EROFS):  # video folder and cache folder both read-only
        assert load_index(video).n_frames == 6
    assert not sidecar_path(video).exists() and not sidecar_path(video, in_cache=True).exists()
    assert _tmp_files(tmp_path) == []


@pytest.mark.parametrize("after", [0, 4, 12])
def test_a_failed_propagation_leaves_the_previous_set_whole(annotated, tmp_path, capsys, after):
    """The 12 Annotation CSVs and the npz of `pop3d propagate` are one set: all new or all old."""
    root = tmp_path / "data"
    shutil.copytree(annotated, root)
    seq = next(root.glob("Pigeon01/Sequence*"))
    assert main(["run", str(seq)]) == 0
    out = seq / "POP3DAP_Data" / "Annotation"
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    assert len(before) == 13
    capsys.readouterr()
    with inject_fault(errno.ENOSPC, after=after):
        rc = main(["propagate", str(seq), "--clamp"])
    assert rc == 3
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before   # nothing replaced
    assert _tmp_files(root) == []
