"""Bad inputs to the simulator, the fit and the virtual rig: one-line errors, nothing hurt."""

from __future__ import annotations

import time

import pytest
import torch

from sysid import InputError, Knots, PolyDecay, RotorModel, load_params
from sysid.model.profiles import Constant, batch_profile
from sysid.solver.simulator import simulate

P = load_params()
FLOAT64 = r"dtype must be torch\.float64, got torch\.float32 \(the event tolerances .* below float32 resolution"


# ---------------------------------------------------------------- float64 only (issue 16, item 3)
@pytest.mark.parametrize("make", [
    lambda: Knots([3.0, 3.0, -2.0], dtype=torch.float32),
    lambda: PolyDecay(3.0, 0.1, 2.0, dtype=torch.float32),
    lambda: Constant(1.0, dtype=torch.float32),
], ids=["knots", "poly", "constant"])
def test_float32_profile_is_refused_at_construction(make):
    with pytest.raises(InputError, match="^profile: " + FLOAT64):
        make()


def test_float32_batch_profile_is_refused():
    with pytest.raises(InputError, match="^batch_profile: " + FLOAT64):
        batch_profile([object()], dtype=torch.float32)


def test_float32_knots_are_refused_by_simulate_within_a_second():
    prof = Knots(torch.tensor([[3.0] * 5 + [-2.0] * 20]))
    prof.values = prof.values.to(torch.float32)   # a profile that bypassed the constructor
    t0 = time.perf_counter()
    with pytest.raises(InputError, match="^simulate: profile: " + FLOAT64) as exc:
        simulate(RotorModel(), P, prof)
    assert time.perf_counter() - t0 < 1.0
    assert "\n" not in str(exc.value)


def test_float32_tensor_parameter_is_refused_by_simulate():
    p = P.replace(**{"actuator.damping": torch.tensor(float(P.actuator.damping), dtype=torch.float32)})
    with pytest.raises(InputError, match=r"^simulate: parameter 'actuator\.damping': " + FLOAT64):
        simulate(RotorModel(), p, PolyDecay(3.0, 0.1, 2.0))


def test_float64_inputs_simulate_unchanged():
    p = P.replace(**{"actuator.damping": torch.tensor(float(P.actuator.damping), dtype=torch.float64)})
    a = simulate(RotorModel(), P, PolyDecay(3.0, 0.1, 2.0))
    b = simulate(RotorModel(), p, PolyDecay(torch.tensor([3.0], dtype=torch.float32), 0.1, 2.0))  # cast on entry
    assert bool(a.launched[0]) and float(a.omega_launch[0]) == float(b.omega_launch[0])


# ---------------------------------------------------------------- fit report and --starts (item 13)
def _rig_dataset(path, n_trials=3):
    from sysid.synth import V1_PROFILES, RigSettings, run_rig, write_dataset

    run = run_rig(P, [V1_PROFILES[11]], n_trials, seed=1, settings=RigSettings(kappa=0.0))
    write_dataset(path, run)
    return path


def _cli(main, argv, capsys):
    from sysid._cli import run_cli

    with pytest.raises(SystemExit) as exc:
        run_cli(main, argv)
    return exc.value.code, capsys.readouterr()


def test_fit_report_lists_the_loaders_rejections(tmp_path, capsys):
    import json

    from sysid.fit import main

    data = _rig_dataset(tmp_path / "data")
    victim = sorted((data / "trials").iterdir())[0]
    victim.write_bytes(b"")
    code, cap = _cli(main, ["--dataset", str(data), "--starts", "1", "--out", str(tmp_path / "run")], capsys)
    assert code in (0, 3)
    rep = json.loads((tmp_path / "run" / "report.json").read_text())
    assert rep["skipped_trials"] == []                        # the preparation skipped nothing
    [rej] = rep["rejected_trials"]                            # the loader refused the emptied file
    assert set(rej) == {"trial_id", "file", "why"}
    assert rej["file"].endswith(victim.name) and rej["why"] and rej["trial_id"] in victim.name
    assert rep["n_trials_scored"] == 2


