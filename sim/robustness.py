"""The robustness suite as data: seeded cases across gaits, sensing and model error, and their figures.

A case is a plain dict (JSON-able): preset, pilot kind + parameters, sensor and
predictor overrides, model error, duration.  :func:`run_case` runs SAC and MIP
on it with identical plants (same pilot, same sensor noise and gait events) and
returns the contracted figures: SAC/MIP RMSE ratios (whole run, last half of the
gait cycles), RMS and per-cycle peak |tau_h|, MIP's mean authority.

Gait cycles for the per-cycle figures are the pilot's *true* cycles (its phase
crossing 2 pi k), not the reported events: a late or missed report must not hide
a cycle.  Errors are the true angles' (``plant.truth``).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["make_cases", "run_case", "summarise", "FAMILIES", "TARGETS"]

TARGETS = {
    "ratio_whole_min": 1.0,
    "tau_h_rms_ratio_min": 1.0,
    "worst_cycle_peak_ratio_max": 1.5,
    "median_last_half_paper": 3.0,
    "median_last_half_rig_like": 1.5,
}
"""Done-when of issue 8: every case MIP RMSE <= SAC, RMS tau_h <= SAC, every cycle's peak <= 1.5x SAC; medians."""


def _u(rng, lo, hi):
    return float(rng.uniform(lo, hi))


def _period(rng, lo=0.8, hi=1.3):
    # not a whole number of ticks: a random fraction of a millisecond on top
    return round(_u(rng, lo, hi), 3) + _u(rng, 0.0001, 0.0009)


def _sine(rng):
    return "sine", {"amplitude": _u(rng, 0.25, 0.7), "period": _period(rng)}, {}


def _sine_3pi(rng):
    return "sine", {"amplitude": _u(rng, 0.3, 0.6), "omega": 3 * math.pi}, {}


def _harmonics(rng):
    return "harmonics", {"amplitude": _u(rng, 0.3, 0.55), "period": _period(rng), "h2": _u(rng, 0.1, 0.4), "h3": _u(rng, 0.05, 0.25), "phase2": _u(rng, -3, 3), "phase3": _u(rng, -3, 3)}, {}


def _knee(rng):
    return "knee", {"speed": _u(rng, 0.8, 1.5), "scale": _u(rng, 0.7, 1.0)}, {}


def _chirp(rng):
    return "chirp", {"amplitude": _u(rng, 0.3, 0.6), "period": _period(rng, 0.9, 1.1), "depth": 0.15, "mod_period": _u(rng, 6.0, 12.0)}, {}


def _amp_step(rng):
    return "step", {"amplitude": _u(rng, 0.3, 0.5), "amplitude2": _u(rng, 0.55, 0.8), "period": _period(rng, 0.9, 1.1), "cycles_before": 6, "blend": 0.2}, {}


def _freq_step(rng):
    T = _period(rng, 0.9, 1.1)
    return "step", {"amplitude": 0.5, "amplitude2": 0.5, "period": T, "period2": T * _u(rng, 0.75, 0.88), "cycles_before": 6, "blend": 0.3}, {}


def _jitter_tick(rng):
    kind, p, _ = _sine(rng)
    return kind, p, {"event_jitter": 0.001}


def _jitter_5ms(rng):
    kind, p, _ = _harmonics(rng)
    return kind, p, {"event_jitter": 0.005}


def _jitter_delay(rng):
    kind, p, _ = _knee(rng)
    return kind, p, {"event_jitter": _u(rng, 0.01, 0.03), "event_delay": _u(rng, 0.005, 0.03)}


def _miss_spurious(rng):
    kind, p, _ = _sine(rng)
    return kind, p, {"event_jitter": 0.005, "event_miss": 0.1, "event_spurious": 0.1}


def _noise(rng):
    kind, p, _ = _harmonics(rng)
    return kind, p, {"velocity_noise": _u(rng, 0.005, 0.02), "torque_noise": _u(rng, 0.01, 0.05), "encoder_counts": 16384, "event_jitter": 0.005}


