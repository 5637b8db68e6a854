"""``(t_d, n)`` sweeps (:mod:`sysid.control.sweep`): docs/physics.md's ranges, one batched call, the CLI contract."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import sysid
import sysid.control.sweep as sweep_mod
from sysid._cli import run_cli
from sysid.control.sweep import CSV_COLUMNS, sweep_poly
from sysid.sweep import main

REPO = Path(__file__).resolve().parents[1]
TD = np.linspace(0.01, 0.2, 8)   # a modest grid over docs/physics.md's sweep ranges (corners included)
NN = np.linspace(0.5, 8.0, 7)


def test_sweep_rotor_reproduces_physics_ranges(params):
    """Rotordynamics sweep: 84.1-89.6 rad/s (spread < 10), launch times 0.056-0.223 s."""
    r = sweep_poly(sysid.RotorModel(), params, TD, NN)
    s = r.summary()
    assert s["n_launched"] == TD.size * NN.size
    om, tl = s["omega_launch_rad_s"], s["t_launch_s"]
    assert om["min"] == pytest.approx(84.1, abs=0.1) and om["max"] == pytest.approx(89.6, abs=0.1)
    assert om["spread"] < 10.0
    assert tl["min"] == pytest.approx(0.056, abs=1e-3) and tl["max"] == pytest.approx(0.223, abs=1e-3)
    assert r.full_stroke.all()


def test_sweep_simple_reproduces_physics_ranges(params):
    """Simple model (f0 = F_bal): 109.9-130.2 rad/s, launch times 0.035-0.170 s (variation ~0.135 s)."""
    r = sweep_poly(sysid.SimpleModel(), params, TD, NN)
    s = r.summary()
    assert s["f0_N"] == pytest.approx(5.466, abs=1e-3)
    om, tl = s["omega_launch_rad_s"], s["t_launch_s"]
    assert om["min"] == pytest.approx(109.9, abs=0.15) and om["max"] == pytest.approx(130.2, abs=0.1)
    assert tl["min"] == pytest.approx(0.035, abs=1e-3) and tl["max"] == pytest.approx(0.170, abs=1e-3)


def test_sweep_is_one_batched_simulation(params, monkeypatch):
    calls = []
    real = sweep_mod.simulate

    def counting(model, p, profile, **kw):
        calls.append(profile.batch)
        return real(model, p, profile, **kw)

    monkeypatch.setattr(sweep_mod, "simulate", counting)
    sweep_poly(sysid.RotorModel(), params, TD[:3], NN[:4])
    assert calls == [12]


def test_sweep_matches_single_simulations(params):
    """Grid points agree with one-row simulations of the same (t_d, n) (docs/physics.md reference values)."""
    r = sweep_poly(sysid.RotorModel(), params, [0.1, 0.2], [1.0, 2.0])
    # rotor, t_d 0.1, n 2: 0.10635 s, 88.290 rad/s; t_d 0.2, n 1: 0.10027 s, 84.090 rad/s
    assert r.t_launch[0, 1] == pytest.approx(0.10635, abs=1e-4)
    assert r.omega_launch[0, 1] == pytest.approx(88.290, abs=0.05)
    assert r.t_launch[1, 0] == pytest.approx(0.10027, abs=1e-4)
    assert r.omega_launch[1, 0] == pytest.approx(84.090, abs=0.05)


def test_sweep_cli_writes_csv_png_summary(tmp_path):
    out = tmp_path / "sw"
    proc = subprocess.run([sys.executable, "-m", "sysid.sweep", "--model", "rotor", "--points", "3", "2",
                           "--td-range", "0.05", "0.15", "--n-range", "1", "4", "--out", str(out)],
                          capture_output=True, text=True, cwd=REPO, timeout=120)
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.reader((out / "sweep.csv").open()))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert len(rows) == 1 + 6
    assert [float(x) for x in rows[1][:2]] == [0.05, 1.0]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["grid"] == {"t_d_s": [0.05, 0.15, 3], "n": [1.0, 4.0, 2]}
    om = [float(r[4]) for r in rows[1:]]
    assert summary["omega_launch_rad_s"]["min"] == pytest.approx(min(om))
    assert (out / "sweep.png").stat().st_size > 10_000


BAD = {
    "td_reversed": (["--td-range", "0.2", "0.1"], "--td-range: HI must be >= LO"),
    "td_negative": (["--td-range", "-0.1", "0.1"], "--td-range: LO must be > 0"),
    "n_unparsable": (["--n-range", "one", "2"], "--n-range: LO must be a number"),
    "n_nan": (["--n-range", "1", "nan"], "--n-range: HI must be finite"),
    "grid_zero": (["--points", "0", "4"], "--points: NT must be between 1 and"),
    "grid_float": (["--points", "4", "2.5"], "--points: NN must be an integer"),
    "grid_degenerate": (["--points", "3", "3", "--td-range", "0.1", "0.1"], "LO and HI are equal"),
    "unknown_set": (["--set", "actuator.colour=3"], "--set: unknown parameter"),
    "model": (["--model", "stiff"], "unknown model 'stiff'"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_sweep_cli_bad_input_exit_2_one_line(name, tmp_path, capsys):
    extra, fragment = BAD[name]
    argv = ["--model", "rotor", "--out", str(tmp_path / "o")] + extra
    if "--model" in extra:
        argv = argv[2:]
    with pytest.raises(SystemExit) as exc:
        run_cli(main, argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert err.count("\n") == 1 and err.startswith("error: ") and fragment in err, err
    assert not (tmp_path / "o").exists()
