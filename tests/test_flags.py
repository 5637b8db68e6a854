"""Every command's flags: ``--help`` imports no torch, one meaning per flag, and the README's flag table.

* ``--help`` of every tool, as ``python -m MOD --help`` and as ``catapult TOOL --help`` (and
  ``fit --help`` / ``validate -h`` of the LightningCLI tools), runs in a fresh interpreter that must
  not import torch, Lightning, scipy or matplotlib: that is what makes it answer in well under a
  second (the timing itself is ``benchmarks/bench_help.py``'s).
* The training tools print a stored copy of their live LightningCLI parser's help
  (:mod:`learned._help`); it must equal what the live parser prints.
* The flag table of README.md (flag, meaning, commands) must list every flag of every command with
  exactly the commands that take it, and nothing else.
* Renamed flags keep their old spelling with a one-line warning.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from learned.console import TOOLS
from sysid import InputError

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("torch", "lightning", "scipy", "matplotlib", "pandas")
TRAINING = {"train": "train", "train-inverse": "train_inverse"}   # tool -> learned._help name
#: LightningCLI's argument groups: ``--G`` and ``--G.x`` of a training tool are the README's row ``--G.*``
LIGHTNING_GROUPS = ("trainer", "model", "data")


# ----------------------------------------------------------------------------- --help imports no torch
_PROBE = r"""
import json, runpy, sys, io, contextlib
tool, module, extra = sys.argv[1], sys.argv[2], sys.argv[3:]
from learned.console import main as catapult
HEAVY = %r
report = {}
def heavy():
    return sorted({m.split(".")[0] for m in sys.modules} & set(HEAVY))
for label, call in [("catapult", lambda args: catapult([tool, *args])),
                    ("python -m", lambda args: (sys.argv.__setitem__(slice(None), [module, *args]),
                                                runpy.run_module(module, run_name="__main__", alter_sys=True)))]:
    for args in [a.split() for a in extra]:
        out = io.StringIO()
        code = None
        with contextlib.redirect_stdout(out):
            try:
                call(args)
            except SystemExit as e:
                code = e.code
        report[f"{label} {tool} {' '.join(args)}"] = {"code": code, "usage": "usage:" in out.getvalue(),
                                                      "heavy": heavy()}
