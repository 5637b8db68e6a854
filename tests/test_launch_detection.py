"""The launch detector (sysid.data.launch) on synthetic recordings of arms that do different things after launch.

* the virtual rig's post-launch behaviours (sysid.synth.post_launch): continuous at the launch,
  a hard stop rests within its time, a bounce stays on its side of the stop and comes to rest,
  a free arm swings on; specs and bad values;
* full strokes (40 trials per behaviour, the rig's camera noise): read within 1 rad/s of the true
  launch rate for >= 95 % of the trials whether the arm decelerates gently, is stopped within 3 ms
  or 1 ms, bounces on its end stop or swings free, and within 2 rad/s for all;
* braked (mid-stroke, 3-9 rad/s) launches: detected for >= 90 % of the trials, read within 1 rad/s
  for >= 95 % of them and within 2 rad/s for all;
* a slow creep (no kink) is no launch; the bundled datasets read against their truth files;
* a trial whose launch disagrees with its profile's other trials is flagged, by name.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from sysid._errors import InputError
from sysid.data.dataset import Trial, load_dataset
from sysid.data.launch import LaunchSettings
from sysid.data.preprocess import PreprocessConfig, detect_launch, detect_onset, process_trial, process_trials, rate
from sysid.data.table import Where
from sysid.data.trials import inconsistent_launches, summarize_dataset
from sysid.data.validation import Limits, validate_table
from sysid.model.hybrid import FULL_STROKE_EPS
from sysid.synth import V1_PROFILES, RigSettings, run_rig, write_dataset
from sysid.synth.post_launch import Bounce, FreeSwing, GentleStop, HardStop, parse_post_launch
from sysid.synth.profile_sets import RigProfile
from sysid.data.format import ProfileSpec

REPO = Path(__file__).resolve().parents[1]
FPS = 6000.0
#: Ten full-stroke profiles of v1 (79-99 rad/s), 4 trials each.
FULL = tuple(p for p in V1_PROFILES if p.profile_id in ("p01", "p03", "p05", "p07", "p10", "k01", "k04", "k06",
                                                         "k08", "k09"))


def _knots(pid: str, values, dt: float = 0.005) -> RigProfile:
    return RigProfile(pid, ProfileSpec("knots", knot_dt_s=dt, knots_N=tuple(float(v) for v in values)))


#: Commands that release the leg and brake it again: launches of 3.3-8.3 rad/s after 0.02-0.06 rad.
BRAKED = (_knots("b1", [3.0, -3.0] + [3.0] * 50), _knots("b2", [3.0, 0.0, 0.0] + [3.0] * 50),
          _knots("b4", [3.0, -1.0, -1.0] + [3.0] * 50), _knots("b5", [3.0, 1.0, 1.0, 1.0, 1.0] + [3.0] * 50),
          _knots("b6", [3.0, -0.5, -0.5] + [3.0] * 50))


def _loaded(tr) -> Trial:
    """A rig trial as the loader gives it (gaps filled, flagged), without files."""
    frame, _ = validate_table(tr.table, "markers", FPS, Limits(), Where(tr.trial_id, True))
    return Trial(trial_id=tr.trial_id, profile_id=tr.profile_id, file=Path(tr.trial_id), fps=FPS, profile=tr.spec,
                 frames=frame, source="markers")


def _read(params, profiles, trials, seed, post):
    """``(true omega, read omega or NaN, true t, read t)`` per launched trial of a rig run with ``post``."""
    run = run_rig(params, profiles, trials, seed, RigSettings(post_launch=post))
    out = []
    theta_k = float(params.extensor.theta_k)
    for tr in run.trials:
        r = tr.result
        if not r["launched"]:
            continue
        k = process_trial(_loaded(tr))
        full = r["theta_launch_rad"] >= theta_k - FULL_STROKE_EPS
        out.append((full, r["omega_launch_rad_s"], k.omega_launch_rad_s if k.launched else math.nan,
                    tr.trigger_offset_s + r["t_launch_s"], k.t_launch_s))
    return out


# ============================================================================ the rig's behaviours
BEHAVIOURS = [GentleStop(), HardStop(0.001), HardStop(0.003), Bounce(), Bounce(gap_rad=0.1, restitution=0.3),
              FreeSwing()]


@pytest.mark.parametrize("post", BEHAVIOURS, ids=lambda b: b.describe()[:40])
def test_post_launch_motion_is_continuous_and_does_what_it_says(post):
    s = np.arange(0, 0.03, 1e-5)
    th = post.angle(s, 2.0, 85.0, 2.35, 5000.0)
    om = np.gradient(th, s)
    start = post.angle(np.array([0.0, 1e-9]), 2.0, 85.0, 2.35, 5000.0)
    assert start[0] == pytest.approx(2.0, abs=1e-12) and np.diff(start)[0] / 1e-9 == pytest.approx(85.0, abs=1e-3)
    assert np.all(om[: int(2e-4 / 1e-5)] <= 85.0 + 1e-6)               # never faster than at launch
    if isinstance(post, HardStop):
        assert np.all(np.abs(om[s > post.stop_s + 2e-5]) < 1e-9)       # at rest after stop_s
        assert th[-1] == pytest.approx(2.0 + 85.0 * post.stop_s / 2, abs=1e-9)
    elif isinstance(post, Bounce):
        stop = 2.35 if post.gap_rad is None else 2.0 + post.gap_rad
        assert th.max() <= stop + 1e-12 and np.any(om < -10.0)          # rebounds from the stop
        assert th[-1] == pytest.approx(stop, abs=1e-9)                  # and rests on it
    elif isinstance(post, FreeSwing):
        assert om[-2] == pytest.approx(85.0 - post.decel_rad_s2 * s[-2], abs=0.2)
    else:
        assert th[-1] == pytest.approx(2.35, abs=1e-9)                  # gentle: at rest at theta_max


def test_post_launch_specs_and_bad_values():
    assert parse_post_launch("gentle") == GentleStop()
    assert parse_post_launch("hard-stop:0.001") == HardStop(0.001)
    assert parse_post_launch("bounce:0.1:0.3") == Bounce(gap_rad=0.1, restitution=0.3)
    assert parse_post_launch("free") == FreeSwing()
    for spec, msg in (("stop", "unknown behaviour 'stop'"), ("hard-stop:x", "stop_s must be a number, got 'x'"),
                      ("hard-stop:0", "stop_s must be a number > 0"), ("bounce:0.1:1.5", "restitution must be"),
                      ("free:1:2", "free takes at most 1 values")):
        with pytest.raises(InputError, match=msg):
            parse_post_launch(spec)
    with pytest.raises(InputError, match="post_launch must be one of"):
        RigSettings(post_launch="hard")


def test_a_behaviour_is_recorded_in_the_truth_and_readme(params, tmp_path):
    run = run_rig(params, V1_PROFILES[:1], 1, 3, RigSettings(post_launch=HardStop(0.002)))
    assert run.truth["camera"]["post_launch_model"] == {"name": "hard-stop", "stop_s": 0.002}
    assert "post_launch" not in run.truth["settings"]
    write_dataset(tmp_path / "d", run, command="x")
    assert "within 0.002 s (hard stop)" in (tmp_path / "d" / "README.md").read_text()
    default = run_rig(params, V1_PROFILES[:1], 1, 3)
    assert "post_launch_model" not in default.truth["camera"]


# ============================================================================ full strokes
@pytest.mark.parametrize("post", [GentleStop(), HardStop(0.003), Bounce(), FreeSwing(), HardStop(0.001)],
                         ids=["gentle", "hard-stop-3ms", "bounce", "free", "hard-stop-1ms"])
def test_full_strokes_read_within_1_rad_s(params, post, within_1=0.95):
    rows = [r for r in _read(params, FULL, 4, 11, post) if r[0]]
    assert len(rows) >= 40
    err = np.array([r[2] - r[1] for r in rows])
    dt = np.array([r[4] - r[3] for r in rows])
    assert np.all(np.isfinite(err)), "a full stroke read as no launch"
    assert np.mean(np.abs(err) < 1.0) >= within_1, np.sort(np.abs(err))[-5:]
    assert np.all(np.abs(err) < 2.0)
    if not isinstance(post, (FreeSwing, Bounce)):  # a free-flying arm's rate hardly changes: its launch time is ill-defined
        assert np.median(np.abs(dt)) < 0.3e-3 and np.all(np.abs(dt) < 3e-3)


@pytest.mark.parametrize("post", [GentleStop(), HardStop(0.001)], ids=["gentle", "hard-stop-1ms"])
def test_the_noise_free_truth_reads_without_bias(params, post):
    """The pre-launch model fits the real acceleration profile, which falls ever faster into the launch.

    On the rig's noise-free angle (read at the camera's noise level, 1.1e-3 rad) what error is left
    is the model's: a linear theta_ddot over 8 ms read +0.31 (gentle) and +0.44 rad/s (1 ms stop).
    """
    run = run_rig(params, FULL[::2], 2, 11, RigSettings(post_launch=post))
    noise, cfg, err = 1.1e-3, PreprocessConfig(), []
    for tr in run.trials:
        t, theta = tr.t_s, tr.theta_rad
        _, i_on, _ = detect_onset(t, theta, FPS, noise, cfg)
        _, omega, _ = detect_launch(t, theta, rate(theta, FPS, cfg), i_on, FPS, cfg, noise)
        err.append(omega - tr.result["omega_launch_rad_s"])
    assert len(err) == 10 and np.all(np.isfinite(err))
    assert abs(np.mean(err)) < 0.15 and np.max(np.abs(err)) < 0.3, err


def test_launch_settings_are_checked():
    assert LaunchSettings().pre_degree == 3 and PreprocessConfig().launch_settings().pre_s == 0.020
    for bad in ({"pre_degree": 0}, {"pre_degree": 2.0}, {"pre_s": -1.0}, {"post_s": math.nan}, {"scales_s": ()}):
        with pytest.raises(ValueError, match="LaunchSettings: " + next(iter(bad))):
            LaunchSettings(**bad)


# ============================================================================ braked launches
@pytest.mark.parametrize("post", [GentleStop(), HardStop(0.001), HardStop(0.003)], ids=["gentle", "hard-stop-1ms",
                                                                                         "hard-stop-3ms"])
def test_braked_launches_are_detected(params, post):
    rows = [r for r in _read(params, BRAKED, 8, 12, post) if not r[0]]
    assert len(rows) >= 38
    truth = np.array([r[1] for r in rows])
    assert truth.min() > 3.0 and truth.max() < 9.0                      # the braked regime
    read = np.array([r[2] for r in rows])
    found = np.isfinite(read)
    assert found.mean() >= 0.90
    assert np.mean(np.abs(read[found] - truth[found]) < 1.0) >= 0.95
    assert np.all(np.abs(read[found] - truth[found]) < 2.0)


def test_a_creep_without_a_kink_is_no_launch():
    """Slow, smooth motion whose acceleration fades (a creep through a film) and ends moving: no launch."""
    t = np.arange(int(0.2 * FPS)) / FPS
    u = np.clip(t - 0.02, 0.0, None)
    theta = 0.25 + 5.0 * u - 4.0 * (1.0 - np.exp(-u / 0.03)) * 0.03 * 5.0 + 1e-3 * np.sin(40 * u)
    from tests.test_preprocess import trial_of
    k = process_trial(trial_of(theta, t))
    assert k.status == "no_launch"


# ============================================================================ the bundled datasets
@pytest.mark.parametrize("version", ["v1", "v2"])
def test_bundled_datasets_read_against_their_truth(version):
    """The detector against the rig's truth: v1 100 % within 1 rad/s (the hinge fit before it: 60 %), v2 99 % (71 %)."""
    root = REPO / "datasets" / f"virtual-rig-{version}"
    truth = {t["trial_id"]: t for t in json.loads((root / "truth.json").read_text())["trials"]}
    kin, failed = process_trials(load_dataset(root).trials)
    assert failed == []
    err, dt = [], []
    for k in kin:
        tr = truth[k.trial_id]
        if k.profile_id == "k10":                      # fizzles of 0.01-0.08 rad/s: recorded as stuck
            assert k.status == "stuck"
            continue
        assert k.launched and tr["launched"], k.trial_id
        err.append(k.omega_launch_rad_s - tr["omega_launch_rad_s"])
        dt.append(k.t_launch_s - tr["trigger_offset_s"] - tr["t_launch_s"])
    err, dt = np.abs(err), np.abs(dt)
    assert np.mean(err < 1.0) >= 0.95 and np.median(err) < 0.5 and err.max() < 2.0
    assert np.median(dt) < 0.15e-3 and dt.max() < 0.5e-3


