"""The trial fit (``python -m sysid.fit``, :class:`sysid.identify.trial_fit.TrialFitter`) on the virtual rig.

* recovery with the rig's low-speed effect OFF (``RigSettings(kappa=0)``): from a start 20-30 %
  away from the truth, rotor mass, damping, Coulomb and static friction come back within 10 % and
  the trigger offsets within 0.5 ms (on steep releases; see the test) (a fit that returned its start would miss every parameter);
* the same with the rig's trial-to-trial variation off too (``RigSettings(kappa=0, variation={})``,
  10 profiles x 5 trials): every trial's offset within 0.5 ms;
* with the effect ON, the report names a failing low-speed regime;
* the CLI's files (params.yaml loadable, report.json fields, figures) and its refusal to reuse a
  run folder; bad input (unknown parameter, bounds excluding the start, every trial rejected):
  one line, exit status 2.

The rig's truth file is read here only, to score the recovery; the fitter never sees it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from sysid._cli import run_cli
from sysid.fit import main
from sysid.identify.trial_fit import DEFAULT_FIT, FitError, NotFittedError, TrialFitter
from sysid.model.params import load_params
from sysid.synth import V1_PROFILES, RigSettings, run_rig, write_dataset

# 10 profiles (fast and slow releases, poly and knots); 3 trials each
OFF_PROFILES = [V1_PROFILES[i] for i in (0, 1, 3, 4, 10, 11, 12, 13, 14, 15)]
# with the effect on: fast releases plus commands that stay high (k07 1.8 N, k09 2.2 N, p09 slow decay)
ON_PROFILES = [V1_PROFILES[i] for i in (1, 10, 11, 12, 14, 15, 6, 16, 18, 8)]
START = {"actuator.mass": 1.30, "actuator.damping": 0.78, "friction.coulomb": 0.75, "friction.static": 1.20}


def _start_config(params, path: Path) -> Path:
    d = params.to_dict()
    for name, f in START.items():
        g, k = name.split(".")
        d[g][k] = d[g][k] * f
    path.write_text(yaml.safe_dump(d, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def off_run(tmp_path_factory):
    """Rig data with the low-speed effect off, fitted through the CLI entry point."""
    params = load_params()
    root = tmp_path_factory.mktemp("fit_off")
    data = root / "data"
    run = run_rig(params, OFF_PROFILES, 3, seed=3, settings=RigSettings(kappa=0.0))
    write_dataset(data, run)
    cfg = _start_config(params, root / "start.yaml")
    out = root / "run"
    with pytest.raises(SystemExit) as exc:
        run_cli(main, ["--dataset", str(data), "--config", str(cfg), "--friction", "stribeck", "--starts", "1",
                       "--out", str(out)])
    assert exc.value.code == 0
    return {"data": data, "out": out, "truth": run.truth, "config": cfg}


def test_recovery_with_low_speed_effect_off(off_run):
    rep = json.loads((off_run["out"] / "report.json").read_text())
    truth = off_run["truth"]
    assert rep["converged"] is True
    for name in DEFAULT_FIT:
        g, k = name.split(".")
        true = truth["base_parameters"][g][k]
        est = rep["estimates"][name]
        assert est["start"] == pytest.approx(true * START[name])          # the fit started 20-30 % away
        assert abs(est["value"] / true - 1) < 0.10, (name, est["value"], true)
        assert est["std"] > 0 and est["ci95"][0] < est["value"] < est["ci95"][1]
    trials = {t["trial_id"]: t for t in truth["trials"]}
    assert set(rep["offsets_s"]) == set(trials)
    # The offset is the command start; what the recording pins is the release instant in camera time.
    # Each rig trial draws its own friction (1-1.5 %), which moves its release by up to ~2 ms where the
    # command falls slowly (p04, p05, k04): there the offset cannot be known better than that release
    # spread. Where the command falls steeply at release, the offset itself is recovered within 0.5 ms.
    err = {k: rep["offsets_s"][k] - trials[k]["trigger_offset_s"] for k in trials}
    steep = [k for k in trials if not k.startswith(("p04", "p05", "k04"))]
    assert len(steep) >= 20
    # (the same friction draws still move a steep release by ~0.1-0.3 ms and reshape the stroke a
    # little, so a few trials land at 0.5-0.8 ms: at least 85 % within 0.5 ms, all within 1 ms)
    e_steep = np.abs([err[k] for k in steep])
    detail = {k: round(err[k] * 1e3, 3) for k in steep}
    assert np.mean(e_steep < 0.5e-3) >= 0.85, detail
    assert e_steep.max() < 1.0e-3, detail
    assert float(np.median(np.abs(list(err.values())))) < 0.5e-3
    # a fit that returned its start is far from the truth on every parameter
    assert all(abs(START[n] - 1) >= 0.2 - 1e-9 for n in DEFAULT_FIT)


@pytest.mark.slow
def test_recovery_without_trial_variation(tmp_path):
    """No low-speed effect and no trial-to-trial variation (``variation={}``): 10 profiles x 5 trials.

    Every trial's trigger offset comes back within 0.5 ms (slow releases included: without the
    per-trial friction draws a release instant pins the offset), and mass, damping, Coulomb and
    static friction within 10 %, from the same start 20-30 % away as above (~40 s).
    """
    from sysid.data.dataset import load_dataset

    params = load_params()
    run = run_rig(params, OFF_PROFILES, 5, seed=3, settings=RigSettings(kappa=0.0, variation={}))
    write_dataset(tmp_path / "data", run)
    start = params.with_overrides({n: float(getattr(getattr(params, n.split(".")[0]), n.split(".")[1])) * f
                                   for n, f in START.items()})
    f = TrialFitter(start, friction="stribeck", n_starts=1).fit(load_dataset(tmp_path / "data"))
    truth = run.truth              # read here only, to score
    assert f.converged_
    for name in DEFAULT_FIT:
        g, k = name.split(".")
        true = truth["base_parameters"][g][k]
        assert f.report_["estimates"][name]["start"] == pytest.approx(true * START[name])   # 20-30 % away
        assert abs(f.estimates_[name] / true - 1) < 0.10, (name, f.estimates_[name], true)
    trials = {t["trial_id"]: t["trigger_offset_s"] for t in truth["trials"]}
    assert len(trials) == 50 and set(f.offsets_) == set(trials)
    err = {k: round((f.offsets_[k] - v) * 1e3, 3) for k, v in trials.items()}     # [ms]
    assert all(abs(e) < 0.5 for e in err.values()), err


def test_cli_outputs(off_run):
    out = off_run["out"]
    for f in ("params.yaml", "report.json", "tracking.png", "trials.png"):
        assert (out / f).stat().st_size > 0
    p = load_params(out / "params.yaml")
    rep = json.loads((out / "report.json").read_text())
    assert float(p.actuator.mass) == pytest.approx(rep["estimates"]["actuator.mass"]["value"])
    assert p.friction.law.name == "stribeck"
    assert len(rep["profiles"]) == len(OFF_PROFILES)
    for pr in rep["profiles"]:
        assert set(pr) >= {"profile_id", "launch_omega_rad_s", "max_angle_error_rad", "max_omega_error_rad_s"}
        assert pr["max_angle_error_rad"] < 0.1
    assert rep["regime"]["model_fails_below_launch_omega_rad_s"] is None
    assert not any(p.name != "truth.json" and p.stat().st_mtime > (out / "report.json").stat().st_mtime
                   for p in off_run["data"].rglob("*"))        # nothing written into the dataset


def test_run_folder_is_not_overwritten(off_run, capsys):
    args = ["--dataset", str(off_run["data"]), "--config", str(off_run["config"]), "--out", str(off_run["out"])]
    with pytest.raises(SystemExit) as exc:
        run_cli(main, args)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "exists" in err and "--force" in err


def test_low_speed_regime_is_named(tmp_path):
    params = load_params()
    run = run_rig(params, ON_PROFILES, 2, seed=5, settings=RigSettings())
    write_dataset(tmp_path / "data", run)
    from sysid.data.dataset import load_dataset

    f = TrialFitter(params, friction="stribeck", n_starts=1, max_nfev=25).fit(load_dataset(tmp_path / "data"))
    reg = f.report_["regime"]
    w = reg["model_fails_below_launch_omega_rad_s"]
    assert w is not None and reg["low_speed_regime"] is True
    assert 80.0 < w < 95.0                 # the fast releases (~99 rad/s) are explained
    fails = set(reg["failing_profiles"])
    assert fails & {"k07", "k09", "p09"}
    assert not fails & {"k01", "k02"}          # fast releases are explained
    assert "no longer explains" in reg["summary"]


def test_not_fitted_and_bad_hyperparameters(params):
    import sysid

    f = TrialFitter(params)
    with pytest.raises(NotFittedError, match="after fit"):
        f.params_
    assert NotFittedError is sysid.NotFittedError                 # one class, caught as the package's
    for base in (sysid.NotFittedError, AttributeError, ValueError):
        with pytest.raises(base):
            f.offsets_
    assert not hasattr(f, "report_")
    with pytest.raises(FitError, match="'actuator.nope' does not exist"):
        TrialFitter(params, ["actuator.nope"])
    with pytest.raises(FitError, match="outside"):
        TrialFitter(params, bounds={"actuator.mass": (0.02, 0.03)})
    with pytest.raises(FitError, match="^friction must be coulomb or stribeck, got 'viscous'$"):
        TrialFitter(params, friction="viscous")


def test_library_entry_point_names_parameters(off_run, params, tmp_path):
    """fit_dataset / FitOutcome.write: errors name the parameters, not the command's flags."""
    from sysid.identify import FitOptions, fit_dataset

    with pytest.raises(FitError, match="^fit: parameter 'x' does not exist"):
        fit_dataset(off_run["data"], params, FitOptions(fit=("x",)))
    with pytest.raises(FitError, match="^bounds: actuator.mass: need 0 < lo < hi"):
        fit_dataset(off_run["data"], params, FitOptions(bounds={"actuator.mass": (2.0, 1.0)}))
    with pytest.raises(ValueError, match="^dataset_dir: .* is not a folder"):
        fit_dataset(tmp_path / "none", params)
    from sysid.identify import FitOutcome

    used = tmp_path / "used"
    used.mkdir()
    (used / "x").write_text("x")
    outcome = FitOutcome(TrialFitter(params), {}, off_run["data"])
    with pytest.raises(ValueError, match="^out_dir: .* exists; choose a new folder or pass force=True$"):
        outcome.write(used)
    with pytest.raises(ValueError, match="^out_dir: .* is inside the dataset folder"):
        outcome.write(off_run["data"] / "run")
    assert sorted(p.name for p in used.iterdir()) == ["x"]


