"""Model adequacy: whether the fitted physics explains the data it was fitted to (else its parameters absorb
model error), from the fit's per-profile check, and the model's miss on a recorded table against the rig's
repeatability."""

from __future__ import annotations

import pytest

from learned.orchestration.adequacy import model_adequacy


def _fit(profiles, below=None):
    return {"profiles": [{"profile_id": f"p{i}", "launch_omega_rad_s": w, "fitted": f, "fails": x}
                         for i, (w, f, x) in enumerate(profiles)],
            "regime": {"angle_tol_rad": 0.1, "omega_tol_rad_s": 10.0, "model_fails_below_launch_omega_rad_s": below},
            "estimates": {"friction.coulomb": {"value": 2.686}, "actuator.damping": {"value": 7.39}}}


def test_a_fit_to_profiles_it_cannot_explain_absorbs_model_error():
    # v2-like: every profile fitted, all but one fail: no speed range where the physics holds
    a = model_adequacy(_fit([(85.0, True, True), (90.0, True, True), (97.4, True, True), (98.0, True, False)], 97.9))
    assert a["absorbs"] and a["n_fitted_failing"] == 3 and a["n_fitted"] == 4
    assert "does not explain 3 of the 4 profiles it was fitted to" in a["summary"]
    assert "friction.coulomb 2.686" in a["summary"] and "effective values" in a["summary"]
    # failures confined below a speed: the advice is to fit only above it
    b = model_adequacy(_fit([(80.0, True, True), (83.0, True, True), (90.0, True, False), (95.0, True, False)], 84.7))
    assert b["absorbs"] and "fit.exclude_below 84.7 rad/s: 2 profiles" in b["summary"]


def test_failures_only_where_the_fit_left_profiles_out_absorb_nothing():
    a = model_adequacy(_fit([(80.0, False, True), (90.0, True, False), (95.0, True, False)], 84.7))
    assert not a["absorbs"] and a["n_failing"] == 1
    assert a["summary"].startswith("The fitted physics explains the 2 profiles it was fitted to; 1 profiles left out")
    ok = model_adequacy(_fit([(90.0, True, False)]))
    assert not ok["absorbs"] and "explains every profile" in ok["summary"]
    assert model_adequacy(None) is None and model_adequacy({"profiles": []}) is None


def test_the_recorded_miss_is_set_against_the_rigs_repeatability():
    corr = {"moved_omega_median_rad_s": 0.62, "moved_t_median_s": 1.62e-3}
    rep = {"omega_sd_median_rad_s": 0.31, "t_sd_median_s": 0.54e-3}
    a = model_adequacy(_fit([(90.0, True, False)]), corr, rep)
    assert a["recorded"]["median_abs_error_omega_rad_s"] == pytest.approx(0.62)
    assert "misses the rig by a median 0.62 rad/s and 1.62 ms (2.0x the rig's repeatability of 0.31 rad/s, " \
           "3.0x its 0.54 ms)" in a["summary"]
