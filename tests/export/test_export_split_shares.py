"""Split shares are honoured: frame blocks adapt to short sequences, or the export refuses."""

from __future__ import annotations

import numpy as np
import pytest

from pop3d.cli import main
from pop3d.errors import Pop3dError
from pop3d.export.demo import demo_source, write_demo_sequence
from pop3d.export.select import SelectOptions, select
from pop3d.export.split import blocks_needed, frame_blocks

SHARES = {"train": 0.6, "val": 0.3, "test": 0.1}


@pytest.fixture(scope="module")
def twenty_seconds():
    return demo_source(n_frames=600, n_birds=1, birds=("452_0107",))     # 20 s at 30 fps


def test_blocks_needed_by_the_shares():
    assert blocks_needed(SHARES) == 10
    assert blocks_needed({"train": 0.8, "val": 0.2, "test": 0}) == 5
    assert blocks_needed({"train": 1, "val": 1, "test": 1}) == 3


def test_frame_blocks_keep_the_requested_size_when_enough():
    f = np.arange(6000)
    assert np.array_equal(frame_blocks(f, 300, SHARES), f // 300)


def test_20_s_with_300_frame_blocks_gets_all_three_shares(twenty_seconds):
    sel = select([twenty_seconds], SelectOptions(split_by="frame", split_block=300,
                                                 max_overlap=None, exclude_partial=False))
    counts = {s: c["images"] for s, c in sel.counts().items()}
    total = sum(counts.values())
    assert set(counts) == {"train", "val", "test"}
    for name, share in SHARES.items():
        assert abs(counts[name] / total - share) < 0.05, counts
    note = sel.explain["splits"]["notes"][0]
    assert "--split-block 300 gives 2 block(s)" in note and "blocks of 60 frames" in note
    # adapted blocks still keep adjacent frames together
    rows = sel.images["row"]
    blocks = {}
    for f, sp in zip(twenty_seconds.frames[rows].tolist(), sel.images["split"].tolist()):
        blocks.setdefault(f // 60, set()).add(sp)
    assert all(len(v) == 1 for v in blocks.values())


def test_cli_prints_the_adapted_block_note(tmp_path, capsys):
    seq = write_demo_sequence(tmp_path / "ds", n_frames=40, n_birds=1, videos=False)
    rc = main(["export", str(seq), "--format", "coco", "--dry-run", "--split", "frame",
               "--split-block", "300", "--max-overlap", "-1", "--keep-partial"])
    text = capsys.readouterr().out
    assert rc == 0 and "note:" in text and "blocks of 4 frames" in text
    assert "train:" in text and "val:" in text and "test:" in text


def test_shares_that_cannot_be_honoured_are_refused():
    srcs = [demo_source(6, 1, name=f"Sequence{i}_n01_01072022", birds=(f"{400 + i}_0107",))
            for i in (1, 2)]
    with pytest.raises(Pop3dError, match=r"--split sequence: the shares 0.6/0.3/0.1 cannot be "
                                         r"honoured: 2 sequence\(s\) leave split\(s\) test"):
        select(srcs, SelectOptions(split_by="sequence", max_overlap=None, exclude_partial=False))
    ok = select(srcs, SelectOptions(split_by="sequence", max_overlap=None, exclude_partial=False,
                                    split_fractions={"train": 0.5, "val": 0.5, "test": 0}))
    assert set(ok.images["split"].tolist()) == {"train", "val"}


def test_two_selected_frames_cannot_fill_three_splits():
    src = demo_source(30, 1, birds=("452_0107",))
    with pytest.raises(Pop3dError, match="split frame.*cannot be honoured"):
        select([src], SelectOptions(split_by="frame", frame_range=(0, 2), max_overlap=None,
                                    exclude_partial=False))

