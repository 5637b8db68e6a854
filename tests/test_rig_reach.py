"""``scripts/rig_reach.py``: the virtual rig's own reach at given launch times (a diagnosis of the truth)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from sysid._cli import run_cli

ROOT = Path(__file__).resolve().parents[1]
TRUTH = ROOT / "datasets" / "virtual-rig-v1" / "truth.json"
_spec = importlib.util.spec_from_file_location("rig_reach", ROOT / "scripts" / "rig_reach.py")
rig_reach = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(rig_reach)


def _run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        run_cli(rig_reach.main, argv)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


@pytest.mark.parametrize("argv, message", [
    ([str(TRUTH), "--t-ms", "abc"], "--t-ms: 'abc' is not a comma-separated list"),
    ([str(TRUTH), "--t-ms", "0,50"], "--t-ms: launch times must lie in (0, 1000) ms"),
    ([str(TRUTH), "--t-ms", ",".join(["50"] * 65)], "65 launch times asked for; at most 64"),
    (["/nonexistent/truth.json", "--t-ms", "50"], "truth: /nonexistent/truth.json does not exist"),
    ([str(TRUTH), "--table", str(ROOT / "README.md")], "--table: cannot read"),
    ([str(TRUTH)], "one of the arguments --t-ms --table is required"),
])
def test_bad_input_is_one_line_and_exit_2(argv, message, capsys):
    code, out, err = _run(argv, capsys)
    assert code == 2 and out == "" and err.startswith("error: ") and err.count("\n") == 1
    assert message in err


def test_a_table_that_is_not_a_profile_table(tmp_path, capsys):
    bad = tmp_path / "profiles.json"
    bad.write_text(json.dumps({"profiles": [{"index": 0}]}))
    code, _, err = _run([str(TRUTH), "--table", str(bad)], capsys)
    assert code == 2 and "not a profile table" in err


def test_a_table_without_slow_targets_searches_nothing(tmp_path, capsys):
    table = tmp_path / "profiles.json"
    table.write_text(json.dumps({"profiles": [{"target_omega_rad_s": 90.0, "target_t_launch_s": 0.1}]}))
    code, out, _ = _run([str(TRUTH), "--table", str(table)], capsys)
    assert code == 0 and "no target below 80 rad/s" in out


def test_reach_at_one_launch_time_brackets_the_tables_rates(tmp_path, capsys):
    """The rig's slowest and fastest full stroke at 110 ms bracket a band (min < max), and a target
    below the slowest gets its least possible miss ``omega_min - target`` (>= 0)."""
    table = tmp_path / "profiles.json"
    table.write_text(json.dumps({"profiles": [{"target_omega_rad_s": 70.0, "target_t_launch_s": 0.11},
                                              {"target_omega_rad_s": 90.0, "target_t_launch_s": 0.11}]}))
    code, out, _ = _run([str(TRUTH), "--table", str(table)], capsys)
    assert code == 0
    header, line = out.strip().splitlines()
    assert header.split() == ["t_ms", "rig_omega_min", "rig_omega_max", "lowest_target", "least_miss"]
    t_ms, lo, hi, target, miss = (float(v) for v in line.split())
    assert t_ms == pytest.approx(110.0) and 70.0 < lo < hi and target == 70.0
    assert miss == pytest.approx(lo - 70.0, abs=2e-3)
