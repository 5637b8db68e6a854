"""A corpus of bad inputs to the learned layer's commands: each one fails safely.

For every case (train, train_inverse, evaluate, inverse, compare_inverse, export, pipeline): exit
status 2, exactly one line on stderr, ``error: ...`` naming the file or flag, no traceback, and
nothing written (the case's output paths are absent and the working folder gains no log folder).
Three LightningCLI cases run as subprocesses (what Lightning prints on stderr in a fresh process
is part of what is checked: its banners, jsonargparse's usage); the others run in-process through
:func:`sysid._cli.run_cli` with stderr captured at the file-descriptor level.

The checkpoints are tiny and built here, as Lightning would write them (state_dict,
hyper-parameters, the module's ``on_save_checkpoint``): a residual and an inverse model, copies
with NaN weights, an inverse model whose stored force limit is raised to 4.11 N (100 % duty on the
default driver), and a 1-byte file.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from sysid._cli import run_cli

ROOT = Path(__file__).resolve().parents[1]
DATASET = ROOT / "datasets" / "virtual-rig-v2"
LIGHTNING = {"learned.train", "learned.train_inverse"}
#: cases run in a fresh interpreter (the rest in-process, for speed)
SUBPROCESS = {"train-missing-dataset", "train-type-error", "train-bad-ckpt-path"}


def _nan_copy(ck: dict, prefix: str) -> dict:
    state = {k: (v.clone().fill_(float("nan")) if k.startswith(prefix) and k.endswith("weight") else v)
             for k, v in ck["state_dict"].items()}
    return {**ck, "state_dict": state}


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    from learned.inversion.system import InverseSystem
    from learned.residual.system import ResidualSystem

    d = tmp_path_factory.mktemp("corpus")
    out: dict[str, Path] = {}
    rs = ResidualSystem(hidden=[8])
    ck = {"epoch": 0, "state_dict": rs.state_dict(), "hyper_parameters": dict(rs.hparams),
          "datamodule_hyper_parameters": {}}
    rs.on_save_checkpoint(ck)
    for name, content in (("res.ckpt", ck), ("res_nan.ckpt", _nan_copy(ck, "net."))):
        torch.save(content, d / name)
        out[name] = d / name
    inv = InverseSystem(box=[88.0, 104.0, 0.08, 0.14], hidden=[8], reach_hidden=[4])
    ick = {"epoch": 0, "state_dict": inv.state_dict(), "hyper_parameters": dict(inv.hparams)}
    hp = dict(ick["hyper_parameters"])
    hp["physics_params"] = {g: dict(v) for g, v in hp["physics_params"].items()}
    hp["physics_params"]["actuator"]["f_max"] = 4.11
    hp["bounds"] = [-4.11, 4.11]
    for name, content in (("inv.ckpt", ick), ("inv_nan.ckpt", _nan_copy(ick, "net.")),
                          ("inv_over.ckpt", {**ick, "hyper_parameters": hp})):
        torch.save(content, d / name)
        out[name] = d / name
    (d / "one.ckpt").write_bytes(b"\0")
    (d / "latin1.yaml").write_bytes(b"trainer:\n  max_epochs: 1 # \xe9t\xe9\n")
    (d / "deep.yaml").write_text("a: " + "[" * 500 + "]" * 500 + "\n")
    (d / "physics_bad.yaml").write_text("leg: {theta0: oops}\n")
    (d / "huge_grid.yaml").write_text("grid: {n_omega: 100000, n_t: 100000}\n")
    (d / "fit_args.yaml").write_text("fit: {extra_args: ['--trace']}\n")
    (d / "batch.yaml").write_text("residual: {extra_args: ['--data.batch_size', '1000000000']}\n")
    for name in ("one.ckpt", "latin1.yaml", "deep.yaml", "physics_bad.yaml", "huge_grid.yaml", "fit_args.yaml",
                 "batch.yaml"):
        out[name] = d / name
    return out


GRID = ["90", "95", "2", "0.09", "0.12", "2"]
# (id, module, argv with {file} placeholders and OUT / OUT2, substring the error line must hold)
CASES = [
    ("train-missing-dataset", "learned.train", ["--data.dataset", "{missing}", "--trainer.default_root_dir", "OUT"],
     "--data.dataset"),
    ("train-fit-missing-dataset", "learned.train", ["fit", "--data.dataset", "{missing}",
                                                    "--trainer.default_root_dir", "OUT"], "--data.dataset"),
    ("train-unknown-subcommand", "learned.train", ["test", "--trainer.default_root_dir", "OUT"],
     "unknown subcommand 'test' (use fit or validate"),
    ("train-physics-file", "learned.train", ["--model.physics", "{physics_bad.yaml}", "--trainer.default_root_dir",
                                            "OUT"], "physics_bad.yaml"),
    ("train-bad-ckpt-path", "learned.train", ["--ckpt_path", "{one.ckpt}", "--trainer.default_root_dir", "OUT",
                                             "--trainer.max_epochs", "1"], "--ckpt_path"),
    ("train-type-error", "learned.train", ["--trainer.max_epochs", "abc", "--trainer.default_root_dir", "OUT"],
     "--trainer.max_epochs"),
    ("train-non-utf8-config", "learned.train", ["--settings", "{latin1.yaml}", "--trainer.default_root_dir", "OUT"],
     "latin1.yaml"),
    ("train-deep-config", "learned.train", ["--settings", "{deep.yaml}", "--trainer.default_root_dir", "OUT"],
     "deep.yaml"),
    ("train_inverse-bad-hybrid", "learned.train_inverse", ["--model.hybrid", "{one.ckpt}",
                                                          "--trainer.default_root_dir", "OUT"], "one.ckpt"),
    ("train_inverse-nan-hybrid", "learned.train_inverse", ["--model.hybrid", "{res_nan.ckpt}",
                                                          "--trainer.default_root_dir", "OUT"], "res_nan.ckpt"),
    ("train_inverse-foreign-ckpt-path", "learned.train_inverse", ["--ckpt_path", "{res.ckpt}",
                                                                 "--trainer.default_root_dir", "OUT"], "--ckpt_path"),
    ("train_inverse-huge-grid", "learned.train_inverse", ["--data.grid", "[100000, 100000]",
                                                         "--trainer.default_root_dir", "OUT"], "--data.grid"),
    ("compare_inverse-per-target", "learned.compare_inverse", ["--checkpoint", "{inv.ckpt}", "--grid", *GRID,
                                                               "--per-target", "1000000000", "--out", "OUT"],
     "--per-target"),
    ("inverse-one-byte", "learned.inverse", ["--checkpoint", "{one.ckpt}", "--target", "90", "0.1"], "one.ckpt"),
    ("inverse-nan-weights", "learned.inverse", ["--checkpoint", "{inv_nan.ckpt}", "--target", "90", "0.1"],
     "inv_nan.ckpt"),
    ("evaluate-one-byte", "learned.evaluate", ["--checkpoint", "{one.ckpt}", "--dataset", str(DATASET), "--out", "OUT"],
     "one.ckpt"),
    ("evaluate-nan-weights", "learned.evaluate", ["--checkpoint", "{res_nan.ckpt}", "--dataset", str(DATASET), "--out",
                                                  "OUT"], "res_nan.ckpt"),
    ("export-one-byte", "learned.export", ["--checkpoint", "{one.ckpt}", "--grid", *GRID, "--out", "OUT",
                                           "--no-progress"], "one.ckpt"),
    ("export-over-limit", "learned.export", ["--checkpoint", "{inv_over.ckpt}", "--grid", *GRID, "--out", "OUT",
                                             "--no-progress"], "inv_over.ckpt"),
    ("compare_inverse-nan-weights", "learned.compare_inverse", ["--checkpoint", "{inv_nan.ckpt}", "--grid", *GRID,
                                                                "--out", "OUT", "--no-progress"], "inv_nan.ckpt"),
    ("pipeline-huge-grid", "learned.pipeline", ["--dataset", str(DATASET), "--out", "OUT", "--settings",
                                                "{huge_grid.yaml}", "--no-progress"], "grid.n_omega"),
    ("pipeline-fit-extra-args", "learned.pipeline", ["--dataset", str(DATASET), "--out", "OUT", "--settings",
                                                     "{fit_args.yaml}", "--no-progress"], "fit.extra_args"),
    ("pipeline-batch-size", "learned.pipeline", ["--dataset", str(DATASET), "--out", "OUT", "--settings",
                                                 "{batch.yaml}", "--no-progress"], "--data.batch_size"),
    ("pipeline-non-utf8-settings", "learned.pipeline", ["--dataset", str(DATASET), "--out", "OUT", "--settings",
                                                        "{latin1.yaml}", "--no-progress"], "latin1.yaml"),
    ("pipeline-deep-settings", "learned.pipeline", ["--dataset", str(DATASET), "--out", "OUT", "--settings",
                                                    "{deep.yaml}", "--no-progress"], "deep.yaml"),
]


def _argv(args: list[str], files: dict[str, Path], work: Path) -> list[str]:
    out = []
    for a in args:
        if a == "OUT":
            a = str(work / "out")
        elif a.startswith("{") and a.endswith("}"):
            key = a[1:-1]
            a = str(work / "missing-folder") if key == "missing" else str(files[key])
        out.append(a)
    return out


@pytest.mark.parametrize("case, module, args, needle", CASES, ids=[c[0] for c in CASES])
def test_bad_input_fails_safely(case, module, args, needle, files, tmp_path, capfd):
    work = tmp_path / "work"
    work.mkdir()
    argv = _argv(args, files, work)
    if case in SUBPROCESS:
        env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
        r = subprocess.run([sys.executable, "-m", module, *argv], cwd=work, capture_output=True, text=True,
                           timeout=300, env=env, check=False)
        code, out, err = r.returncode, r.stdout, r.stderr
    else:
        mod = importlib.import_module(module)
        if module in LIGHTNING:
            from learned._lightning import training_main

            def main(a, cli_main=mod.cli_main):
                return training_main(cli_main, a)
        else:
            main = mod.main
        cwd = os.getcwd()
        os.chdir(work)
        try:
            with pytest.raises(SystemExit) as exc:
                run_cli(main, argv)
        finally:
            os.chdir(cwd)
        code = exc.value.code
        out, err = capfd.readouterr()
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert needle in lines[0], lines[0]
    assert "Traceback" not in err and out == "", (out, err)
    assert not (work / "out").exists(), sorted(p.name for p in (work / "out").rglob("*"))
    assert sorted(p.name for p in work.iterdir()) == [], "new files in the working folder"
