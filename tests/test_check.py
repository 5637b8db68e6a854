"""python -m sysid.check: per-trial facts of a dataset, exit 1 on problems, 2 on bad input, nothing written."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest

from sysid._cli import run_cli
from sysid.check import main as check_main

ROOT = Path(__file__).resolve().parents[1]
V1 = ROOT / "datasets" / "virtual-rig-v1"


def _run(argv, capsys):
    with pytest.raises(SystemExit) as e:
        run_cli(check_main, argv)
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


def _subset(tmp: Path, ids) -> Path:
    d = tmp / "ds"
    (d / "trials").mkdir(parents=True)
    man = pd.read_csv(V1 / "manifest.csv", dtype=str, keep_default_na=False)
    man = man[man.trial_id.isin(ids)]
    man.to_csv(d / "manifest.csv", index=False)
    for t in ids:
        shutil.copy(V1 / "trials" / f"{t}.csv.gz", d / "trials")
    return d


def test_clean_dataset_exits_0_with_one_line_per_trial(tmp_path, capsys):
    d = _subset(tmp_path, ["p03_t1", "p03_t2", "k07_t1"])
    before = sorted(p.name for p in d.rglob("*"))
    code, out, err = _run([str(d)], capsys)
    assert code == 0 and err == ""
    lines = out.splitlines()
    assert lines[0].endswith("3 of 3 trials usable (theta0 0.246 rad)")
    assert [ln.split()[0] for ln in lines[2:]] == ["p03_t1", "p03_t2", "k07_t1"]
    assert all(" launched" in ln for ln in lines[2:])
    assert sorted(p.name for p in d.rglob("*")) == before  # nothing written


def test_problems_exit_1_and_are_named(tmp_path, capsys):
    d = _subset(tmp_path, ["p03_t1", "p03_t2"])
    df = pd.read_csv(d / "trials" / "p03_t2.csv.gz")
    for m in ("pivot", "base", "arm"):
        df[f"{m}_y_mm"] = 400.0 - df[f"{m}_y_mm"]
    df.to_csv(d / "trials" / "p03_t2.csv.gz", index=False, float_format="%.7f", compression={"method": "gzip", "mtime": 0})
    code, out, err = _run([str(d)], capsys)
    assert code == 1
    assert "1 of 2 trials usable" in out and "skipped: " in out
    assert "p03_t2.csv.gz: skipped: the leg angle decreases over the stroke" in err
    # the JSON form holds the same
    code, out, _ = _run([str(d), "--json"], capsys)
    rep = json.loads(out)
    assert code == 1 and rep["n_usable"] == 1 and rep["rejected"][0]["trial_id"] == "p03_t2"
    assert rep["trials"][0]["omega_launch_rad_s"] > 50


def test_rest_angle_against_the_config(tmp_path, capsys):
    d = _subset(tmp_path, ["p03_t1"])
    cfg = (ROOT / "configs" / "catapult.yaml").read_text().replace("theta0: 0.246", "theta0: 0.9")
    (tmp_path / "other.yaml").write_text(cfg)
    code, out, err = _run([str(d), "--config", str(tmp_path / "other.yaml")], capsys)
    assert code == 1 and "not near theta0 = 0.900 rad" in err


def test_bad_input_is_one_line_exit_2(tmp_path, capsys):
    code, out, err = _run([str(tmp_path / "nope")], capsys)
    assert code == 2 and err.startswith("error: ") and len(err.strip().splitlines()) == 1 and "nope" in err
