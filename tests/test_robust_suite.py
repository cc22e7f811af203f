"""``mipexo robustness``: seeded cases, the contracted JSON keys, the plot."""

from __future__ import annotations

import json

from sim.robustness import FAMILIES, make_cases


def test_cases_are_seeded_and_cover_every_family_on_both_presets():
    a, b = make_cases(48, 3), make_cases(48, 3)
    assert a == b and make_cases(48, 4) != a
    assert {c["family"] for c in a} == set(FAMILIES)
    for fam in FAMILIES:
        assert {c["preset"] for c in a if c["family"] == fam} == {"paper", "rig_like"}
    errs = [c["k_hat_error"]["k_c"] for c in a]
    assert min(errs) == -0.3 and max(errs) == 0.3
    periods = [c["pilot"]["period"] for c in a if "period" in c["pilot"]]
    assert all(abs(p * 1000 - round(p * 1000)) > 1e-6 for p in periods)  # no whole-tick periods


def test_robustness_cli_writes_the_contracted_json_and_a_png(tmp_path):
    from console.cli import main

    out = tmp_path / "r.json"
    assert main(["robustness", "--cases", "2", "--duration", "4", "--jobs", "1", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert len(doc["cases"]) == 2
    for c in doc["cases"]:
        for k in ("name", "preset", "ratio_whole", "ratio_last_half", "worst_cycle_peak_ratio", "authority"):
            assert k in c
        assert set(c["tau_h_rms"]) == {"sac", "mip"}
        assert c["ratio_whole"] > 0 and c["worst_cycle_peak_ratio"] > 0
    s = doc["summary"]
    assert {"all", "paper", "rig_like", "verdict"} <= set(s)
    assert s["all"]["worst_case"] in {c["name"] for c in doc["cases"]}
    png = out.with_suffix(".png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