FAMILIES = {
    "sine": _sine,
    "sine-3pi": _sine_3pi,
    "harmonics": _harmonics,
    "knee": _knee,
    "chirp": _chirp,
    "amp-step": _amp_step,
    "freq-step": _freq_step,
    "jitter-1tick": _jitter_tick,
    "jitter-5ms": _jitter_5ms,
    "jitter+delay": _jitter_delay,
    "miss+spurious": _miss_spurious,
    "noise": _noise,
}


def make_cases(n: int = 48, seed: int = 0, *, duration: float = 16.0) -> list[dict]:
    """``n`` seeded cases: the families in turn, each on both presets, with random parameters,
    model error in [0, 0.2] and coupling-estimate errors in [-30 %, +30 %]."""
    rng = np.random.default_rng(seed)
    names = list(FAMILIES)
    cases = []
    for i in range(n):
        fam = names[i % len(names)]
        preset = ("paper", "rig_like")[(i // len(names) + i) % 2]
        kind, pilot, sensors = FAMILIES[fam](rng)
        model_error = round(_u(rng, 0.0, 0.2), 3) if i % 3 else 0.0
        kc_err = round(_u(rng, -0.3, 0.3), 3) if i % 4 else (0.3 if i % 8 else -0.3)
        kb_err = round(_u(rng, -0.3, 0.3), 3)
        cases.append(
            {
                "name": f"{i:02d}-{fam}-{preset}",
                "family": fam,
                "preset": preset,
                "pilot": {"kind": kind, **pilot},
                "sensors": {**sensors, "seed": int(rng.integers(0, 2**31 - 1))},
                "model_error": model_error,
                "k_hat_error": {"k_c": kc_err, "k_b": kb_err},
                "duration": duration,
            }
        )
    return cases


def _build(case: dict, controller: str, predictor: str, predictor_overrides: dict | None):
    from backend.control import PredictorParams

    from .pilots import make_pilot
    from .scenarios import build_engine
    from .trial_presets import trial_preset

    leg, sensors, accel = trial_preset(case["preset"])
    sensors = sensors.replace(**case["sensors"])
    p = dict(case["pilot"])
    pilot = make_pilot(p.pop("kind"), **p)
    err = case["k_hat_error"]
    pp = PredictorParams(mode=predictor, **(predictor_overrides or {}))
    if "k_c_hat" in PredictorParams.__dataclass_fields__:
        pp = pp.replace(k_c_hat=leg.k_c * (1 + err["k_c"]), k_b_hat=leg.k_b * (1 + err["k_b"]))
    return build_engine(controller=controller, predictor=pp, accel=accel, pilot=pilot, model_error=case["model_error"], leg=leg, sensors=sensors), pilot


def _cycle_figures(log, pilot) -> dict:
    t = log.column("t")
    e = log.column("theta_h") - log.column("theta")
    tau = log.column("tau_h")
    k = np.floor(np.array([pilot.phase(x) for x in t]) / (2 * math.pi) + 1e-9).astype(int)
    ids = np.unique(k)
    full = [c for c in ids if np.count_nonzero(k == c) > 10]
    # a trailing fragment shorter than half the previous cycle is not a gait cycle
    if len(full) > 1 and np.count_nonzero(k == full[-1]) < 0.5 * np.count_nonzero(k == full[-2]):
        full = full[:-1]
    half = full[len(full) // 2 :]
    sel = np.isin(k, half)
    return {
        "rmse": float(np.sqrt(np.mean(e * e))),
        "rmse_last_half": float(np.sqrt(np.mean(e[sel] ** 2))),
        "tau_h_rms": float(np.sqrt(np.mean(tau * tau))),
        "tau_h_peak": float(np.max(np.abs(tau))),
        "cycle_peaks": [float(np.max(np.abs(tau[k == c]))) for c in full],
        "authority": float(np.mean(log.column("authority"))),
        "cycles": len(full),
    }


def run_case(case: dict, predictor: str = "robust", predictor_overrides: dict | None = None) -> dict:
    """SAC and MIP on one case -> the case's figures (JSON-able)."""
    from .scenarios import run_trial

    out = {}
    for ctrl in ("sac", "mip"):
        eng, pilot = _build(case, ctrl, predictor, predictor_overrides)
        log = run_trial(eng, case["duration"])
        out[ctrl] = _cycle_figures(log, pilot)
        out[ctrl]["fault"] = eng.safety.fault
        if ctrl == "mip" and hasattr(eng.predictor, "lead_authority"):
            out[ctrl]["authority"] = eng.predictor.lead_authority  # the robust predictor gates its lead, not eq. 6
    s, m = out["sac"], out["mip"]
    n = min(len(s["cycle_peaks"]), len(m["cycle_peaks"]))
    peak_ratios = [m["cycle_peaks"][i] / s["cycle_peaks"][i] for i in range(n)]
    res = {
        "name": case["name"],
        "preset": case["preset"],
        "family": case["family"],
        "ratio_whole": s["rmse"] / m["rmse"],
        "ratio_last_half": s["rmse_last_half"] / m["rmse_last_half"],
        "tau_h_rms": {"sac": s["tau_h_rms"], "mip": m["tau_h_rms"]},
        "tau_h_peak": {"sac": s["tau_h_peak"], "mip": m["tau_h_peak"]},
        "worst_cycle_peak_ratio": max(peak_ratios),
        "worst_cycle": int(np.argmax(peak_ratios)),
        "cycle_peak_ratios": peak_ratios,
        "rmse": {"sac": {"whole": s["rmse"], "last_half": s["rmse_last_half"]}, "mip": {"whole": m["rmse"], "last_half": m["rmse_last_half"]}},
        "authority": m["authority"],
        "cycles": n,
        "fault": {"sac": s["fault"], "mip": m["fault"]},
        "case": case,
        "predictor": predictor,
    }
    res["passed"] = {
        "rmse": res["ratio_whole"] >= TARGETS["ratio_whole_min"],
        "tau_h_rms": s["tau_h_rms"] >= m["tau_h_rms"],
        "cycle_peaks": res["worst_cycle_peak_ratio"] <= TARGETS["worst_cycle_peak_ratio_max"],
        "no_fault": s["fault"] is None and m["fault"] is None,
    }
    return res


def summarise(results: list[dict]) -> dict:
    """min / median / worst case (named), per preset and overall, and the done-when verdicts."""

    def block(rs):
        if not rs:
            return {}
        lh = np.array([r["ratio_last_half"] for r in rs])
        wh = np.array([r["ratio_whole"] for r in rs])
        pk = np.array([r["worst_cycle_peak_ratio"] for r in rs])
        tr = np.array([r["tau_h_rms"]["sac"] / r["tau_h_rms"]["mip"] for r in rs])
        return {
            "cases": len(rs),
            "ratio_last_half": {"min": float(lh.min()), "median": float(np.median(lh)), "max": float(lh.max())},
            "ratio_whole": {"min": float(wh.min()), "median": float(np.median(wh)), "max": float(wh.max())},
            "tau_h_rms_ratio": {"min": float(tr.min()), "median": float(np.median(tr))},
            "worst_cycle_peak_ratio": {"max": float(pk.max()), "median": float(np.median(pk))},
            "worst_case": rs[int(np.argmin(wh))]["name"],
            "worst_case_last_half": rs[int(np.argmin(lh))]["name"],
            "worst_peak_case": rs[int(np.argmax(pk))]["name"],
            "failed": {k: [r["name"] for r in rs if not r["passed"][k]] for k in rs[0]["passed"]},
        }

    out = {"all": block(results)}
    for p in ("paper", "rig_like"):
        out[p] = block([r for r in results if r["preset"] == p])
    med_p = out["paper"].get("ratio_last_half", {}).get("median", math.nan)
    med_r = out["rig_like"].get("ratio_last_half", {}).get("median", math.nan)
    out["targets"] = TARGETS
    out["verdict"] = {
        "every_case_rmse_le_sac": not out["all"]["failed"]["rmse"],
        "every_case_tau_h_rms_le_sac": not out["all"]["failed"]["tau_h_rms"],
        "every_cycle_peak_le_1.5x_sac": not out["all"]["failed"]["cycle_peaks"],
        "median_last_half_paper_ge_3": bool(med_p >= TARGETS["median_last_half_paper"]),
        "median_last_half_rig_like_ge_1.5": bool(med_r >= TARGETS["median_last_half_rig_like"]),
    }
    return out