print(json.dumps(report))
""" % (HEAVY,)


@pytest.mark.parametrize("tool", list(TOOLS))
def test_help_imports_no_torch(tool):
    module = TOOLS[tool][0]
    extra = ["--help", "-h"] + (["fit --help", "validate -h"] if tool in TRAINING else [])
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    res = subprocess.run([sys.executable, "-c", _PROBE, tool, module, *extra], capture_output=True, text=True,
                         env=env, cwd=ROOT, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    report = json.loads(res.stdout.strip().splitlines()[-1])
    assert len(report) == 2 * len(extra)
    for call, r in report.items():
        assert r["code"] in (0, None) and r["usage"], (call, r, res.stderr[-1000:])
        assert r["heavy"] == [], f"{call} imported {', '.join(r['heavy'])}"


# ----------------------------------------------------------------------------- the stored help of LightningCLI
def test_help_requests_and_nothing_else_take_the_stored_help():
    from learned._help import _SUBCOMMANDS, is_help_request
    from learned._lightning import SUBCOMMANDS

    assert _SUBCOMMANDS == SUBCOMMANDS
    for argv in (["--help"], ["-h"], ["fit", "--help"], ["validate", "-h"]):
        assert is_help_request(argv), argv
    for argv in ([], ["fit"], ["--help", "--trainer.max_epochs", "1"], ["--data.dataset", "x", "-h"],
                 ["test", "--help"], ["--print_config"], ["fit", "validate", "--help"]):
        assert not is_help_request(argv), argv


def test_stored_help_is_the_live_parsers():
    """``scripts/training_help.py --check`` builds each training tool's live LightningCLI parser and compares."""
    from learned._help import stored_help

    for tool in TRAINING.values():
        text = stored_help(tool)
        assert f"usage: python -m learned.{tool}" in text and "--trainer.max_epochs" in text and "--settings" in text
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    res = subprocess.run([sys.executable, str(ROOT / "scripts" / "training_help.py"), "--check"], capture_output=True,
                         text=True, env=env, cwd=ROOT, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr[-2000:]


# ----------------------------------------------------------------------------- the flags of every command
def _argparse_flags(module: str) -> set[str]:
    ap = importlib.import_module(module).build_parser()
    return {s for a in ap._actions if a.option_strings and a.help != argparse.SUPPRESS for s in a.option_strings}


def _help_text_flags(text: str) -> set[str]:
    """The option strings of an argparse/jsonargparse help text (lines ``  -x ARG, --xx ARG   help``)."""
    out = set()
    for line in text.splitlines():
        m = re.match(r"^  (-\S.*?)(?:\s{2,}|$)", line)
        if not m:
            continue
        for part in m.group(1).split(", "):
            flag = part.split()[0] if part.split() else ""
            if flag.startswith("-"):
                out.add(flag.rstrip("+"))
    return out


def _table_key(tool: str, flag: str) -> str:
    """The README row that ``tool``'s ``flag`` belongs to (LightningCLI's groups: ``--G.*``)."""
    if tool in TRAINING:
        for g in LIGHTNING_GROUPS + ("optimizer", "lr_scheduler"):
            if flag == f"--{g}" or flag.startswith(f"--{g}."):
                return f"--{g}.*" if g in LIGHTNING_GROUPS else f"--{g}"
    return flag


def live_flags() -> dict[str, set[str]]:
    """``{tool: README row keys}`` from the live parsers (the training tools': their stored help, equal to the live one)."""
    from learned._help import stored_help

    out = {}
    for tool, (module, _) in TOOLS.items():
        flags = _help_text_flags(stored_help(TRAINING[tool])) if tool in TRAINING else _argparse_flags(module)
        out[tool] = {_table_key(tool, f) for f in flags}
    return out


def readme_table() -> dict[str, tuple[str, set[str]]]:
    """README's flag table as ``{flag: (meaning, commands)}`` (a row with two spellings gives two keys)."""
    text = (ROOT / "README.md").read_text()
    block = text.split("<!-- flag table: tests/test_flags.py reads it -->", 1)[1].split("<!-- end of flag table -->")[0]
    rows = {}
    for line in block.strip().splitlines()[2:]:
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        assert len(cells) == 3, f"README flag table: not three cells: {line!r}"
        flags = re.findall(r"`([^`]+)`", cells[0])
        commands = set(TOOLS) if cells[2] == "every command" else {c.strip() for c in cells[2].split(",")}
        unknown = commands - set(TOOLS)
        assert not unknown, f"README flag table, {cells[0]}: no such command {sorted(unknown)}"
        for f in flags:
            assert f not in rows, f"README flag table: {f} has two rows (two meanings)"
            rows[f] = (cells[1], commands)
    return rows


def test_the_readme_flag_table_holds_for_every_command():
    table = readme_table()
    live = live_flags()
    have = {(f, t) for t, flags in live.items() for f in flags}
    listed = {(f, t) for f, (_, cmds) in table.items() for t in cmds}
    missing = sorted(have - listed)
    extra = sorted(listed - have)
    assert not missing, "flags missing from README's flag table (add the command to the row, or a row): " + \
        "; ".join(f"{f} of {t}" for f, t in missing)
    assert not extra, "README's flag table lists flags a command does not take: " + \
        "; ".join(f"{f} of {t}" for f, t in extra)


def test_renamed_flags_have_one_spelling_in_the_parsers():
    """The meanings the issue found doubled now have one flag each (old spellings are hidden aliases)."""
    live = live_flags()
    assert "--grid" not in live["sweep"] and "--points" in live["sweep"]
    assert "--format" not in live["rig"] and "--table-format" in live["rig"]
    for tool in TRAINING:
        assert "--config" not in live[tool] and "--settings" in live[tool]
    assert "--friction" in live["train"]                  # train-inverse's model has no friction law
    # --model is never required: every command that takes it defaults to the rotordynamics model
    for tool, (module, _) in TOOLS.items():
        if tool in TRAINING:
            continue
        for a in importlib.import_module(module).build_parser()._actions:
            if "--model" in a.option_strings:
                assert not a.required and a.default in (None, "rotor"), tool


def test_parser_defaults_match_the_library():
    """The torch-free constants the parsers print are the library's (sysid._defaults, learned._defaults)."""
    import sysid
    from sysid import _defaults as d
    from sysid.control.shooting import DEFAULT_HORIZON
    from sysid.control.sweep import DEFAULT_GRID
    from sysid.model.friction import LAW_NAMES
    from sysid.model.params import default_config_path
    from sysid.model.profiles import DEFAULT_KNOT_DT

    assert d.MODEL_NAMES == tuple(sysid.MODELS) and d.DEFAULT_MODEL in d.MODEL_NAMES
    assert d.FRICTION_LAWS == LAW_NAMES
    assert (DEFAULT_HORIZON, DEFAULT_GRID, DEFAULT_KNOT_DT) == (d.DEFAULT_HORIZON, d.DEFAULT_SWEEP_POINTS,
                                                                d.DEFAULT_KNOT_DT)
    assert default_config_path() == d.default_config_path() and default_config_path().is_file()


# ----------------------------------------------------------------------------- old spellings and defaults
def test_sweep_grid_is_the_old_spelling_of_points(capsys):
    from sysid.sweep import main

    with pytest.raises(InputError, match="--points: NT must be between 1 and"):
        main(["--grid", "0", "4", "--out", "unused"])
    assert capsys.readouterr().err.strip() == \
        "warning: sweep --grid NT NN is now --points NT NN (--grid is deprecated here)"
    with pytest.raises(InputError, match="old spelling of --points"):
        main(["--grid", "2", "2", "--points", "2", "2", "--out", "unused"])


def test_rig_format_is_the_old_spelling_of_table_format(capsys):
    from sysid.rig import main

    with pytest.raises(InputError, match="--table-format must be csv.gz, csv or parquet, got 'xlsx'"):
        main(["--profiles", "v1", "--seed", "1", "--out", "unused", "--format", "xlsx"])
    assert "rig --format is now --table-format" in capsys.readouterr().err


def test_training_config_is_the_old_spelling_of_settings(capsys):
    from learned._lightning import _renamed_settings

    assert _renamed_settings(["fit", "--config", "a.yaml", "--config=b.yaml", "--trainer.max_epochs", "1"]) == \
        ["fit", "--settings", "a.yaml", "--settings=b.yaml", "--trainer.max_epochs", "1"]
    assert capsys.readouterr().err.count("\n") == 1
    assert _renamed_settings(["--settings", "a.yaml", "--model.physics", "p.yaml"]) == \
        ["--settings", "a.yaml", "--model.physics", "p.yaml"]
    assert capsys.readouterr().err == ""


def test_simulate_and_sweep_default_to_the_rotor_model(capsys):
    from sysid.simulate import main

    assert main(["--poly", "0.1", "2"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["model"] == "rotor" and doc["omega_launch_rad_s"] == pytest.approx(88.290, abs=0.05)


def test_train_friction_sets_the_law_of_the_model_and_the_data(tmp_path):
    """``learned.train --friction coulomb`` trains with the Coulomb law (configs/residual.yaml says stribeck)."""
    import torch

    from sysid.model.params import load_params
    from sysid.synth.profile_sets import V1_PROFILES
    from sysid.synth.rig import run_rig
    from sysid.synth.settings import RigSettings
    from sysid.synth.writer import write_dataset

    root, out = tmp_path / "data", tmp_path / "run"
    write_dataset(root, run_rig(load_params(), [V1_PROFILES[i] for i in (0, 11, 1)], 2, seed=11, settings=RigSettings()))
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONWARNINGS": "ignore"}
    res = subprocess.run([sys.executable, "-m", "learned.train", "--data.dataset", str(root), "--friction", "coulomb",
                          "--model.hidden", "[8]", "--trainer.default_root_dir", str(out), "--trainer.max_epochs", "1",
                          "--trainer.enable_progress_bar", "false"], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    ck = torch.load(next(out.rglob("last.ckpt")), weights_only=True)
    assert ck["hyper_parameters"]["friction_law"] == "coulomb"
    assert ck["datamodule_hyper_parameters"]["friction_law"] == "coulomb"
