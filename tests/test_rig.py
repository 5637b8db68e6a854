"""The virtual rig (sysid.rig), the bundled dataset and the dataset CLIs.

* the rig's friction law: even, smooth, breakaway = static, slope bound;
* mixed poly/knots batches simulate as their separate batches do;
* the rig's low-speed effect: slow releases launch much later than the plain config model,
  fast ones change little;
* round trip rig -> files -> loader -> preprocessing recovers theta(t) within the noise;
* byte-for-byte reproducibility, and the bundled ``datasets/virtual-rig-v1`` as shipped;
* ``python -m sysid.rig`` and ``python -m sysid.plot_trials``: exit codes, one-line errors.
"""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

import sysid
from sysid._cli import run_cli
from sysid.data.dataset import load_dataset
from sysid.data.format import MANIFEST_COLUMNS, MARKER_COLUMNS, ProfileSpec
from sysid.model.friction import LAW_NAMES, LowSpeedFriction
from sysid.model.profiles import batch_profile
from sysid.data.alignment import align_trials
from sysid.data.preprocess import process_trials
from sysid.synth import (RIG_LAW, V1_PROFILES, V2_FILM, V2_PROFILES, RigSettings, compare_with_plain, parse_profiles,
                         run_rig, write_dataset)
from sysid.model.rotor import RotorModel
from sysid.solver.simulator import simulate

REPO = Path(__file__).resolve().parents[1]
BUNDLE = REPO / "datasets" / "virtual-rig-v1"
BUNDLE_SEED = 20240611
BUNDLE_COMMAND = ("python -m sysid.rig --config configs/catapult.yaml --profiles v1 --trials 5 --seed 20240611 "
                  "--out datasets/virtual-rig-v1")
BUNDLE_V2 = REPO / "datasets" / "virtual-rig-v2"
BUNDLE_V2_SEED = 20261215
BUNDLE_V2_COMMAND = ("python -m sysid.rig --config configs/catapult.yaml --profiles v2 --trials 5 --seed 20261215 "
                     "--out datasets/virtual-rig-v2 --kappa 2.5 --lam 14")
SMALL = (V1_PROFILES[0], V1_PROFILES[11])          # p01 (poly, fast) and k02 (knots, fastest)


def by_id(*ids):
    return tuple(p for p in V1_PROFILES if p.profile_id in ids)


# ============================================================================ friction law
def test_rig_law_is_an_object_of_the_parameter_set_and_physical(params):
    assert RIG_LAW == LowSpeedFriction.name and RIG_LAW not in LAW_NAMES       # never a parameter-file name
    p = params.with_friction_law(RigSettings().law())
    law = p.friction.law
    assert law == LowSpeedFriction(kappa=5.0, lam=3.0) and str(law) == RIG_LAW and params.friction.law.name == "coulomb"
    v = np.linspace(-3.0, 3.0, 6001)
    F = law.kinetic(v, p)
    np.testing.assert_allclose(F, F[::-1], rtol=0, atol=1e-12)                      # even
    assert law.kinetic(0.0, p) == pytest.approx(law.static(p)) and law.static(p) == params.friction.static
    slope = np.abs(np.diff(F) / np.diff(v))
    assert slope.max() <= law.max_slope(p)                                           # the step-limit bound holds
    # smooth: the slope changes by O(h) between grid points (a kink would leave an O(1) jump)
    jumps = []
    for h in (1e-3, 5e-4, 2.5e-4):
        vv = np.arange(-0.5, 0.5 + h / 2, h)
        jumps.append(np.abs(np.diff(np.diff(law.kinetic(vv, p)) / h)).max())
    assert jumps[1] < 0.6 * jumps[0] and jumps[2] < 0.6 * jumps[1]
    # strongest at low speed: a drag peak of ~2 N near 0.1 m/s, back to Coulomb at launch speeds
    peak_v = v[v > 0][np.argmax(F[v > 0])]
    assert 0.03 < peak_v < 0.2 and law.film_peak(p) == pytest.approx(F.max() - params.friction.coulomb, abs=0.05)
    assert 1.5 < law.film_peak(p) < 2.5
    assert law.kinetic(1.0, p) == pytest.approx(params.friction.coulomb, abs=1e-6)
    vt = torch.tensor([0.0, 0.1, 1.0], dtype=torch.float64)
    np.testing.assert_allclose(law.kinetic(vt, p).numpy(), law.kinetic(vt.numpy(), p))
    with pytest.raises(sysid.InputError, match="kappa must be >= 0"):
        LowSpeedFriction(-1.0, 3.0)


