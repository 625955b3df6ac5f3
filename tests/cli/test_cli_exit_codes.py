"""Exit codes of the command line (DEVELOPERS.md): 0 done, 1 bug, 2 input, 3 environment, 4 empty."""

import errno

import pytest

from pop3d import cli
from pop3d.errors import EmptyResultError, EnvironmentProblem, FormatError, exit_code


def test_usage_mistakes_are_one_line_exit_2(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["run"])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "required" in err and "usage:" not in err


@pytest.mark.parametrize("exc, code", [(FormatError("x.csv", "bad", line=3), 2),
                                       (EnvironmentProblem("ws: disk full"), 3),
                                       (EmptyResultError("0 of 18 keypoints placed"), 4),
                                       (OSError(errno.ENOSPC, "No space left on device", "/ws/a.csv"), 3),
                                       (ValueError("a bug"), 1)])
def test_errors_map_to_exit_codes(monkeypatch, capsys, exc, code):
    parser = cli.build_parser()

    def boom(args):
        raise exc

    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    args = parser.parse_args(["info", "somewhere"])
    monkeypatch.setattr(parser, "parse_args", lambda argv=None: args)
    args.func = boom
    if code == 1:
        with pytest.raises(ValueError):
            cli.main([])
        assert exit_code(exc) == 1
        return
    assert cli.main([]) == code
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("pop3d info: error:")


def test_a_reader_that_leaves_does_not_stop_the_command(tmp_path):
    """``pop3d run SEQ | head -0``: the pipe's reader is gone before the first line; the run still writes its
    templates and propagation and exits 0 (it used to die of BrokenPipeError after its first step, exit 1)."""
    import os
    import subprocess
    import sys

    from pop3d.synth import synthesize

    seq = synthesize(tmp_path / "ds", birds=2, seconds=4, seed=5, video=False, progress=False)
    assert cli.main(["annotate-sim", str(seq), "--frames", "5", "--seed", "1"]) == 0
    env = dict(os.environ, PYTHONUNBUFFERED="1")  # every line written at once, so the first one meets the closed pipe
    proc = subprocess.Popen([sys.executable, "-m", "pop3d", "run", str(seq)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env)
    proc.stdout.close()  # the reader leaves, as `head -0` does
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err.decode()[-800:]
    assert b"Traceback" not in err
    assert list((seq / "POP3DAP_Data" / "Data").glob("*.template.json"))
    assert list((seq / "POP3DAP_Data" / "Annotation").glob("*.propagation.npz"))
