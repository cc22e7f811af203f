"""The live console plays the pilot registry and a pilot file, with the robust predictor by default.

One real runtime (engine process at 1 kHz, the rig-like leg) started with
``pilot_file`` (what ``mipexo serve --pilot-file PATH`` passes): a gait-like
curve whose period is no whole number of ticks.  One SAC and one MIP trial
play it; the pilot's angle follows the file, the trials say which predictor
ran, and MIP (robust, cold start: nothing pre-trained) tracks the pilot
better than SAC over the trial's second half and pulls less on the pilot.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from backend.params import ParameterError
from console.live.runtime import Conflict, Runtime

pytestmark = pytest.mark.slow

PERIOD = 1.0335  # s: not a whole number of ticks
TRIAL_S = 6.0


def _curve(t: np.ndarray) -> np.ndarray:
    w = 2.0 * math.pi / PERIOD
    return 0.35 * np.sin(w * t) + 0.08 * np.sin(2.0 * w * t + 0.7) + 0.03 * np.sin(3.0 * w * t + 1.9)


@pytest.fixture(scope="module")
def played(tmp_path_factory):
    d = tmp_path_factory.mktemp("pilot")
    t = np.arange(0.0, 40.0, 0.004)  # 250 Hz: the plant interpolates (cubic spline)
    path = d / "gait.csv"
    np.savetxt(path, np.column_stack([t, _curve(t)]), delimiter=",", header="t,theta_h", comments="", fmt="%.6f")
    out: dict = {}
    with Runtime(recordings=d / "recordings", record=False, pilot_file=path) as rt:
        out["default_pilot"] = rt.pilot
        out["pilots"] = rt.pilots
        for ctrl in ("sac", "mip"):
            trial = rt.start_trial(controller=ctrl)
            time.sleep(TRIAL_S + 0.2)  # wall clock: the status' trial_time may still be the last trial's
            done = rt.stop_trial()
            out[ctrl] = {"trial": trial, "h": rt.history.last(int(done["ticks"]))}
        try:
            rt.start_trial(leg="two-link", predictor="robust")
        except ParameterError as exc:
            out["walking_robust"] = str(exc)
        out["walking_default"] = rt.start_trial(leg="two-link")["predictor"]
        rt.stop_trial()
    with Runtime(recordings=d / "recordings2", record=False) as rt:
        out["pilots_without_file"] = rt.pilots
        try:
            rt.start_trial(pilot="file")
        except Conflict as exc:  # the console's configuration, not a bad name: 409
            out["file_without_file"] = str(exc)
    return out


def test_the_pilot_file_is_played_and_is_the_default(played):
    assert played["default_pilot"] == "file"
    assert {"sine", "multi", "harmonics", "chirp", "knee", "step", "file"} <= set(played["pilots"])
    h = played["mip"]["h"]
    assert len(h) > 0.9 * TRIAL_S * 1000
    # the plant's pilot is the file's curve as the rig-like sensors report it (encoder counts, noise,
    # a tick of delay): RMS within a milliradian at the best sub-2-tick time offset; another pilot
    # (the default sine, say) would be off by a tenth of a radian
    rms = [float(np.sqrt(np.mean((h["theta_h"] - _curve(h["t"] + o)) ** 2))) for o in np.arange(-2e-3, 2e-3, 1e-4)]
    assert min(rms) < 1e-3, min(rms)


def test_trials_say_which_predictor_ran(played):
    assert played["mip"]["trial"]["predictor"] == "robust"
    assert played["mip"]["trial"]["pilot"] == "file"
    assert played["walking_default"] == "ilc"
    assert "predictor" in played["walking_robust"] and "'ilc'" in played["walking_robust"]


def test_file_pilot_needs_a_file(played):
    assert "file" not in played["pilots_without_file"]
    assert "--pilot-file" in played["file_without_file"]


def test_robust_mip_beats_sac_on_a_gait_it_has_never_seen(played):
    """Cold start on a curve of no whole-tick period: second half of the trial, RMSE and RMS tau_h."""
    res = {}
    for ctrl in ("sac", "mip"):
        h = played[ctrl]["h"]
        late = h[h["t"] > TRIAL_S / 2]
        res[ctrl] = (
            float(np.sqrt(np.mean((late["theta"] - late["theta_h"]) ** 2))),
            float(np.sqrt(np.mean(late["tau_h"] ** 2))),
        )
    (rmse_sac, tau_sac), (rmse_mip, tau_mip) = res["sac"], res["mip"]
    assert rmse_mip < rmse_sac / 1.5, res
    assert tau_mip < tau_sac, res