def test_mixed_batch_equals_separate_batches(params):
    specs = [p.spec for p in V1_PROFILES[:3] + V1_PROFILES[10:13]]
    mixed = simulate(RotorModel(), params, batch_profile(specs))
    poly = simulate(RotorModel(), params, batch_profile(specs[:3]))
    knots = simulate(RotorModel(), params, batch_profile(specs[3:]))
    np.testing.assert_allclose(mixed.t_launch.numpy(), np.concatenate([poly.t_launch.numpy(), knots.t_launch.numpy()]),
                               atol=1e-12)
    np.testing.assert_allclose(mixed.omega_launch.numpy(),
                               np.concatenate([poly.omega_launch.numpy(), knots.omega_launch.numpy()]), atol=1e-9)
    with pytest.raises(sysid.InputError, match="share knot_dt_s"):
        batch_profile([ProfileSpec("knots", knot_dt_s=0.005, knots_N=(1.0,)), ProfileSpec("knots", knot_dt_s=0.01, knots_N=(1.0,))])


def test_rig_effect_slow_releases_later_fast_ones_unchanged(params):
    slow = ("p09", "p10", "k07", "k09")                  # plain model: 82-84 rad/s (command stays > ~1 N)
    fast = ("p01", "k01", "k02", "k03", "k05")           # plain model: 89-99 rad/s (command drops to <= 0)
    df = compare_with_plain(params, by_id(*slow, *fast, "k10")).set_index("profile_id")
    dt = (df.rig_t_launch_s - df.plain_t_launch_s) * 1e3
    dw = df.rig_omega_rad_s - df.plain_omega_rad_s
    for pid in slow:
        assert df.loc[pid, "plain_omega_rad_s"] < 85.0 and dt[pid] > 25.0, pid   # tens of ms later
    for pid in fast:
        assert df.loc[pid, "plain_omega_rad_s"] > 89.0 and 0.0 < dt[pid] < 8.0 and abs(dw[pid]) < 0.2, pid
    # the plain model's slowest full stroke (79.8 rad/s) creeps, then stops when the command rises: stuck
    assert df.loc["k10", "plain_omega_rad_s"] == pytest.approx(79.79, abs=0.05)
    assert df.loc["k10", "rig_omega_rad_s"] < 1.0


def test_v2_film_launches_slow_releases_below_80_and_fast_ones_near_the_model(params):
    """v2's film (kappa 2.5, lam 14) drags into the stroke: held commands >= 1.5 N launch < 80 rad/s."""
    settings = RigSettings(kappa=V2_FILM[0], lam=V2_FILM[1])
    assert settings.version == "v2" and RigSettings().version == "v1"
    ids = ("k01", "k02", "k03", "k09", "h20", "h24", "h25")
    df = compare_with_plain(params, tuple(p for p in V2_PROFILES if p.profile_id in ids), settings).set_index("profile_id")
    dt = (df.rig_t_launch_s - df.plain_t_launch_s) * 1e3
    for pid in ("k01", "k02", "k03"):                  # fast drops: a few ms and 1-4 rad/s
        assert df.loc[pid, "rig_omega_rad_s"] > 88.0 and 0.0 < dt[pid] < 20.0, pid
    for pid in ("k09", "h20", "h24", "h25"):           # the model says 81-83 rad/s; the rig creeps, then launches slower
        assert df.loc[pid, "plain_omega_rad_s"] > 80.5, pid
        assert df.loc[pid, "rig_omega_rad_s"] < 79.0 and dt[pid] > 40.0, pid