# ============================================================================ consistency flag
def _rows(omegas, afters=None, pid="P"):
    afters = afters or [0.05] * len(omegas)
    return [{"trial_id": f"{pid}_t{i + 1}", "profile_id": pid, "omega_launch_rad_s": w, "launch_after_onset_s": a}
            for i, (w, a) in enumerate(zip(omegas, afters))]


def test_inconsistent_launch_is_flagged_by_name():
    flags = inconsistent_launches(_rows([88.1, 88.4, 87.9, 11.2, 88.0]))
    assert [f["trial_id"] for f in flags] == ["P_t4"] and flags[0]["what"] == "rate"
    assert "trial P_t4: launch rate 11.2 rad/s" in flags[0]["message"] and "profile P" in flags[0]["message"]
    assert inconsistent_launches(_rows([88.1, 88.4, 87.9, 89.6, 88.0])) == []           # < 2 rad/s: no flag
    assert inconsistent_launches(_rows([80.0, 84.0, 88.0, 92.0, 95.0])) == []           # a wide profile: no flag
    late = inconsistent_launches(_rows([88.1, 88.4, 87.9, 88.2, 88.0], [0.050, 0.051, 0.050, 0.060, 0.049]))
    assert [(f["trial_id"], f["what"]) for f in late] == [("P_t4", "time")]
    assert inconsistent_launches(_rows([88.0, 11.0])) == []                             # too few to judge


def test_summary_flags_a_braked_launch_among_full_strokes(params, tmp_path):
    """A command at the edge between a braked launch and a full stroke: the summary names the odd trials."""
    edge = _knots("b3", [3.0, 0.0, 0.0, 0.0] + [3.0] * 50)
    run = run_rig(params, (edge,), 8, 2)
    full = [tr.trial_id for tr in run.trials if tr.result["theta_launch_rad"] > 1.9]
    assert 1 <= len(full) <= 3                                           # the minority
    write_dataset(tmp_path / "d", run, command="x")
    summary = summarize_dataset(tmp_path / "d").to_dict()
    flagged = {r["trial_id"] for r in summary["trials"] if r["launch_flag"]}
    # the full strokes read as such are flagged (one that nearly stalls at the brake may read as braked)
    assert flagged and flagged <= set(full)
    assert all(any(f"trial {t}:" in w for w in summary["warnings"]) for t in flagged)
    assert summary["profiles"][0]["n_launch_flags"] == len(flagged) == len(summary["launch_flags"])
