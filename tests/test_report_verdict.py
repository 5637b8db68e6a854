"""The pipeline report's verdict: whether the firmware's table is good to send, and why not."""

from __future__ import annotations

from learned.orchestration.report import _estimate_row, _html, verdict

GOOD = {
    "fit": {"converged": True, "cost": 1.0, "estimates": {}},
    "export": {"hybrid": {"n_profiles": 62, "n_left_out": 2, "model_hash": "ab"}},
    "firmware": {"built": True, "hex": "firmware/build/catapult_player.hex", "flash_bytes": 9700, "ram_bytes": 243},
    "closed_loop": {"hybrid": {"all": {"median_abs_domega_rad_s": 0.47, "median_abs_dt_s": 1.9e-3,
                                       "p95_abs_domega_rad_s": 0.84, "p95_abs_dt_s": 13.3e-3}}},
}
TOL = {"omega_rad_s": 1.5, "t_s": 3e-3}


def _with(**parts):
    rep = {k: (dict(v) if isinstance(v, dict) else v) for k, v in GOOD.items()}
    rep.update(parts)
    return rep


def test_good_table_is_good_to_send():
    v = verdict(GOOD, TOL)
    assert v["ok"] and v["summary"] == "GOOD TO SEND: every check passed"
    assert [c["ok"] for c in v["checks"]] == [True, True, True, True]
    assert "median |dω| 0.47 rad/s (tolerance 1.5)" in v["checks"][3]["detail"]


def test_unconverged_fit_fails_unless_the_closed_loop_verified_the_table():
    v = verdict(_with(fit={"converged": False}, closed_loop=None), TOL)
    assert not v["ok"] and v["summary"].startswith("NOT READY: fit converged failed")
    assert "did NOT converge" in v["checks"][0]["detail"]
    v = verdict(_with(fit={"converged": False}), TOL)
    assert v["ok"] and v["summary"] == "GOOD TO SEND: every check passed; warning: the physics fit did not converge"
    cl = {"hybrid": {"all": {"median_abs_domega_rad_s": 2.0, "median_abs_dt_s": 1e-3}}}
    v = verdict(_with(fit={"converged": False}, closed_loop=cl), TOL)
    assert not v["ok"] and "fit converged" in v["summary"] and "closed loop within tolerance" in v["summary"]


def test_closed_loop_beyond_tolerance_fails():
    cl = {"hybrid": {"all": {"median_abs_domega_rad_s": 2.0, "median_abs_dt_s": 1e-3}}}
    assert not verdict(_with(closed_loop=cl), TOL)["ok"]
    cl = {"hybrid": {"all": {"median_abs_domega_rad_s": 0.4, "median_abs_dt_s": 4e-3}}}
    assert not verdict(_with(closed_loop=cl), TOL)["ok"]
    assert not verdict(_with(export={"hybrid": {"n_profiles": 0, "n_left_out": 64}}), TOL)["ok"]


def test_checks_that_cannot_be_made_are_named_not_passed():
    v = verdict(_with(closed_loop=None, closed_loop_note="dataset has no truth.json", firmware={"built": False,
                                                                                             "note": "avr-gcc missing"}), TOL)
    assert v["ok"] and "not checked: firmware built, closed loop within tolerance" in v["summary"]
    assert v["checks"][3]["detail"].startswith("not verified: no rig truth") and "dataset has no truth.json" in v["checks"][3]["detail"]
    assert any("learned.play" in c for c in v["next_commands"])


def test_interval_wider_than_the_bounds_is_clipped_and_said():
    row = _estimate_row("friction.static", {"value": 2.0, "ci95": [0.17, 36.2], "bounds": [0.57, 14.25]})
    assert row[2:4] == (0.57, 14.25) and "clipped at the lower bound" in row[5] and "upper" in row[5]
    row = _estimate_row("actuator.mass", {"value": 0.003, "ci95": [0.003, 0.004], "bounds": [0.003, 0.075]})
    assert "estimate at a bound" in row[5]
    assert _estimate_row("a", {"value": 1.0, "ci95": [0.9, 1.1], "bounds": [0.2, 5.0]})[5] is None


def test_page_leads_with_the_verdict_and_names_the_firmware_table():
    rep = _with(dataset="d", config="c", total_wall_s=1.0, stages=[], verdict=verdict(GOOD, TOL),
                firmware_table="export/profiles.h (the hybrid model's table)", export_report="quantisation 0.5 count")
    page = _html(rep, {})
    assert page.index("Verdict") < page.index("Stages")
    assert "GOOD TO SEND" in page and "export/profiles.h (the hybrid model" in page and "quantisation 0.5 count" in page