def test_parse_profiles():
    assert parse_profiles("v1") == V1_PROFILES and len(V1_PROFILES) == 20
    assert parse_profiles("v2") == V2_PROFILES and len(V2_PROFILES) == 30 and V2_PROFILES[:20] == V1_PROFILES
    ps = parse_profiles("poly:0.1:2,knots:3;3;-3@0.01,poly:0.2:1:2.5")
    assert [p.profile_id for p in ps] == ["p01", "k02", "p03"]
    assert ps[1].spec == ProfileSpec("knots", knot_dt_s=0.01, knots_N=(3.0, 3.0, -3.0))
    assert ps[2].spec.f0_N == 2.5
    for bad, msg in [("ramp:1", r"unknown profile kind 'ramp'"), ("poly:0.1", r"expected poly:T_D:N\[:F0\]"),
                     ("poly:-1:2", r"t_d_s and n must be > 0"), ("knots:3;x", r"knot 2 must be a number"),
                     ("", "empty")]:
        with pytest.raises(sysid.InputError, match=msg):
            parse_profiles(bad)


# ============================================================================ round trip
def test_round_trip_recovers_theta_within_noise(params, tmp_path):
    settings = RigSettings()
    run = run_rig(params, SMALL, 2, seed=7, settings=settings)
    write_dataset(tmp_path / "ds", run, command="test")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = load_dataset(tmp_path / "ds")
    assert len(ds) == 4 and ds.rejected == () and ds.synthetic
    kin, failed = process_trials(ds.trials)
    assert failed == []
    sigma = settings.noise_mm / settings.r_arm_mm                                   # rad, per frame
    truth = {t["trial_id"]: t for t in json.loads((tmp_path / "ds" / "truth.json").read_text())["trials"]}
    for k, rt in zip(kin, run.trials):
        assert k.trial_id == rt.trial_id
        i0 = int(round(k.t_s[0] * settings.fps))                                    # leading dropouts are trimmed
        np.testing.assert_allclose(k.t_s, rt.t_s[i0:i0 + k.t_s.size], atol=1e-7)
        true = np.interp(k.t_s, rt.t_s, rt.theta_rad)
        res = k.theta_rad - true
        assert np.std(res) == pytest.approx(sigma, rel=0.3)
        assert np.abs(res).max() < 7 * sigma
        assert k.noise_rad == pytest.approx(sigma, rel=0.3)
        # launch and onset, against the simulator's truth (camera time = simulation time + trigger offset)
        tr = truth[k.trial_id]
        assert k.launched and tr["launched"]
        assert k.t_launch_s == pytest.approx(tr["trigger_offset_s"] + tr["t_launch_s"], abs=0.6e-3)
        assert k.omega_launch_rad_s == pytest.approx(tr["omega_launch_rad_s"], abs=4.0)
        assert tr["trigger_offset_s"] + tr["t_release_s"] < k.t_onset_s < k.t_launch_s
        assert 0.005 <= tr["trigger_offset_s"] <= 0.025


def test_noise_free_rig_round_trip_is_exact_to_rounding(params, tmp_path):
    settings = RigSettings(noise_mm=0.0, dropouts_per_s=(0.0, 0.0, 0.0), pivot_jitter_mm=0.0)
    run = run_rig(params, SMALL[:1], 1, seed=3, settings=settings)
    write_dataset(tmp_path / "ds", run)
    tr = load_dataset(tmp_path / "ds").trials[0]
    kin = process_trials([tr])[0][0]
    np.testing.assert_allclose(kin.theta_rad, run.trials[0].theta_rad, atol=1e-5)     # 1e-4 mm / 45 mm
    # before the command the leg rests at theta0, after launch it comes to rest at theta_max
    th = run.trials[0].theta_rad
    assert th[0] == pytest.approx(params.leg.theta0) and th[-1] == pytest.approx(params.leg.theta_max, abs=1e-9)


def test_files_hold_the_format_and_never_the_truth(params, tmp_path):
    run = run_rig(params, SMALL, 1, seed=5)
    write_dataset(tmp_path / "ds", run)
    man = pd.read_csv(tmp_path / "ds" / "manifest.csv", dtype=str, keep_default_na=False)
    assert list(man.columns) == [*MANIFEST_COLUMNS, "notes"]
    assert man["notes"].str.startswith("synthetic: virtual rig").all()
    for f in man["file"]:
        cols = pd.read_csv(tmp_path / "ds" / f, nrows=1).columns
        assert list(cols) == ["t_s", *MARKER_COLUMNS]
    text = (tmp_path / "ds" / "manifest.csv").read_text() + (tmp_path / "ds" / "README.md").read_text()
    for word in ("kappa", "lam", RIG_LAW, "trigger_offset", "omega_launch"):
        assert word not in text
    truth = json.loads((tmp_path / "ds" / "truth.json").read_text())
    assert truth["friction_law"]["name"] == RIG_LAW and len(truth["trials"]) == 2


