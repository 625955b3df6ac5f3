"""pop3d.progress: tqdm bars only when the stream is a terminal."""

import io

from pop3d.progress import on_terminal, progress_bar


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_no_bar_in_a_log_file_whatever_the_caller_asked():
    log = io.StringIO()
    for disable in (None, False):
        assert sum(progress_bar(range(50), desc="x", file=log, disable=disable)) == sum(range(50))
    assert log.getvalue() == "" and not on_terminal(log)


def test_bar_on_a_terminal_unless_disabled():
    tty = _Terminal()
    with progress_bar(total=3, desc="work", file=tty) as bar:
        bar.update(3)
    assert "work" in tty.getvalue() and on_terminal(tty)
    quiet = _Terminal()
    list(progress_bar(range(3), file=quiet, disable=True))
    assert quiet.getvalue() == ""


def test_a_closed_stream_is_not_a_terminal():
    s = io.StringIO()
    s.close()
    assert not on_terminal(s)
