"""The `catapult` console command: every command module is one of its tools, and it only dispatches."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from learned.console import TOOLS, main

ROOT = Path(__file__).resolve().parents[1]


def _command_modules() -> set[str]:
    """Top-level modules of sysid/ and learned/ with an ``if __name__ == "__main__"`` block."""
    out = set()
    for pkg in ("sysid", "learned"):
        for f in (ROOT / pkg).glob("*.py"):
            tree = ast.parse(f.read_text())
            if any(isinstance(n, ast.If) and "__main__" in ast.unparse(n.test) for n in tree.body):
                out.add(f"{pkg}.{f.stem}")
    return out


def test_every_command_is_a_tool():
    assert {m for m, _ in TOOLS.values()} == _command_modules() - {"learned.console"}


def test_listing_and_unknown_tool(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in TOOLS)
    assert main(["nope"]) == 2
    assert capsys.readouterr().err.strip() == "error: unknown tool 'nope' (catapult --help lists them)"


def test_dispatch_runs_the_tool(capsys):
    with pytest.raises(SystemExit) as e:
        main(["simulate", "--model", "rotor", "--poly", "0.1", "2"])
    assert e.value.code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["launched"] and doc["omega_launch_rad_s"] == pytest.approx(88.290, abs=0.05)
    with pytest.raises(SystemExit) as e:
        main(["sweep", "--points", "x"])
    assert e.value.code == 2


def test_console_script_imports_no_tool_for_its_listing():
    code = "import sys; from learned.console import main; main([]); print(sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'lightning', 'sysid', 'learned')))"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True).stdout
    loaded = out.strip().splitlines()[-1]
    assert "torch" not in loaded and "lightning" not in loaded, loaded


def test_training_start_up_shows_what_a_user_can_act_on_only():
    """Lightning's accelerator inventory, advertising, seed echo and limit echoes are dropped; the rest stays."""
    from learned._lightning import _without_banners

    said = ("Seed set to 0\nGPU available: False, used: False\nTPU available: False, using: 0 TPU cores\n"
            "\N{ELECTRIC LIGHT BULB} Tip: For seamless cloud logging, try installing [litlogger]\n"
            "`Trainer(limit_val_batches=1.0)` was configured so 100% of the batches will be used..\n"
            "Missing logger folder: out/x\n  | Name | Type        | Params\n")
    assert _without_banners(said) == "Missing logger folder: out/x\n  | Name | Type        | Params\n"


def test_training_warnings_are_one_plain_line_and_internal_ones_are_not_shown(capsys):
    import warnings

    from learned._lightning import _plain_warnings

    with _plain_warnings():
        warnings.warn("TrialDataModule: 5 of 100 trials skipped (k10_t1: status stuck)", UserWarning)
        warnings.warn("`isinstance(treespec, LeafSpec)` is deprecated, use `isinstance(treespec, TreeSpec)`",
                      DeprecationWarning)
    err = capsys.readouterr().err
    assert err == "warning: TrialDataModule: 5 of 100 trials skipped (k10_t1: status stuck)\n"