def test_rig_is_reproducible_byte_for_byte(params, tmp_path):
    for d in ("a", "b"):
        write_dataset(tmp_path / d, run_rig(params, SMALL, 2, seed=11), command="same")
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert len(files) == 4 + 3
    for f in files:
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f
    other = run_rig(params, SMALL, 2, seed=12)
    assert not np.array_equal(other.trials[0].table["arm_x_mm"].to_numpy(), run_rig(params, SMALL, 2, seed=11).trials[0].table["arm_x_mm"].to_numpy())


def test_parquet_format_gives_the_same_trials(params, tmp_path):
    pytest.importorskip("pyarrow")
    run = run_rig(params, SMALL[:1], 1, seed=2)
    write_dataset(tmp_path / "gz", run)
    write_dataset(tmp_path / "pq", run, fmt="parquet")
    write_dataset(tmp_path / "csv", run, fmt="csv")
    a, b, c = (load_dataset(tmp_path / d).trials[0] for d in ("gz", "pq", "csv"))
    pd.testing.assert_frame_equal(a.frames, b.frames, check_exact=True)
    pd.testing.assert_frame_equal(a.frames, c.frames, check_exact=True)


# ============================================================================ the bundled dataset
def test_bundled_dataset_loads_clean_with_the_papers_spread():
    assert BUNDLE.is_dir(), "datasets/virtual-rig-v1 is missing (regenerate it, see its README)"
    size = sum(p.stat().st_size for p in BUNDLE.rglob("*") if p.is_file())
    assert size < 4e6
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = load_dataset(BUNDLE)
    assert len(ds) == 100 and ds.rejected == () and ds.synthetic and len(ds.profile_ids) == 20
    assert {t.profile.kind for t in ds.trials} == {"poly", "knots"}
    assert BUNDLE_COMMAND in (BUNDLE / "README.md").read_text()
    kin, failed = process_trials(ds.trials)
    assert failed == []
    status = {k.trial_id: k.status for k in kin}
    assert all(status[f"k10_t{j}"] == "stuck" for j in range(1, 6))                 # a stuck release, valid data
    for pid in ds.profile_ids:
        al = align_trials([k for k in kin if k.profile_id == pid])
        if pid == "k10":
            assert al.n_trials == 0
            continue
        sp = al.spread()
        assert al.n_trials == 5 and sp.theta_rad < 0.15 and sp.theta_dot_rad_s < 5.0, pid
    omegas = [k.omega_launch_rad_s for k in kin if k.launched]
    assert min(omegas) < 85.0 and max(omegas) > 95.0


@pytest.mark.parametrize("version", ["v1", pytest.param("v2", marks=pytest.mark.slow)])
def test_bundled_dataset_regenerates_byte_for_byte(params, tmp_path, version):
    bundle, profiles, seed, settings, command = {
        "v1": (BUNDLE, V1_PROFILES, BUNDLE_SEED, RigSettings(), BUNDLE_COMMAND),
        "v2": (BUNDLE_V2, V2_PROFILES, BUNDLE_V2_SEED, RigSettings(kappa=V2_FILM[0], lam=V2_FILM[1]), BUNDLE_V2_COMMAND),
    }[version]
    run = run_rig(params, profiles, 5, seed, settings)
    write_dataset(tmp_path / version, run, command=command)
    files = sorted(p.relative_to(bundle) for p in bundle.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path / version) for p in (tmp_path / version).rglob("*") if p.is_file())
    for f in files:
        a, b = (bundle / f).read_bytes(), (tmp_path / version / f).read_bytes()
        if f.suffix == ".json":
            # the generator's truth holds full-precision floats whose last digit depends on the CPU and
            # the numpy build (exp, log of the per-trial draws): equal to a relative 1e-12
            _assert_same_numbers(json.loads(a), json.loads(b), str(f))
        else:
            assert a == b, f                       # recordings, manifest, README: byte for byte


