"""Sequence and Session fixtures without Qt (a plugin of ``tests/conftest.py``)."""

from __future__ import annotations

import numpy as np
import pytest

from pop3d.state.session import Flags, Session
from pop3d.synth.builder import walking_sequence

__all__ = ["fake_sequence", "fake_session"]


@pytest.fixture
def fake_sequence():
    """A real 60-frame, 2-bird Sequence without files or video (:func:`pop3d.synth.builder.walking_sequence`)."""
    return walking_sequence()


@pytest.fixture
def fake_session(fake_sequence):
    """A Session over :func:`fake_sequence` with a few flags."""
    frames = np.array([5, 6, 30, 31, 45])
    flags = Flags(frames, np.array([0, 0, 1, 1, 0]), np.array([1, 1, 0, 0, -1]),
                  np.array(["fit_residual", "fit_residual", "gesd", "gesd", "gesd"], object),
                  np.linspace(1, 2, 5))
    return Session(fake_sequence, flags=flags)
