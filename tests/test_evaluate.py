"""``python -m learned.evaluate`` (issue 6, part 3): report, zero-network equality, bad inputs."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from learned.evaluate import main
from sysid._cli import run_cli
from sysid.model.params import load_params
from sysid.synth import V1_PROFILES, RigSettings, run_rig, write_dataset

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONWARNINGS": "ignore"}


def _run(args, cwd, timeout=120):
    return subprocess.run([sys.executable, "-m", *args], cwd=cwd, env=ENV, capture_output=True, text=True,
                          check=False, timeout=timeout)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A 3-profile x 2-trial rig dataset (slow, knot and fast profiles) and a 1-epoch checkpoint."""
    base = tmp_path_factory.mktemp("evaluate")
    run = run_rig(load_params(), [V1_PROFILES[i] for i in (0, 11, 1)], 2, seed=11, settings=RigSettings())
    root = base / "data"
    write_dataset(root, run)
    out = base / "train"
    r = _run(["learned.train", "--data.dataset", str(root), "--model.hidden", "[8]", "--trainer.max_epochs", "1",
              "--trainer.default_root_dir", str(out), "--trainer.enable_progress_bar", "false"], cwd=base)
    assert r.returncode == 0, r.stderr[-3000:]
    ckpt = next(p for p in out.rglob("last.ckpt"))
    return base, root, ckpt


def _report(base: Path, root: Path, ckpt: Path, name: str) -> dict:
    out = base / name
    r = _run(["learned.evaluate", "--checkpoint", str(ckpt), "--dataset", str(root), "--out", str(out)], cwd=base)
    assert r.returncode == 0, r.stderr[-3000:]
    assert (out / "errors.png").stat().st_size > 0
    return json.loads((out / "report.json").read_text())


def test_report_keys_and_regimes(trained):
    base, root, ckpt = trained
    before = sorted(p.relative_to(root) for p in root.rglob("*"))
    rep = _report(base, root, ckpt, "run")
    assert sorted(p.relative_to(root) for p in root.rglob("*")) == before      # the dataset is untouched
    assert rep["trained_on_this_dataset"] is True
    P = rep["profiles"]
    assert {p["profile_id"] for p in P} == {"p01", "p02", "k02"}
    for p in P:
        assert set(p) >= {"profile_id", "split", "regime", "launch_omega_rad_s", "physics", "hybrid"}
        assert p["split"] in ("train", "val")
        assert p["regime"] == ("low" if p["launch_omega_rad_s"] < 80 else "high")
        for m in ("physics", "hybrid"):
            assert p[m]["max_angle_error_rad"] >= 0 and p[m]["max_omega_error_rad_s"] >= 0
    assert any(p["split"] == "val" for p in P) and any(p["split"] == "train" for p in P)
    for name in ("low", "high"):
        g = rep["regimes"][name]
        assert set(g) >= {"physics", "hybrid", "ratio_hybrid_over_physics", "n_profiles"}
        for m in ("physics", "hybrid"):
            assert set(g[m]) == {"max_angle_error_rad", "max_omega_error_rad_s", "max_launch_omega_error_rad_s",
                                 "max_launch_time_error_s"}
    held = [p for p in P if p["split"] == "val"]
    assert sum(rep["regimes"][n]["n_profiles"] for n in ("low", "high")) == len(held)
    assert sum(rep["regimes_all_profiles"][n]["n_profiles"] for n in ("low", "high")) == len(P)


def test_untrained_hybrid_equals_physics_exactly(trained, tmp_path):
    _, root, ckpt = trained
    ck = torch.load(ckpt, weights_only=True)
    for k, v in ck["state_dict"].items():                      # back to the zero-initialised head
        if k.startswith("net.head."):
            v.zero_()
    zero = tmp_path / "zero.ckpt"
    torch.save(ck, zero)
    rep = _report(tmp_path, root, zero, "run")
    for p in rep["profiles"]:
        assert p["hybrid"] == p["physics"], p["profile_id"]
    for n in ("low", "high"):
        g = rep["regimes_all_profiles"][n]
        if g["n_profiles"]:
            assert g["hybrid"] == g["physics"]
    for t in rep["trials"]:
        assert t["hybrid"] == t["physics"]


def _bad(capsys, args, match):
    """In-process (the CLI's run_cli): exit 2 and one line on stderr."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        run_cli(main, list(args))
    err = capsys.readouterr().err
    assert exc.value.code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), err
    assert match in lines[0], lines[0]


def test_bad_checkpoint_in_a_subprocess_exits_2_with_one_line(trained, tmp_path):
    _, root, _ = trained
    r = _run(["learned.evaluate", "--checkpoint", str(tmp_path / "nope.ckpt"), "--dataset", str(root), "--out",
              str(tmp_path / "a")], cwd=tmp_path)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "does not exist" in r.stderr and not (tmp_path / "a").exists()


def test_bad_inputs_exit_2_with_one_line(trained, tmp_path, capsys):
    _, root, ckpt = trained
    _bad(capsys, ["--checkpoint", str(tmp_path / "nope.ckpt"), "--dataset", str(root), "--out", str(tmp_path / "a")],
         "does not exist")
    junk = tmp_path / "junk.ckpt"
    junk.write_text("not a checkpoint\n")
    _bad(capsys, ["--checkpoint", str(junk), "--dataset", str(root), "--out", str(tmp_path / "b")], "not a checkpoint")
    plain = tmp_path / "plain.pt"
    torch.save({"a": torch.zeros(2)}, plain)
    _bad(capsys, ["--checkpoint", str(plain), "--dataset", str(root), "--out", str(tmp_path / "c")], "not a Lightning checkpoint")
    # a dataset without a usable trial: one trial with no command
    empty = tmp_path / "empty"
    empty.mkdir()
    with open(root / "manifest.csv", newline="") as f:
        rd = csv.DictReader(f)
        header, row = rd.fieldnames, next(rd)
    for h in ("profile_kind", "f0_N", "t_d_s", "n", "knot_dt_s", "knots_N"):
        if h in row:
            row[h] = ""
    (empty / "trials").mkdir()
    (empty / row["file"]).write_bytes((root / row["file"]).read_bytes())
    with open(empty / "manifest.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=header)
        w.writeheader()
        w.writerow(row)
    _bad(capsys, ["--checkpoint", str(ckpt), "--dataset", str(empty), "--out", str(tmp_path / "d")], "--dataset")
    _bad(capsys, ["--checkpoint", str(ckpt), "--dataset", str(tmp_path / "none"), "--out", str(tmp_path / "e")],
         "--dataset")
    # the run folder must be fresh (unless --force) and outside the dataset
    used = tmp_path / "used"
    used.mkdir()
    (used / "x").write_text("x")
    _bad(capsys, ["--checkpoint", str(ckpt), "--dataset", str(root), "--out", str(used)], "--force")
    _bad(capsys, ["--checkpoint", str(ckpt), "--dataset", str(root), "--out", str(root / "run")], "inside the dataset")
    assert not (root / "run").exists()
