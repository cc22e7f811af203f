"""Predictor warm start in the live console and the trial catalogue (issue 13, docs/CATALOG.md "Presets and warm start").

One real console (engine process at 1 kHz, the rig-like leg, the live sine pilot)
with its catalogue and the HTTP API.  A first MIP trial learns; at its stop the
engine hands over the robust predictor's state, the console writes it beside the
.rrd as ``<trial_id>.warm.json`` and the catalogue files it (``warm_start``).  Then
a MIP trial started warm from the catalogue's offer and a cold one, same subject,
leg and pilot: the warm one tracks the pilot better in its first two gait cycles.
A state of another pilot or leg is refused with a 409 that names the field (as a 422 does).
"""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from backend.control.robust import STATE_FORMAT
from backend.params import ParameterError
from console.catalog import attach
from console.live._warm import check_warm_state, predictor_meta
from console.live.runtime import Runtime
from console.live.spec import TrialSpec
from console.security import Security
from console.web.api import create_app

pytestmark = pytest.mark.slow

LEARN_S = 7.0  # the first trial: ~7 cycles of the 1 Hz pilot
SHORT_S = 3.2  # the cold and the warm trial: two cycles and a margin


def _run(rt, api, seconds: float, *, during=None, **body) -> tuple[dict, dict, np.ndarray]:
    r = api.post("/api/trials", json=body)
    assert r.status_code == 201, r.text
    while rt.status()["trial_time"] < seconds:
        time.sleep(0.05)
    if during is not None:
        during()
    done = api.post("/api/trials/current/stop").json()
    return r.json(), done, rt.history.last(int(done["ticks"]))


def _first_two_cycles(h: np.ndarray) -> np.ndarray:
    """The ticks of the trial's first two gait cycles: from its first tick (a heel strike) to the second heel strike after it."""
    ev = np.flatnonzero((h["gait_event"] > 0) & (h["t"] > h["t"][0]))
    assert len(ev) >= 2, ev
    return h[: ev[1]]


def _rmse(h: np.ndarray) -> float:
    return float(np.sqrt(np.mean((h["theta"] - h["theta_h"]) ** 2)))


@pytest.fixture(scope="module")
def warm(tmp_path_factory):
    rec = tmp_path_factory.mktemp("recordings")
    out: dict = {"rec": rec}
    with Runtime(recordings=rec) as rt:
        link = attach(rt)
        sec = Security.create(ports=(8000,))
        app = create_app(rt, security=sec)
        app.state.catalog = link
        api = TestClient(app, base_url="http://127.0.0.1:8000", headers=sec.bearer())
        assert api.post("/api/subjects", json={"code": "S01"}).status_code == 201
        assert api.post("/api/sessions", json={"subject": "S01", "operator": "test"}).status_code == 201
        out["offer_before"] = api.get("/api/trials/warm-start", params={"leg": "1dof", "pilot": "sine"}).json()
        out["refused_offer_before"] = api.post("/api/trials", json={"warm_start": "offer"})
        out["learn"] = _run(rt, api, LEARN_S, controller="mip", during=lambda: out.setdefault("running", rt.client.call("predictor_state")))
        assert link.sync(60.0)
        out["offer"] = api.get("/api/trials/warm-start", params={"leg": "1dof", "pilot": "sine"}).json()
        out["warm"] = _run(rt, api, SHORT_S, controller="mip", warm_start="offer")
        out["offer_after"] = api.get("/api/trials/warm-start", params={"leg": "1dof", "pilot": "sine"}).json()
        out["cold"] = _run(rt, api, SHORT_S, controller="mip")
        learn_id = out["learn"][1]["id"]
        # the same state, asked for another pilot, another pilot amplitude, another coupling, a predictor that keeps none
        out["bad_pilot"] = api.post("/api/trials", json={"pilot": "multi", "warm_start": learn_id})
        api.put("/api/sim", json={"amplitude": 0.4})
        out["bad_amplitude"] = api.post("/api/trials", json={"warm_start": learn_id})
        api.put("/api/sim", json={"amplitude": float(np.pi / 6), "k_c": 150.0})
        out["bad_leg"] = api.post("/api/trials", json={"warm_start": learn_id})
        out["bad_predictor"] = api.post("/api/trials", json={"predictor": "ilc", "warm_start": learn_id})
        out["unknown"] = api.post("/api/trials", json={"warm_start": "no-such-trial"})
        out["still_idle"] = rt.trial is None
        assert link.sync(60.0)
        out["rows"] = {k: link.catalog.trial(out[k][1]["id"]) for k in ("learn", "cold", "warm")}
        link.close()
    return out


