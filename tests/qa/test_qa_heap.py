"""pop3d.qa.heap.reuse_freed_memory: freed large arrays are handed out again without page faults
while a QA run holds it, and glibc's own behaviour (fresh mmap per large block) is back afterwards."""

import resource

import numpy as np
import pytest

from pop3d.qa import heap

pytestmark = pytest.mark.skipif(heap._glibc() is None, reason="glibc's malloc only")

N = (64 << 20) // 8  # 64 MiB of float64: above glibc's largest dynamic mmap threshold (32 MiB)


def _faults_of_second_block() -> int:
    """Minor faults while a 64 MiB array is filled right after an equal one was filled and freed."""
    a = np.ones(N)
    del a
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    b = np.ones(N)
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
    del b
    return faults


def test_freed_block_is_reused_without_faults_inside_and_faulted_afresh_outside():
    outside_before = _faults_of_second_block()
    with heap.reuse_freed_memory():
        _faults_of_second_block()  # the heap grows to hold the first block once
        inside = _faults_of_second_block()
    outside_after = _faults_of_second_block()
    assert outside_before >= 20 and outside_after >= 20  # 32 huge pages or 16,384 small ones
    assert inside <= max(2, outside_before // 10)


def test_nested_holders_keep_the_thresholds_until_the_last_leaves():
    with heap.reuse_freed_memory():
        _faults_of_second_block()
        with heap.reuse_freed_memory():
            pass
        assert heap._holders == 1
        still = _faults_of_second_block()
    assert heap._holders == 0
    assert still <= 2 or still < _faults_of_second_block() // 10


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