@pytest.mark.parametrize("starts", ["0", "-3"])
def test_fit_starts_below_one_is_named(tmp_path, capsys, starts):
    from sysid.fit import main

    data = _rig_dataset(tmp_path / "data", n_trials=1)
    code, cap = _cli(main, ["--dataset", str(data), "--starts", starts, "--out", str(tmp_path / "run")], capsys)
    assert code == 2 and cap.err == f"error: --starts must be >= 1, got {starts}\n"
    assert not (tmp_path / "run").exists()


def test_trial_fitter_names_each_budget():
    from sysid.identify.trial_fit import FitError, TrialFitter

    with pytest.raises(FitError, match=r"^n_starts must be >= 1, got 0$"):
        TrialFitter(P, n_starts=0)
    with pytest.raises(FitError, match=r"^max_nfev must be >= 1, got 0$"):
        TrialFitter(P, max_nfev=0)


# ---------------------------------------------------------------- rig regeneration deletes only its own files (item 7)
def _rig_run(n_trials=1, seed=2):
    from sysid.synth import RigSettings, parse_profiles, run_rig

    return run_rig(P, parse_profiles("poly:0.05:2"), n_trials, seed=seed, settings=RigSettings(kappa=0.0))


def test_rig_regeneration_never_deletes_outside_its_trials(tmp_path):
    from sysid.synth.writer import check_destination, write_dataset

    out = tmp_path / "ds"
    write_dataset(out, _rig_run(n_trials=2))
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    victims = {"abs": outside / "victim.txt", "up": tmp_path / "victim.txt", "top": out / "notes.txt",
               "via_trials": tmp_path / "victim2.csv.gz"}
    for v in victims.values():
        v.write_text("keep me")
    man = out / "manifest.csv"
    lines = man.read_text().splitlines()
    row = lines[1].split(",")
    extra = []
    for entry in (str(victims["abs"]), "../victim.txt", "notes.txt", "trials/../../victim2.csv.gz", "/" + str(out / "trials" / "x.csv.gz")):
        r = list(row)
        r[0] = r[2] = entry
        extra.append(",".join(r))
    man.write_text("\n".join(lines + extra) + "\n")
    stale = out / "trials" / "p01_t2.csv.gz"
    deletable = check_destination(out)
    write_dataset(out, _rig_run(n_trials=1))                # regenerate: the old manifest is replaced
    assert {k: v.exists() for k, v in victims.items()} == dict.fromkeys(victims, True)
    assert all(v.read_text() == "keep me" for v in victims.values())
    assert deletable == [out / "trials" / "p01_t1.csv.gz", stale]     # only the rig's own tables
    assert not stale.exists() and (out / "trials" / "p01_t1.csv.gz").is_file()
    assert "victim" not in man.read_text()


def test_rig_regeneration_deletes_nothing_in_a_folder_the_rig_did_not_write(tmp_path):
    from sysid.synth.writer import check_destination, write_dataset

    out = tmp_path / "ds"
    write_dataset(out, _rig_run(n_trials=2))
    (out / "README.md").write_text("# Someone's recordings\n")      # a manifest that claims the rig, no rig README
    assert check_destination(out) == []
    write_dataset(out, _rig_run(n_trials=1))
    assert (out / "trials" / "p01_t2.csv.gz").is_file()


def test_rig_regeneration_ignores_a_symlinked_trial(tmp_path):
    from sysid.synth.writer import check_destination, write_dataset

    out = tmp_path / "ds"
    write_dataset(out, _rig_run(n_trials=2))
    target = tmp_path / "target.csv.gz"
    target.write_text("keep me")
    link = out / "trials" / "p01_t2.csv.gz"
    link.unlink()
    link.symlink_to(target)
    assert check_destination(out) == [out / "trials" / "p01_t1.csv.gz"]
    write_dataset(out, _rig_run(n_trials=1))
    assert target.read_text() == "keep me" and link.is_symlink()
