"""Trigger synchronisation: a manifest's t_trigger_s pins each trial's offset, so the fit measures friction.

Without sync the fit estimates one trigger offset per trial, and where a command crosses the release
level slowly the offset trades off against static friction. With the virtual rig's exact trigger
times in the manifest (``--sync``, synthetic data) the fit keeps every offset within two frames of
its trigger and recovers static friction within 2 %. Bad sync cells are one-line errors.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pandas as pd
import pytest

from sysid import load_params
from sysid.data.dataset import load_dataset
from sysid.data.format import DatasetError
from sysid.identify import TrialFitter
from sysid.synth import V1_PROFILES, RigSettings, run_rig, write_dataset

ROOT = Path(__file__).resolve().parents[1]
# slowly falling commands among them (p04, p05, k04: the offset/static-friction trade-off)
PROFILES = [V1_PROFILES[i] for i in (0, 1, 3, 4, 10, 11, 12, 13, 14, 15)]
START = {"actuator.mass": 1.30, "actuator.damping": 0.78, "friction.coulomb": 0.75, "friction.static": 1.20}


@pytest.fixture(scope="module")
def synced(tmp_path_factory):
    params = load_params()
    run = run_rig(params, PROFILES, 3, seed=3, settings=RigSettings(kappa=0.0))
    d = tmp_path_factory.mktemp("sync") / "data"
    write_dataset(d, run, sync=True)
    return d, run.truth


def test_manifest_carries_the_trigger_and_the_loader_reads_it(synced):
    d, truth = synced
    man = pd.read_csv(d / "manifest.csv")
    assert "t_trigger_s" in man.columns
    ds = load_dataset(d)
    trig = {t["trial_id"]: t["trigger_offset_s"] for t in truth["trials"]}
    for tr in ds.trials:
        assert tr.t_trigger_s == pytest.approx(trig[tr.trial_id], abs=1e-7)
        assert tr.t_trigger_sd_s == pytest.approx(1 / 6000)  # default: one frame


@pytest.mark.slow
def test_synced_fit_pins_offsets_and_recovers_static_friction(synced):
    d, truth = synced
    params = load_params()
    start = params.with_overrides({n: float(getattr(getattr(params, n.split(".")[0]), n.split(".")[1])) * f
                                   for n, f in START.items()})
    f = TrialFitter(start, friction="stribeck", n_starts=1).fit(load_dataset(d))
    trig = {t["trial_id"]: t["trigger_offset_s"] for t in truth["trials"]}     # read here only, to score
    err = {k: abs(f.offsets_[k] - trig[k]) for k in f.offsets_}
    assert max(err.values()) <= 2 / 6000 + 1e-7, err  # two frames (the manifest carries 7 decimals)
    true_static = truth["base_parameters"]["friction"]["static"]
    assert abs(f.estimates_["friction.static"] / true_static - 1) < 0.02, (f.estimates_, true_static)


@pytest.mark.parametrize("cells, message", [
    ({"t_trigger_s": "abc"}, "t_trigger_s is not a number"),
    ({"t_trigger_s": "inf"}, "t_trigger_s is not finite"),
    ({"t_trigger_s": "", "t_trigger_sd_s": "0.001"}, "t_trigger_sd_s is given without t_trigger_s"),
    ({"t_trigger_s": "0.01", "t_trigger_sd_s": "0"}, "t_trigger_sd_s must be > 0"),
    ({"t_trigger_s": "5.0"}, "t_trigger_s = 5 s lies outside the recording"),
])
def test_bad_sync_cells_reject_the_trial_naming_the_line(tmp_path, cells, message):
    src = ROOT / "datasets" / "virtual-rig-v1"
    d = tmp_path / "ds"
    (d / "trials").mkdir(parents=True)
    man = pd.read_csv(src / "manifest.csv", dtype=str, keep_default_na=False)
    man = man[man.trial_id.isin(["p03_t1"])].copy()
    for k, v in cells.items():
        man[k] = v
    man.to_csv(d / "manifest.csv", index=False)
    shutil.copy(src / "trials" / "p03_t1.csv.gz", d / "trials")
    with pytest.raises(DatasetError, match=message):
        load_dataset(d, strict=True)
    ds = load_dataset(d)
    assert not ds.trials and "line 2" in ds.rejected[0].reason
