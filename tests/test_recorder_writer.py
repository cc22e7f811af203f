"""The recorder's file writer: only ticks whose bytes reached the file are kept; a write error
(``/dev/full``: every write is ENOSPC) is reported once and every tick is then counted lost;
close never waits longer than its timeout; the free-space check refuses a trial that cannot fit."""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest

from backend.params import ParameterError
from backend.telemetry import SAMPLE_DTYPE
from console.live.events import Conflict
from console.recording.recorder import TrialRecorder
from console.recording.space import check_free_space, recording_bytes
from tests.test_console_supervision import ticks_in_file


def _batch(start: int, n: int) -> np.ndarray:
    b = np.zeros(n, dtype=SAMPLE_DTYPE)
    b["tick"] = np.arange(start, start + n)
    b["t"] = b["tick"] * 1e-3
    b["theta"] = np.sin(b["t"])
    return b


def test_every_kept_tick_is_in_the_file(tmp_path):
    rec = TrialRecorder(tmp_path / "a.rrd", trial_id="a", meta={"test": 1})
    for k in range(20):
        rec.add(_batch(100 * k, 100))
        rec.flush()
    rec.add(_batch(2100, 50), lost_before=100)  # the ring lapped the reader: 100 ticks lost
    s = rec.close("test", timeout=5.0)
    assert s["complete"] and s["failed"] is None
    assert s["ticks_kept"] == 2050 and s["ticks_lost"] == 100 and s["ticks_queued"] == 0
    assert len(ticks_in_file(tmp_path / "a.rrd")) == 2050
    assert s["bytes"] == os.path.getsize(tmp_path / "a.rrd")


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_write_errors_are_reported_once_and_counted(tmp_path):
    reasons = []
    rec = TrialRecorder("/dev/full", trial_id="full", meta={}, on_failure=reasons.append)
    for k in range(5):
        rec.add(_batch(100 * k, 100))
        rec.flush()
    s = rec.close("test", timeout=5.0)
    assert len(reasons) == 1 and "disk full" in reasons[0]
    assert s["ticks_kept"] == 0 and s["ticks_lost"] == 500 and s["bytes"] == 0
    assert s["failed"] == reasons[0]


def test_close_is_bounded_when_the_writer_is_stuck(tmp_path):
    import threading

    gate = threading.Event()
    rec = TrialRecorder(tmp_path / "b.rrd", trial_id="b", meta={})
    real = rec.writer._encode
    rec.writer._encode = lambda b: (gate.wait(), real(b))  # a disk that does not answer
    rec.add(_batch(0, 100))
    rec.flush()
    s = rec.close("test", timeout=0.2)
    assert s["complete"] is False and s["ticks_kept"] == 0 and s["ticks_lost"] == 100  # not in the file: not kept
    gate.set()
    assert rec.writer.done.wait(5.0)
    assert rec.writer.kept == 100 and len(ticks_in_file(tmp_path / "b.rrd")) == 100


def test_free_space_check(tmp_path):
    free = shutil.disk_usage(tmp_path).free
    assert check_free_space(tmp_path, leg="1dof", rate=1000.0, duration=10.0) == pytest.approx(free, rel=0.01)
    huge = 2.0 * free / (recording_bytes(leg="1dof", rate=1000.0, duration=1.0))
    with pytest.raises(Conflict, match=r"needs about .* MB"):
        check_free_space(tmp_path, leg="1dof", rate=1000.0, duration=huge)
    with pytest.raises(ParameterError, match="duration"):
        check_free_space(tmp_path, leg="1dof", rate=1000.0, duration=-1.0)