def _bad_cli(argv, capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        run_cli(main, argv)
    assert exc.value.code == 2
    cap = capsys.readouterr()
    assert cap.err.startswith("error: ") and cap.err.count("\n") == 1 and "Traceback" not in cap.err
    return cap.err


def test_cli_bad_input(tmp_path, capsys):
    data = tmp_path / "data"
    run = run_rig(load_params(), [V1_PROFILES[11]], 2, seed=1, settings=RigSettings(kappa=0.0))
    write_dataset(data, run)
    base = ["--dataset", str(data), "--out", str(tmp_path / "run")]
    assert "'actuator.nope' does not exist" in _bad_cli(base + ["--fit", "actuator.mass,actuator.nope"], capsys)
    assert "outside" in _bad_cli(base + ["--bounds", "actuator.mass=0.1:0.2"], capsys)
    # the library names its parameters, the command its flags
    assert "error: --fit: parameter 'actuator.nope'" in _bad_cli(base + ["--fit", "actuator.nope"], capsys)
    assert "error: --friction must be coulomb or stribeck" in _bad_cli(base + ["--friction", "viscous"], capsys)
    assert "error: --bounds: 'leg.arm_inertia' is not a fitted parameter" in _bad_cli(
        base + ["--bounds", "leg.arm_inertia=1e-6:1"], capsys)
    assert "error: --exclude-below 1000: every profile is excluded" in _bad_cli(base + ["--exclude-below", "1000"], capsys)
    assert not (tmp_path / "run").exists()
    # every trial rejected by the loader
    for f in (data / "trials").iterdir():
        f.write_bytes(b"")
    msg = _bad_cli(base, capsys)
    assert "no usable trials" in msg
    assert not (tmp_path / "run").exists()


def test_a_folders_weight_scales_its_trials_residuals_by_its_root():
    """weights {folder: w}: the residuals (and their offset derivatives) of a trial with id '<folder>/<id>'
    are sqrt(w) times the unweighted ones, so its squared errors count w times; other trials weigh 1."""
    from types import SimpleNamespace

    class Rows:                     # a dense output of theta = 0.1 t, rate 0.1, acceleration 0
        def eval(self, k, t):
            return 0.1 * t, np.full_like(t, 0.1), np.zeros_like(t)

    t = np.linspace(0.0, 0.05, 11)
    td = lambda tid: SimpleNamespace(trial_id=tid, t=t, t_w=t, theta=np.sin(t), omega_w=np.cos(t))  # noqa: E731
    params = load_params()
    fitter = TrialFitter(params, weights={"rec": 4.0})
    data = [td("base/a"), td("rec/a"), td("a")]
    r, d = fitter._residuals(Rows(), 0, data, np.zeros(3), jac=True)
    assert np.allclose(r[1], 2.0 * r[0]) and np.allclose(d[1], 2.0 * d[0]) and np.allclose(r[2], r[0])
    assert np.abs(r[0]).max() > 0 and [fitter.trial_weight(x.trial_id) for x in data] == [1.0, 4.0, 1.0]
    for bad in (0.0, -1.0, float("nan"), 1e4):
        with pytest.raises(FitError, match="weights: rec: a weight must be a number in"):
            TrialFitter(params, weights={"rec": bad})