def test_stop_of_a_mip_trial_files_its_predictor_state(warm):
    started, done, _ = warm["learn"]
    assert started["predictor"] == "robust" and started["predictor_start"] == "cold" and started["warm_start_from"] is None
    path = Path(done["warm_start_file"])
    rrd = Path(done["recording_summary"]["file"])
    assert path.parent == rrd.parent and path.name == f"{done['id']}.warm.json"  # beside the .rrd
    state = json.loads(path.read_text())
    assert state["format"] == STATE_FORMAT and state["kind"] == "robust"
    assert state["cycles_learned"] >= 4  # ~7 cycles of the 1 Hz pilot, the first ones unlearned
    assert state["meta"]["preset"] == "rig_like" and state["meta"]["pilot"]["kind"] == "sine"
    assert abs(state["omega"] - 2 * np.pi) < 0.05 * 2 * np.pi  # the phase estimate locked to the 1 Hz pilot
    lead = np.abs(np.array(state["lead_re"]) + 1j * np.array(state["lead_im"]))
    assert lead[1] > 0 and np.all(lead[20:] == 0)  # a learned first harmonic; the Q-filter's cut above
    files = {f["kind"]: f for f in warm["rows"]["learn"]["files"]}
    f = files["warm_start"]
    assert Path(f["path"]) == path.resolve() and f["bytes"] == path.stat().st_size
    assert f["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()


def test_the_catalogue_offers_it_and_the_warm_trial_says_so(warm):
    assert warm["offer_before"] is None
    r = warm["refused_offer_before"]
    assert r.status_code == 409 and r.json()["detail"][0]["loc"] == ["body", "warm_start"]
    assert "has none on the 1dof leg" in r.json()["detail"][0]["msg"]
    learn_id = warm["learn"][1]["id"]
    assert warm["offer"]["trial_id"] == learn_id
    assert warm["offer_after"]["trial_id"] == warm["warm"][1]["id"]  # the newest: the warm trial learned on from it
    started, done, _ = warm["warm"]
    assert started["predictor_start"] == "warm" and started["warm_start_from"] == learn_id
    rows = warm["rows"]
    assert rows["warm"]["predictor_start"] == "warm" and rows["warm"]["warm_start_from"] == learn_id
    assert rows["cold"]["predictor_start"] == "cold" and rows["cold"]["warm_start_from"] is None


def test_warm_start_beats_a_cold_start_in_the_first_two_gait_cycles(warm):
    """RMSE of theta - theta_h over each trial's first two gait cycles (same subject, leg, pilot, gains)."""
    cold = _first_two_cycles(warm["cold"][2])
    hot = _first_two_cycles(warm["warm"][2])
    r_cold, r_warm = _rmse(cold), _rmse(hot)
    print(f"\nfirst two gait cycles: RMSE cold {r_cold:.4e} rad, warm {r_warm:.4e} rad, cold/warm {r_cold / r_warm:.2f}")
    assert 1.9 < cold["t"][-1] < 2.1 and 1.9 < hot["t"][-1] < 2.1  # two cycles of the 1 Hz pilot
    assert r_warm < r_cold / 1.5, (r_cold, r_warm)
    # and it pulls less on the pilot
    assert np.sqrt(np.mean(hot["tau_h"] ** 2)) < np.sqrt(np.mean(cold["tau_h"] ** 2))


def _field(r) -> str:
    assert r.status_code == 409, r.text  # the stored state does not fit: a conflict, named like a 422
    d = r.json()["detail"][0]
    assert d["loc"] == ["body", "warm_start"]
    return d["ctx"]["field"]


def test_a_mismatched_state_is_refused_by_name(warm):
    assert _field(warm["bad_pilot"]) == "warm_start.pilot"
    assert _field(warm["bad_amplitude"]) == "warm_start.meta.pilot.amplitude"
    assert "learned on another pilot" in warm["bad_amplitude"].json()["detail"][0]["msg"]
    assert _field(warm["bad_leg"]) == "warm_start.meta.leg.k_c"
    assert _field(warm["bad_predictor"]) == "warm_start"
    assert "'robust'" in warm["bad_predictor"].json()["detail"][0]["msg"]
    assert _field(warm["unknown"]) == "warm_start"
    assert warm["still_idle"]  # nothing started


def test_a_state_of_another_preset_is_refused_by_name(warm):
    state = json.loads(Path(warm["learn"][1]["warm_start_file"]).read_text())
    spec = TrialSpec(preset="paper")
    with pytest.raises(ParameterError) as exc:
        check_warm_state(state, spec, source="trial x", dt=1e-3)
    assert exc.value.field == "warm_start.meta.preset" and exc.value.value == "rig_like"
    check_warm_state(state | {"meta": predictor_meta(spec)}, spec, source="trial x", dt=1e-3)  # the same state, named for it: accepted
    with pytest.raises(ParameterError) as exc:
        check_warm_state(state | {"version": 99}, TrialSpec(), source="trial x", dt=1e-3)
    assert exc.value.field == "warm_start.version"


def test_the_engine_hands_over_a_running_trials_state(warm):
    """Command ``predictor_state`` during the trial: the state so far, named for the running trial."""
    r = warm["running"]
    assert r["running"] is True and r["trial"] == warm["learn"][0]["number"]
    st = r["state"]
    assert st["format"] == STATE_FORMAT and st["cycles_learned"] >= 4
    final = json.loads(Path(warm["learn"][1]["warm_start_file"]).read_text())
    assert st["meta"] == final["meta"] and st["cycles_learned"] <= final["cycles_learned"]


def test_a_snapshot_is_one_cycles_state_while_learning_goes_on():
    """The safe point: a snapshot's references do not change when the predictor learns on (arrays are replaced, not written)."""
    from sim.scenarios import build_engine

    eng = build_engine(controller="mip", predictor="robust")
    eng.start()
    eng.run_lockstep(3000)
    pred = eng.predictor
    snap = pred.snapshot()
    before = pred.to_state(snapshot=snap)
    eng.run_lockstep(3000)  # three more learned cycles
    assert pred.cycles_learned >= before["cycles_learned"] + 2
    assert pred.to_state(snapshot=snap) == before
    assert pred.to_state()["lead_re"] != before["lead_re"]