def _assert_same_numbers(a, b, where: str) -> None:
    """``a == b`` for JSON values, floats to a relative 1e-12 (everything else exactly)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and sorted(a) == sorted(b), where
        for k in a:
            _assert_same_numbers(a[k], b[k], f"{where}/{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same_numbers(x, y, f"{where}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        assert isinstance(a, (int, float)) and isinstance(b, (int, float)), where
        assert a == pytest.approx(b, rel=1e-12, abs=1e-300), where
    else:
        assert a == b, where


def test_same_numbers_check_can_fail():
    _assert_same_numbers({"a": [1.0, 2]}, {"a": [1.0 + 1e-15, 2]}, "x")
    for other in ({"a": [1.0 + 1e-9, 2]}, {"a": [1.0, 3]}, {"b": [1.0, 2]}, {"a": [1.0]}):
        with pytest.raises(AssertionError):
            _assert_same_numbers({"a": [1.0, 2]}, other, "x")


def test_bundled_v2_dataset_has_the_papers_failing_regime():
    """v2: launches below 80 rad/s from slow releases, fast ones above 85; five trials of every launching profile."""
    assert BUNDLE_V2.is_dir(), "datasets/virtual-rig-v2 is missing (regenerate it, see its README)"
    assert sum(p.stat().st_size for p in BUNDLE_V2.rglob("*") if p.is_file()) < 5e6
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = load_dataset(BUNDLE_V2)
    assert len(ds) == 150 and ds.rejected == () and ds.synthetic and len(ds.profile_ids) == 30
    assert BUNDLE_V2_COMMAND in (BUNDLE_V2 / "README.md").read_text()
    assert json.loads((BUNDLE_V2 / "truth.json").read_text())["generator"] == "sysid.rig (virtual rig v2)"
    kin, failed = process_trials(ds.trials)
    assert failed == []
    med = {}
    for pid in ds.profile_ids:
        w = [k.omega_launch_rad_s for k in kin if k.profile_id == pid and k.launched]
        if len(w) >= 3:
            med[pid] = float(np.median(w))
    assert "k10" not in med                                         # still a stuck release
    low = [p for p, w in med.items() if w < 80.0]
    assert len(low) >= 5 and {"k09", "h24", "h25"} <= set(low)
    assert sum(w > 85.0 for w in med.values()) >= 10 and max(med.values()) > 95.0


# ============================================================================ command lines
def _run(main, argv, capsys):
    with pytest.raises(SystemExit) as info:
        run_cli(main, argv)
    out = capsys.readouterr()
    return info.value.code, out.out, out.err


@pytest.mark.parametrize("argv, message", [
    (["--profiles", "v1", "--trials", "0", "--seed", "1", "--out", "{d}"], "error: --trials must be between 1 and 10000, got 0"),
    (["--profiles", "v1", "--trials", "2", "--seed", "x", "--out", "{d}"], "error: --seed must be an integer, got 'x'"),
    (["--profiles", "ramp:1", "--seed", "1", "--out", "{d}"],
     "error: --profiles: item 1 ('ramp:1'): unknown profile kind 'ramp' (expected poly or knots)"),
    (["--profiles", "v1", "--seed", "1", "--out", "{d}", "--table-format", "xlsx"],
     "error: --table-format must be csv.gz, csv or parquet, got 'xlsx'"),
    (["--profiles", "missing.yaml", "--seed", "1", "--out", "{d}"], "error: --profiles: 'missing.yaml' not found"),
    (["--profiles", "v1", "--seed", "1"], "error: the following arguments are required: --out"),
    (["--profiles", "v2", "--seed", "1", "--out", "{d}", "--kappa", "-1"],
     "error: LowSpeedFriction: kappa must be >= 0 and lam > 0, got -1.0, 3.0"),
    (["--profiles", "v2", "--seed", "1", "--out", "{d}", "--lam", "fast"], "error: --lam must be a number, got 'fast'"),
])
def test_rig_cli_bad_input(tmp_path, capsys, argv, message):
    from sysid.rig import main

    argv = [a.replace("{d}", str(tmp_path / "out")) for a in argv]
    code, out, err = _run(main, argv, capsys)
    assert code == 2 and err == message + "\n" and out == ""
    assert not (tmp_path / "out").exists()


def test_rig_cli_refuses_a_foreign_dataset(tmp_path, capsys):
    from sysid.rig import main

    (tmp_path / "lab").mkdir()
    (tmp_path / "lab" / "manifest.csv").write_text(",".join(MANIFEST_COLUMNS) + ",notes\na,A,x.csv,6000,poly,3,1,1,,,lab\n")
    code, _, err = _run(main, ["--profiles", "poly:0.05:2", "--seed", "1", "--out", str(tmp_path / "lab")], capsys)
    assert code == 2 and "holds a dataset that the virtual rig did not make" in err


def _bad_dataset(params, root: Path) -> Path:
    run = run_rig(params, SMALL[:1], 3, seed=4)
    write_dataset(root, run)
    t2 = root / "trials" / "p01_t2.csv.gz"
    t2.write_bytes(b"garbage")
    man = root / "manifest.csv"
    man.write_text(man.read_text().replace("p01_t3,p01,trials/p01_t3.csv.gz,6000,poly",
                                           "p01_t3,p01,trials/p01_t3.csv.gz,6000,ramp"))
    return root


def test_plot_trials_cli(params, tmp_path):
    root = _bad_dataset(params, tmp_path / "ds")
    out = tmp_path / "fig.png"
    cmd = [sys.executable, "-m", "sysid.plot_trials", "--dataset", str(root), "--out", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=120)
    assert r.returncode == 0, r.stderr
    err = r.stderr.strip().splitlines()
    assert err == [f"warning: {root / 'trials' / 'p01_t2.csv.gz'}: skipped: not a valid gzip file (no gzip header: it starts with b'ga')",
                   f"warning: {root / 'trials' / 'p01_t3.csv.gz'}: skipped: {root / 'manifest.csv'}: line 4: unknown "
                   f"profile_kind 'ramp' (expected poly or knots)"]
    assert r.stdout == f"wrote {out}: 1 trials of 1 profile (0 without launch, 2 rejected)\n"
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_trials_cli_exit_codes(params, tmp_path, capsys):
    from sysid.plot_trials import main

    root = _bad_dataset(params, tmp_path / "ds")
    (root / "trials" / "p01_t1.csv.gz").write_bytes(b"")
    code, out, err = _run(main, ["--dataset", str(root), "--out", str(tmp_path / "f.png")], capsys)
    assert code == 2 and out == ""
    # no usable trial is bad input: one line, with the count and the first reason
    assert err == (f"error: no usable trial in {root} (3 rejected; first: {root / 'trials' / 'p01_t1.csv.gz'}: "
                   f"skipped: not a valid gzip file (empty))\n")
    assert not (tmp_path / "f.png").exists()
    code, _, err = _run(main, ["--dataset", str(BUNDLE), "--profile", "zz", "--out", str(tmp_path / "f.png")], capsys)
    assert code == 2 and err.startswith("error: --profile: no profile 'zz' in ")
    code, _, err = _run(main, ["--dataset", str(tmp_path / "none"), "--out", str(tmp_path / "f.png")], capsys)
    assert code == 2 and err == f"error: {tmp_path / 'none'}: not a dataset folder (no such directory)\n"
    code, out, err = _run(main, ["--dataset", str(BUNDLE), "--profile", "k10", "--out", str(tmp_path / "k10.png")], capsys)
    assert code == 0 and "5 trials of 1 profile (5 without launch, 0 rejected)" in out and err == ""


def test_rig_cli_end_to_end(tmp_path):
    out = tmp_path / "ds"
    cmd = [sys.executable, "-m", "sysid.rig", "--profiles", "poly:0.05:2,knots:3;-3", "--trials", "2", "--seed", "9",
           "--out", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"wrote {out}: 4 trials of 2 profiles (4 full-stroke launches, 0 stuck or fizzled), ")
    assert sorted(p.name for p in out.iterdir()) == ["README.md", "manifest.csv", "trials", "truth.json"]
    first = {p.name: p.read_bytes() for p in (out / "trials").iterdir()}
    r = subprocess.run(cmd[:-4] + ["--trials", "1", "--seed", "9", "--out", str(out)], capture_output=True, text=True,
                       cwd=REPO, timeout=120)
    assert r.returncode == 0
    assert sorted(p.name for p in (out / "trials").iterdir()) == ["k02_t1.csv.gz", "p01_t1.csv.gz"]   # stale ones removed
    assert len(first) == 4
