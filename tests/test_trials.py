"""The one trial preparation (:mod:`sysid.data.trials`) as its three consumers see it.

* A dataset with two unusable trials (one cut off before its leg moves, one that the
  preprocessing refuses with a one-line error): the trial fit, the residual data module and the
  evaluation all skip both, count them and name them, and keep every other trial.
* The fit and the data module prepare a trial alike: the same decimated window (times, angles,
  rates, rate mask) and the same start-up trigger offset.
* :func:`summarize_dataset` (the pipeline's data stage) names the same trials.
"""

from __future__ import annotations

import math
import shutil
import warnings

import numpy as np
import pandas as pd
import pytest

import sysid.data.trials as trials_mod
from learned.residual.data import TrialDataModule
from learned.residual.evaluate import EvaluationReport, evaluate
from learned.residual.system import ResidualSystem
from sysid.data.dataset import load_dataset
from sysid.data.format import DatasetError
from sysid.data.trials import TrialWindow, prepare_trials, summarize_dataset
from sysid.identify.trial_fit import TrialFitter
from sysid.model.params import load_params
from sysid.synth import V1_PROFILES, RigSettings, run_rig, write_dataset

STUCK = "p02_t2"               # its table is cut to the rest before the command
REFUSED = "k02_t1"             # process_trial raises a DatasetError for it


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """3 profiles x 2 trials of the virtual rig (low-speed friction on)."""
    root = tmp_path_factory.mktemp("trials") / "data"
    write_dataset(root, run_rig(load_params(), [V1_PROFILES[i] for i in (0, 11, 1)], 2, seed=11, settings=RigSettings()))
    return root


@pytest.fixture
def bad(rig, tmp_path, monkeypatch):
    """A copy of ``rig`` whose trial STUCK never moves, and whose trial REFUSED cannot be preprocessed."""
    root = tmp_path / "bad"
    shutil.copytree(rig, root)
    table = root / "trials" / f"{STUCK}.csv.gz"
    pd.read_csv(table).iloc[:90].to_csv(table, index=False)          # 15 ms at 6000 fps: before the command
    real = trials_mod.process_trial

    def process_trial(trial, config):
        if trial.trial_id == REFUSED:
            raise DatasetError(f"{trial.file}: corrupt marker track")
        return real(trial, config)

    monkeypatch.setattr(trials_mod, "process_trial", process_trial)
    return root


def _skipped(items) -> dict[str, str]:
    return {d["trial_id"]: d["why"] for d in items}


def test_a_bad_trial_is_skipped_and_named_by_fit_data_module_and_evaluation(bad):
    params = load_params()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = load_dataset(bad)
    assert len(ds.trials) == 6
    want = {STUCK: "status stuck", REFUSED: "corrupt marker track"}

    f = TrialFitter(params, n_starts=1, max_nfev=1).fit(ds)
    fit_skipped = _skipped(f.report_["skipped_trials"])
    assert set(fit_skipped) == set(want) and all(want[k] in fit_skipped[k] for k in want)
    assert f.report_["n_trials_scored"] == 4 and not set(want) & set(f.offsets_)

    dm = TrialDataModule(dataset=str(bad), val_fraction=0.34)
    with pytest.warns(UserWarning, match=r"2 of 6 trials skipped"):
        dm.setup("fit")                          # no crash on the trial the preprocessing refuses
    assert _skipped(dm.skipped_) == fit_skipped
    kept = {it["trial_id"] for it in dm.train_items_ + dm.val_items_}
    assert kept == set(f.offsets_)

    rep = evaluate(ResidualSystem(hidden=[4]), {}, bad)
    assert isinstance(rep, EvaluationReport)
    assert _skipped(rep["skipped_trials"]) == fit_skipped
    assert rep["n_trials"] == 4 and {t["trial_id"] for t in rep["trials"]} == kept

    summary = summarize_dataset(bad).to_dict()
    status = {t["trial_id"]: t.get("status") for t in summary["trials"]}
    assert status[REFUSED].startswith("not preprocessed:") and "corrupt marker track" in status[REFUSED]
    assert status[STUCK] == "stuck" and summary["n_launched"] == 4 and summary["n_trials"] == 6


def test_fit_and_data_module_prepare_a_trial_alike(rig):
    params = load_params()
    ds = load_dataset(rig)
    f = TrialFitter(params, n_starts=1, max_nfev=1).fit(ds)
    dm = TrialDataModule(dataset=str(rig), val_fraction=0.34)
    dm.setup("fit")
    items = {it["trial_id"]: it for it in dm.train_items_ + dm.val_items_}
    assert set(items) == set(f.offsets_start_) and len(items) == 6
    for td in f.scored_:
        it = items[td.trial_id]
        for key, ours in (("t", td.t), ("theta", td.theta), ("omega", td.omega), ("mask_omega", td.rate_mask)):
            assert np.array_equal(it[key], ours), (td.trial_id, key)
        assert it["t_launch"] == td.t_launch and it["omega_launch"] == td.omega_launch
        assert dm.offsets_[td.trial_id] == pytest.approx(f.offsets_start_[td.trial_id], abs=1e-12)
    # the fit's residual samples are the window's rate-masked frames
    td = f.scored_[0]
    assert np.array_equal(td.t_w, td.t[td.rate_mask]) and td.t_w[-1] <= td.t_launch - f.rate_guard_s


def test_window_and_given_offsets(rig):
    params = load_params()
    ds = load_dataset(rig)
    full = prepare_trials(ds, params, TrialWindow(), startup=False)
    assert all(math.isnan(p.offset) for p in full.trials) and not full.skipped
    p = full.trials[0]
    assert p.t.size < p.t_full.size and p.t[0] == p.t_full[0]
    assert p.t_full[0] >= p.kin.t_onset_s - 0.005 and p.t_full[-1] <= p.t_launch
    wider = prepare_trials(ds, params, TrialWindow(launch_margin_s=0.01), startup=False).trials[0]
    assert wider.t_full[-1] > p.t_launch and np.array_equal(wider.rate_mask_full[: p.t_full.size], p.rate_mask_full)
    given = prepare_trials(ds, params, offsets={p.trial_id: 0.123})
    assert given.offsets[p.trial_id] == 0.123 and all(math.isfinite(o) for o in given.offsets.values())
    with pytest.raises(ValueError, match="sample_hz must be a number > 0"):
        TrialWindow(sample_hz=0)
