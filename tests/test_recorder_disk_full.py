"""A full recordings disk: on a 2 MB tmpfs the recording fails with a ``recording_failed`` event while
control goes on; Stop answers within 1 s; ``ticks_kept`` is exactly what reads back from the file
(rerun.chunk.RrdReader), ``ticks_lost`` the rest; the file is readable; a new recorded trial is
refused at start for lack of space.  Skipped where mounting a tmpfs is refused."""

from __future__ import annotations

import subprocess
import time

import pytest

from console.live.events import Conflict
from console.live.runtime import Runtime
from tests.test_console_supervision import _wait, ticks_in_file

pytestmark = pytest.mark.slow


@pytest.fixture
def tiny_disk(tmp_path):
    d = tmp_path / "tiny"
    d.mkdir()
    try:
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(d)], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired) as exc:
        pytest.skip(f"cannot mount a tmpfs here: {exc}")
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield d
    finally:
        subprocess.run(["umount", "-l", str(d)], capture_output=True, timeout=10)


def test_full_disk_fails_the_recording_not_the_trial(tiny_disk):
    events = []
    with Runtime(recordings=tiny_disk, rate=1000.0) as rt:
        rt.subscribe(events.append)
        rt.start_trial(controller="mip", duration=3.0, source="test")  # 3 s fit; the trial runs on past the disk
        failed = _wait(lambda: [e for e in events if e.kind == "recording_failed"], 60.0, "recording_failed")
        assert "disk full" in failed[0].text
        st = rt.status()
        assert st["recording"]["failed"] and st["fault"] is None  # control goes on
        n0 = int(rt.history.last(1)["tick"][0])
        _wait(lambda: int(rt.history.last(1)["tick"][0]) > n0 + 500, 10.0, "ticks after the failure")
        t0 = time.monotonic()
        done = rt.stop_trial(source="test")
        stop_s = time.monotonic() - t0
        assert stop_s <= 1.0, stop_s
        s = done["recording_summary"]
        assert s["complete"] and "disk full" in s["failed"]
        in_file = ticks_in_file(s["file"])  # readable, as it is: nothing to salvage by hand
        assert s["ticks_kept"] == len(in_file) > 1000
        assert s["ticks_lost"] > 500
        assert s["ticks_kept"] + s["ticks_lost"] + s["ticks_without_sample"] == done["ticks"]
        assert in_file[0] == 0 and in_file[-1] == len(in_file) - 1  # a prefix of the trial, no holes
        # the disk is full now: a recorded trial is refused at start, with the numbers
        with pytest.raises(Conflict, match="not enough free space"):
            rt.start_trial(controller="mip", duration=3.0, source="test")
        assert rt.trial is None
