"""Preprocessing and alignment (sysid.data.preprocess, sysid.data.alignment) against motions with known answers."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sysid.data.alignment import align_trials
from sysid.data.dataset import Trial
from sysid.data.format import ProfileSpec
from sysid.data.preprocess import (PreprocessConfig, detect_launch, detect_onset, noise_std, process_trial, rate,
                                   rate_noise_std, theta_from_markers)

FPS = 6000.0
T_REL, T_L, TH0, ACC, DEC, TH_MAX = 0.02, 0.05, 0.25, 1200.0, 12000.0, 2.35


def motion(t: np.ndarray, t_rel: float = T_REL, t_l: float = T_L) -> tuple[np.ndarray, np.ndarray]:
    """Rest, constant acceleration from ``t_rel`` to ``t_l`` (the launch), uniform deceleration to rest."""
    s = np.clip(t - t_rel, 0.0, t_l - t_rel)
    th = TH0 + 0.5 * ACC * s * s
    om = ACC * s
    om_l = ACC * (t_l - t_rel)
    after = np.clip(t - t_l, 0.0, om_l / DEC)
    th = th + om_l * after - 0.5 * DEC * after * after
    om = np.where(t > t_l, np.maximum(om_l - DEC * (t - t_l), 0.0), om)
    return th, om


def markers(theta: np.ndarray, rot: float, off, noise: float, rng, r_base=35.0, r_arm=45.0):
    n = theta.size
    R = np.array([[math.cos(rot), -math.sin(rot)], [math.sin(rot), math.cos(rot)]])
    pts = [np.zeros((n, 2)), np.tile([r_base, 0.0], (n, 1)), r_arm * np.stack([np.cos(theta), np.sin(theta)], 1)]
    return [p @ R.T + np.asarray(off) + rng.normal(0, noise, (n, 2)) for p in pts]


def trial_of(theta: np.ndarray, t: np.ndarray, rot=0.3, off=(100.0, 60.0), noise=0.05, seed=0, tid="x", pid="P"):
    rng = np.random.default_rng(seed)
    pv, bs, arm = markers(theta, rot, off, noise, rng)
    cols = {"t_s": t}
    for name, m in zip(("pivot", "base", "arm"), (pv, bs, arm)):
        cols[f"{name}_x_mm"], cols[f"{name}_y_mm"] = m[:, 0], m[:, 1]
    fr = pd.DataFrame(cols)
    fr["interpolated"] = False
    return Trial(trial_id=tid, profile_id=pid, file=Path(f"{tid}.csv"), fps=FPS, profile=ProfileSpec("poly", 3, 0.1, 2),
                 frames=fr, source="markers")


@settings(max_examples=60, deadline=None)
@given(rot=st.floats(-math.pi, math.pi), ox=st.floats(-500, 500), oy=st.floats(-500, 500),
       th=st.floats(-3.0, 3.0))
def test_theta_is_invariant_to_image_rotation_and_offset(rot, ox, oy, th):
    theta = np.array([th, th + 0.1])
    pv, bs, arm = markers(theta, rot, (ox, oy), 0.0, np.random.default_rng(0))
    np.testing.assert_allclose(theta_from_markers(pv, bs, arm), theta, atol=1e-9)


def test_theta_unwraps_and_femur_median_ignores_pivot_jitter():
    t = np.arange(400) / FPS
    theta = np.linspace(2.5, 3.8, t.size)                       # crosses +pi
    rng = np.random.default_rng(1)
    pv, bs, arm = markers(theta, 0.0, (0.0, 0.0), 0.0, rng)
    pv_j = pv + rng.normal(0, 0.3, pv.shape)                     # 0.3 mm knee jitter
    bs_j = bs + rng.normal(0, 0.3, bs.shape)
    np.testing.assert_allclose(theta_from_markers(pv, bs, arm), theta, atol=1e-12)
    med = theta_from_markers(pv_j, bs_j, arm, femur="median")
    raw = theta_from_markers(pv_j, bs_j, arm, femur="frame")
    run = theta_from_markers(pv_j, bs_j, arm, femur=51)
    err = lambda a: float(np.std(a - theta))  # noqa: E731
    assert err(med) < 0.1 * err(raw) and err(run) < 0.3 * err(raw)
    with pytest.raises(ValueError, match="femur must be"):
        theta_from_markers(pv, bs, arm, femur="mean")


def test_savgol_rate_and_noise_estimates():
    cfg = PreprocessConfig()
    assert cfg.window_frames(FPS) == 25
    t = np.arange(1200) / FPS
    theta = 0.3 + 0.2 * np.sin(2 * math.pi * 8 * t)
    rng = np.random.default_rng(2)
    sigma = 1e-3
    noisy = theta + rng.normal(0, sigma, t.size)
    om = rate(noisy, FPS)
    true = 0.2 * 2 * math.pi * 8 * np.cos(2 * math.pi * 8 * t)
    assert noise_std(noisy) == pytest.approx(sigma, rel=0.1)
    resid = (om - true)[30:-30]
    assert np.std(resid) == pytest.approx(rate_noise_std(sigma, FPS), rel=0.15)
    assert abs(np.mean(resid)) < 0.1


def test_onset_and_launch_of_a_known_motion():
    t = np.arange(int(0.09 * FPS)) / FPS
    theta, om = motion(t)
    tr = trial_of(theta, t, noise=0.05)
    k = process_trial(tr)
    assert k.status == "launched" and k.launched
    assert k.theta_rest_rad == pytest.approx(TH0, abs=1e-3)
    assert k.noise_rad == pytest.approx(0.05 / 45.0, rel=0.25)
    # the onset lags the release by the time needed to turn by the threshold: sqrt(2 thr / ACC)
    thr = max(8 * k.noise_rad, 0.005)
    assert k.t_onset_s == pytest.approx(T_REL + math.sqrt(2 * thr / ACC), abs=0.7e-3)
    assert k.t_launch_s == pytest.approx(T_L, abs=0.2e-3)
    assert k.omega_launch_rad_s == pytest.approx(ACC * (T_L - T_REL), abs=1.5)
    assert k.theta_launch_rad == pytest.approx(TH0 + 0.5 * ACC * (T_L - T_REL) ** 2, abs=0.02)
    frame = k.frame()
    assert list(frame.columns) == ["t_s", "theta_rad", "theta_dot_rad_s", "interpolated"]


def test_stuck_and_no_launch_are_valid_states():
    t = np.arange(600) / FPS
    stuck = process_trial(trial_of(np.full(t.size, TH0), t))
    assert stuck.status == "stuck" and not stuck.launched and math.isnan(stuck.t_onset_s) and math.isnan(stuck.t_launch_s)
    theta, _ = motion(t, t_rel=0.03, t_l=1.0)                    # still accelerating at the end
    moving = process_trial(trial_of(theta, t))
    assert moving.status == "no_launch" and math.isfinite(moving.t_onset_s) and math.isnan(moving.omega_launch_rad_s)


def test_detect_functions_directly():
    t = np.arange(540) / FPS
    theta, om = motion(t)
    t_on, i_on, rest = detect_onset(t, theta, FPS, 0.0)
    assert rest == TH0 and t[i_on] >= t_on >= T_REL
    t_l, om_l, th_l = detect_launch(t, theta, rate(theta, FPS), i_on, FPS)
    assert t_l == pytest.approx(T_L, abs=2e-5) and om_l == pytest.approx(36.0, abs=0.05)
    assert detect_launch(t, theta, om, -1, FPS)[0] != detect_launch(t, theta, om, -1, FPS)[0]   # NaN


def test_alignment_recovers_offsets_envelope_and_spread():
    t = np.arange(int(0.1 * FPS)) / FPS
    offsets = [0.0, 0.0031, 0.0123, 0.0207]
    kin = []
    for j, off in enumerate(offsets):
        theta, _ = motion(t, t_rel=T_REL + off, t_l=T_L + off)
        kin.append(process_trial(trial_of(theta, t, seed=j, tid=f"t{j}")))
    stuck = process_trial(trial_of(np.full(t.size, TH0), t, tid="s"))
    al = align_trials(kin + [stuck])
    assert al.trial_ids == ("t0", "t1", "t2", "t3") and al.excluded == (("s", "stuck"),)
    np.testing.assert_allclose(al.shift_s - al.shift_s[0], offsets, atol=6e-5)   # < 0.4 frame
    assert abs(al.t_onset_s.mean()) < 1e-12
    env = al.envelope()
    assert list(env.columns) == ["t_s", "theta_min", "theta_max", "theta_mean", "theta_dot_min", "theta_dot_max",
                                 "theta_dot_mean"]
    assert (env["theta_min"] <= env["theta_mean"]).all() and (env["theta_mean"] <= env["theta_max"]).all()
    sp = al.spread()
    assert sp.theta_rad < 0.01 and sp.theta_dot_rad_s < 3.0 and sp.t_launch_s < 0.5e-3
    assert sp.window_s[1] < al.t_launch_s.min()


def test_spread_measures_a_known_difference():
    t = np.arange(int(0.09 * FPS)) / FPS
    kin = []
    for j, scale in enumerate([1.0, 1.05]):
        s = np.clip(t - T_REL, 0.0, T_L - T_REL)
        theta = TH0 + 0.5 * ACC * scale * s * s
        om_l = ACC * scale * (T_L - T_REL)
        after = np.clip(t - T_L, 0.0, om_l / DEC)
        theta = theta + om_l * after - 0.5 * DEC * after ** 2
        kin.append(process_trial(trial_of(theta, t, noise=0.0, tid=f"t{j}")))
    sp = align_trials(kin).spread()
    assert sp.omega_launch_rad_s == pytest.approx(0.05 * 36.0, abs=0.3)
    assert 0.0 < sp.theta_rad < 0.05


def test_align_rejects_mixed_profiles():
    t = np.arange(600) / FPS
    a = process_trial(trial_of(motion(t)[0], t, pid="A"))
    b = process_trial(trial_of(motion(t)[0], t, pid="B"))
    from sysid.data.format import DatasetError

    with pytest.raises(DatasetError, match=r"trials of several profiles \(A, B\)"):
        align_trials([a, b])
