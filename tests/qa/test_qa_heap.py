"""pop3d.qa.heap.reuse_freed_memory: freed large arrays are handed out again without page faults
while a QA run holds it, and glibc's own behaviour (fresh mmap per large block) is back afterwards."""

import resource

import numpy as np
import pytest

from pop3d.qa import heap

pytestmark = pytest.mark.skipif(heap._glibc() is None, reason="glibc's malloc only")

N = (64 << 20) // 8  # 64 MiB of float64: above glibc's largest dynamic mmap threshold (32 MiB)


@pytest.fixture(autouse=True)
def _thresholds_not_set_by_the_user(monkeypatch):
    """As a user's shell: no malloc tunables. (Dask's nanny puts ``MALLOC_TRIM_THRESHOLD_`` in
    ``os.environ`` when it spawns workers, so after the batch tests the context would rightly
    leave the thresholds alone.)"""
    for name in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "GLIBC_TUNABLES"):
        monkeypatch.delenv(name, raising=False)


def _faults_of_second_block() -> int:
    """Minor faults while a 64 MiB array is filled right after an equal one was filled and freed."""
    a = np.ones(N)
    del a
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    b = np.ones(N)
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
    del b
    return faults


def _in_a_fresh_process(body: str) -> None:
    """Run ``body`` (asserts) in a new interpreter, as ``pop3d qa`` runs: page-fault counts are
    per process, and a long test session's other threads and heap would blur them."""
    import inspect
    import subprocess
    import sys
    import textwrap

    head = (f"import resource\nimport numpy as np\nfrom pop3d.qa import heap\nN = {N}\n"
            + inspect.getsource(_faults_of_second_block))
    done = subprocess.run([sys.executable, "-c", head + textwrap.dedent(body)], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]


def test_freed_block_is_reused_without_faults_inside_and_faulted_afresh_outside():
    _in_a_fresh_process("""
        outside_before = _faults_of_second_block()
        with heap.reuse_freed_memory():
            _faults_of_second_block()  # the heap grows to hold the first block once
            inside = _faults_of_second_block()
        outside_after = _faults_of_second_block()
        assert outside_before >= 20 and outside_after >= 20, (outside_before, outside_after)  # 32 huge / 16,384 small pages
        assert inside <= max(2, outside_before // 10), (inside, outside_before)
    """)


def test_nested_holders_keep_the_thresholds_until_the_last_leaves():
    _in_a_fresh_process("""
        with heap.reuse_freed_memory():
            _faults_of_second_block()
            with heap.reuse_freed_memory():
                pass
            assert heap._holders == 1
            still = _faults_of_second_block()
        assert heap._holders == 0
        assert still <= 2 or still < _faults_of_second_block() // 10, still
    """)


@pytest.mark.parametrize("name, value", [("MALLOC_MMAP_THRESHOLD_", "65536"),
                                         ("GLIBC_TUNABLES", "glibc.malloc.trim_threshold=65536")])
def test_thresholds_the_user_set_are_left_alone(monkeypatch, name, value):
    monkeypatch.setenv(name, value)
    with heap.reuse_freed_memory():
        assert heap._holders == 0


def test_qa_steps_holds_the_context_only_while_it_runs(tmp_path):
    from pop3d.errors import Pop3dError
    from pop3d.qa.step import qa_steps

    gen = qa_steps(tmp_path / "missing")
    assert next(gen)[1] == "reading the sequence"
    assert heap._holders == 1
    with pytest.raises(Pop3dError):
        next(gen)
    assert heap._holders == 0  # released when the run ends, here with an error

    gen = qa_steps(tmp_path / "missing")
    next(gen)
    gen.close()  # a cancelled run (the app drops its generator)
    assert heap._holders == 0



_ARENAS = """
import ctypes, tempfile, threading
import numpy as np
from pop3d.qa import heap

def arenas_used_by_threads(n=3):
    # n threads allocate and hold a 1 MiB array at the same time, then glibc's malloc_info
    # (XML, one <heap nr=...> per arena) is counted
    held, ready, go = [], threading.Barrier(n + 1), threading.Event()
    def work():
        held.append(np.ones(1 << 17))
        ready.wait()
        go.wait()
    threads = [threading.Thread(target=work) for _ in range(n)]
    for t in threads:
        t.start()
    ready.wait()
    libc = ctypes.CDLL("libc.so.6")
    libc.fopen.restype = ctypes.c_void_p
    with tempfile.NamedTemporaryFile("r") as out:
        fp = libc.fopen(out.name.encode(), b"w")
        libc.malloc_info(0, ctypes.c_void_p(fp))
        libc.fclose(ctypes.c_void_p(fp))
        xml = open(out.name).read()
    go.set()
    for t in threads:
        t.join()
    return xml.count("<heap nr=")
"""


def _arenas_in_a_fresh_process(before: str, monkeypatch) -> int:
    import subprocess
    import sys

    monkeypatch.delenv("MALLOC_ARENA_MAX", raising=False)
    done = subprocess.run([sys.executable, "-c", _ARENAS + before + "\nprint(arenas_used_by_threads())"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    return int(done.stdout.split()[-1])


def test_one_malloc_arena_makes_threads_share_the_main_arena(monkeypatch):
    shared = _arenas_in_a_fresh_process("assert heap.one_malloc_arena()", monkeypatch)
    own = _arenas_in_a_fresh_process("", monkeypatch)
    assert shared == 1, shared
    assert own > 1, own  # glibc's default: threads that allocate at once get arenas of their own


def test_one_malloc_arena_leaves_a_users_limit_alone(monkeypatch):
    monkeypatch.setenv("MALLOC_ARENA_MAX", "4")
    assert heap.one_malloc_arena() is False
    monkeypatch.delenv("MALLOC_ARENA_MAX")
    monkeypatch.setenv("GLIBC_TUNABLES", "glibc.malloc.arena_max=4")
    assert heap.one_malloc_arena() is False
