"""Several dataset folders as one: namespaced ids, per-folder triggers and provenance, refusals; the fit,
the residual data module and the commands take them together."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from sysid._errors import InputError
from sysid.data.format import DatasetError
from sysid.data.sources import dataset_roots, load_datasets
from sysid.model.params import default_config_path, load_params
from sysid.synth.profile_sets import parse_profiles
from sysid.synth.rig import run_rig
from sysid.synth.writer import write_dataset

REPO = Path(__file__).resolve().parents[1]


def _rig(out: Path, spec: str, seed: int, *, sync: bool = False) -> Path:
    run = run_rig(load_params(default_config_path()), parse_profiles(spec), 2, seed)
    write_dataset(out, run, sync=sync)
    return out


@pytest.fixture(scope="module")
def two(tmp_path_factory):
    """Two rig folders that both number from k01 (different commands under the same profile id)."""
    root = tmp_path_factory.mktemp("two")
    a = _rig(root / "base", "knots:3;-3,knots:3;0", 1)
    b = _rig(root / "recordings", "knots:3;1.8,knots:3;1", 2, sync=True)
    return a, b


def test_two_folders_numbered_alike_do_not_collide(two):
    a, b = two
    one = load_datasets(a)
    assert {t.trial_id for t in one} == {"k01_t1", "k01_t2", "k02_t1", "k02_t2"}    # one folder: ids as they are
    ds = load_datasets([a, b])
    ids = [t.trial_id for t in ds]
    assert len(ids) == len(set(ids)) == 8
    assert {i.split("/")[0] for i in ids} == {"base", "recordings"}
    # the same profile id names two different commands: they stay two profiles
    assert ds.by_profile("base/k01")[0].profile != ds.by_profile("recordings/k01")[0].profile
    assert len(ds.profile_ids) == 4
    # each folder keeps its own triggers: only the synchronised folder's trials carry t_trigger_s
    for t in ds:
        assert (t.t_trigger_s is not None) == t.trial_id.startswith("recordings/")
    truth = json.loads((b / "truth.json").read_text())
    offs = {f"recordings/{r['trial_id']}": r["trigger_offset_s"] for r in truth["trials"]}
    for t in ds:
        if t.t_trigger_s is not None:
            assert t.t_trigger_s == pytest.approx(offs[t.trial_id], abs=1e-6)
    src = {s.name: s for s in ds.sources}
    assert src["base"].synthetic and src["recordings"].n_synchronised == 4 and src["base"].n_synchronised == 0
    assert src["base"].readme and "synthetic" in src["base"].readme.lower()
    assert list(ds.manifest["dataset"].unique()) == ["base", "recordings"]


def test_duplicate_and_clashing_folders_are_refused(two, tmp_path):
    a, b = two
    with pytest.raises(DatasetError, match="given twice"):
        dataset_roots([a, b, Path(str(a) + "/")])
    other = tmp_path / "x" / "base"
    shutil.copytree(a, other)
    with pytest.raises(DatasetError, match="same folder name 'base'"):
        dataset_roots([a, other])
    with pytest.raises(DatasetError, match="no manifest.csv"):
        dataset_roots([a, tmp_path])
    # the commands: one line on stderr, exit 2, nothing written
    for cmd in (["sysid.fit", "--out", str(tmp_path / "fit")],
                ["learned.pipeline", "--out", str(tmp_path / "run")]):
        proc = subprocess.run([sys.executable, "-m", cmd[0], "--dataset", str(a), "--dataset", str(a), *cmd[1:]],
                              capture_output=True, text=True, cwd=REPO)
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.startswith("error: --dataset") and proc.stderr.strip().count("\n") == 0
        assert "given twice" in proc.stderr
        assert not Path(cmd[2]).exists()


@pytest.mark.slow
def test_fit_and_train_two_folders_together(two, tmp_path):
    """The fit and the residual data module see both folders' trials, namespaced; the fit's offsets key them."""
    from sysid.identify import FitOptions, fit_dataset

    from learned.residual.data import TrialDataModule

    a, b = two
    outcome = fit_dataset([a, b], load_params(default_config_path()), FitOptions(n_starts=1))
    rep = outcome.report
    offsets = rep["offsets_s"]
    assert {k.split("/")[0] for k in offsets} == {"base", "recordings"} and len(offsets) >= 6
    assert [s["name"] for s in rep["sources"]] == ["base", "recordings"]
    outcome.write(tmp_path / "fit", force=True)
    dm = TrialDataModule(dataset=[str(a), str(b)], fit_report=str(tmp_path / "fit" / "report.json"), val_fraction=0.25)
    dm.check_inputs()
    dm.setup("fit")
    items = dm.train_items_ + dm.val_items_
    assert {it["trial_id"].split("/")[0] for it in items} == {"base", "recordings"}
    # the fit's offset of each namespaced trial reaches the training data
    for it in items:
        if it["trial_id"] in offsets:
            assert it["offset"] == pytest.approx(offsets[it["trial_id"]])
    with pytest.raises(InputError, match="given twice"):
        TrialDataModule(dataset=[str(a), str(a)]).check_inputs()


@pytest.mark.slow
def test_training_cli_takes_a_list_of_folders(two, tmp_path):
    """LightningCLI's list-valued --data.dataset: one epoch on both folders."""
    from learned.residual.training import train_residual

    a, b = two
    tr = train_residual(root_dir=tmp_path / "res", dataset=[a, b], max_epochs=1, seed=0, progress=False,
                        extra_args=["--data.val_fraction", "0.25"])
    assert tr.checkpoint.is_file()
    from learned.residual.evaluate import evaluate_checkpoint

    ev = evaluate_checkpoint(tr.checkpoint, [a, b])
    assert ev.data["trained_on_this_dataset"] is True
    assert {t["trial_id"].split("/")[0] for t in ev.data["trials"]} == {"base", "recordings"}
