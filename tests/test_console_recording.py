"""Recording test: a 3 s simulated trial at 1 kHz gives a .rrd that rerun.chunk.RrdReader reads
back with >= 99.9 % of the ticks for theta, theta_h, theta_hat and tau_h (and the blueprint,
the gain log and the marks are in it)."""

from __future__ import annotations

import time
import warnings

import numpy as np
import pytest

from console.recording.recorder import read_scalars
from console.live.runtime import Runtime

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def trial(tmp_path_factory):
    with Runtime(recordings=tmp_path_factory.mktemp("recordings"), rate=1000.0) as rt:
        rt.start_trial(controller="mip", source="test")
        time.sleep(1.0)
        rt.gains.update("test", k_s=140.0)
        rt.mark("k_s raised", source="test")
        time.sleep(1.0)
        rt.set_controller("sac", source="test")
        time.sleep(1.0)
        done = rt.stop_trial(source="test")
        history = rt.history.last(done["ticks"])
    return done, history


def test_three_second_trial_keeps_every_tick(trial):
    done, history = trial
    ticks = done["ticks"]
    assert 2900 <= ticks <= 3300  # 3 s at 1 kHz (plus the command round trips)
    path = done["recording_summary"]["file"]
    cols = read_scalars(path, ["/angles/theta", "/angles/theta_h", "/angles/theta_hat", "/torques/tau_h"])
    for entity, (t, y) in cols.items():
        unique = np.unique(t)
        coverage = len(unique) / ticks
        assert coverage >= 0.999, (entity, coverage)
        assert unique[0] == 0 and unique[-1] == ticks - 1
    assert done["recording_summary"]["ticks_lost"] == 0
    # values are the engine's, tick for tick
    t, y = cols["/angles/theta"]
    h = history[np.isin(history["tick"], t)]
    assert np.allclose(np.interp(h["tick"], t, y), h["theta"])


def test_recording_has_blueprint_gain_log_and_marks(trial):
    from rerun.chunk import RrdReader

    done, _ = trial
    path = done["recording_summary"]["file"]
    seen: dict[str, int] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = RrdReader(path)
        for ch in reader.stream():
            seen[ch.entity_path] = seen.get(ch.entity_path, 0) + ch.num_rows
        blueprints = list(reader.blueprints())
    assert blueprints, "no default blueprint in the recording"
    assert seen.get("/gains/k_s", 0) >= 2  # initial value + the change
    assert seen.get("/log/gains", 0) >= 1 and seen.get("/log/events", 0) >= 2  # mark + controller switch
    assert seen.get("/legs/exo", 0) >= 100  # decimated 3D legs
    assert "/trial" in seen and "/trial/summary" in seen
