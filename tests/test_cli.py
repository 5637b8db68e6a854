"""The ``python -m sysid.simulate`` contract, tested through real subprocesses.

The subprocesses of this file start together in a thread pool (each costs about a second
and a half of interpreter and torch start-up), every one in its own empty working folder, so
that "no output files were created" can be checked by listing that folder. One case of each
kind of bad input runs as a subprocess; the full list of bad inputs also runs in-process
through the same entry point (``run_cli(main)``), which is cheap.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

import sysid
import sysid.solver.simulator  # sysid.solver.simulator.simulate below (the CLI module no longer imports it)

REPO = Path(__file__).resolve().parents[1]
KNOTS = ",".join(["3"] * 8 + ["-3"] * 33)  # 8 x (+3 N) then 33 x (-3 N), 5 ms apart

# docs/physics.md, "Reference values" (t_launch [s], omega_launch [rad/s])
REFERENCE = {
    "simple_poly": (["--model", "simple", "--poly", "0.1", "2", "--trajectory", "traj.csv"], 0.07273, 116.125),
    "rotor_poly": (["--model", "rotor", "--poly", "0.1", "2", "--trajectory", "traj.csv", "--plot", "plot.png"],
                   0.10635, 88.290),
    "rotor_knots": (["--model", "rotor", "--knots", KNOTS, "--trajectory", "traj.csv"], 0.07946, 98.975),
}
T_TOL, OMEGA_TOL = 1e-4, 0.05  # s, rad/s: docs/physics.md's "worth finding" thresholds

OTHER = {
    "clipped": ["--model", "simple", "--knots", "6,6,4,2,0,-1"],
    "overrides": ["--model", "rotor", "--poly", "0.1", "2", "--f0", "2.9", "--set", "actuator.mass=0.02",
                  "--set", "friction.law=stribeck", "--config", "{config}"],
    "negative_first_knot": ["--model", "rotor", "--knots", "-3,3", "--knot-dt", "0.01"],
    "help": ["--help"],
}

# Bad input: exit status 2, one stderr line containing the fragment, no traceback, no files.
OUT = ["--trajectory", "out/t.csv", "--plot", "out/p.png"]
POLY = ["--model", "rotor", "--poly", "0.1", "2"]
BAD = {
    "t_d_negative": (["--model", "rotor", "--poly", "-1", "2"], "error: --poly: t_d must be > 0, got -1"),
    "t_d_zero": (["--model", "simple", "--poly", "0", "2"], "--poly: t_d must be > 0, got 0"),
    "n_zero": (["--model", "rotor", "--poly", "0.1", "0"], "--poly: n must be > 0, got 0"),
    "n_negative": (["--model", "rotor", "--poly", "0.1", "-2.5"], "--poly: n must be > 0, got -2.5"),
    "t_d_unparsable": (["--model", "rotor", "--poly", "fast", "2"], "--poly: t_d must be a number, got 'fast'"),
    "t_d_nan": (["--model", "rotor", "--poly", "nan", "2"], "--poly: t_d must be finite"),
    "n_inf": (["--model", "rotor", "--poly", "0.1", "-inf"], "--poly: n must be finite"),
    "f0_inf": (POLY + ["--f0", "inf"], "--f0 must be finite"),
    "f0_unparsable": (POLY + ["--f0", "3N"], "--f0 must be a number, got '3N'"),
    "poly_one_value": (["--model", "rotor", "--poly", "0.1"], "--poly: expected 2 arguments"),
    "zero_knots": (["--model", "rotor", "--knots", ""], "--knots: expected 1 to 1000 values, got 0"),
    "too_many_knots": (["--model", "rotor", "--knots", ",".join(["1"] * 1001)],
                       "--knots: expected 1 to 1000 values, got 1001"),
    "knot_unparsable": (["--model", "rotor", "--knots", "3,3,x"], "--knots: value 3 must be a number, got 'x'"),
    "knot_empty": (["--model", "rotor", "--knots", "3,,3"], "--knots: value 2 must be a number"),
    "knot_nan": (["--model", "rotor", "--knots", "3,nan"], "--knots: value 2 must be finite"),
    "knot_dt_zero": (["--model", "rotor", "--knots", "3,0", "--knot-dt", "0"], "--knot-dt must be > 0"),
    "knot_dt_inf": (["--model", "rotor", "--knots", "3,0", "--knot-dt", "inf"], "--knot-dt must be finite"),
    "missing_config": (POLY + ["--config", "{missing}"], "cannot read config"),
    "config_is_a_directory": (POLY + ["--config", "{config_dir}"], "config is a directory, not a regular file"),
    "invalid_yaml": (POLY + ["--config", "{bad_yaml}"], "invalid YAML"),
    "invalid_config_value": (POLY + ["--config", "{bad_value}"], "'actuator.mass' must be positive"),
    "config_unknown_key": (POLY + ["--config", "{bad_key}"], "unknown key 'leg.colour'"),
    "unknown_set_key": (POLY + ["--set", "leg.colour=3"], "--set: unknown parameter 'leg.colour'"),
    "set_without_value": (POLY + ["--set", "leg.theta0"], "--set: expected KEY=VALUE"),
    "set_unparsable": (POLY + ["--set", "actuator.mass=heavy"], "--set: 'actuator.mass' must be a number"),
    "set_non_finite": (POLY + ["--set", "extensor.k=inf"], "--set: 'extensor.k' must be finite"),
    "set_invalid_value": (POLY + ["--set", "actuator.mass=-1"], "'actuator.mass' must be positive"),
    "set_bad_law": (POLY + ["--set", "friction.law=sticky"], "'friction.law' must be one of"),
    "unknown_model": (["--model", "ideal", "--poly", "0.1", "2"], "unknown model 'ideal'"),
    "missing_command": (["--model", "rotor"], "one of the arguments --poly --knots is required"),
    "both_commands": (POLY + ["--knots", "3"], "not allowed with"),
    "f0_with_knots": (["--model", "rotor", "--knots", "3", "--f0", "3"], "--f0 applies to --poly only"),
    "unknown_option": (POLY + ["--colour", "red"], "unrecognized arguments"),
    "bad_plot_type": (POLY + ["--plot", "out/p.xyz"], "--plot: unsupported file type 'xyz'"),
}


# One case of each kind of bad input runs as a real subprocess; all of them run in-process too.
BAD_SUBPROCESS = ["t_d_negative", "n_zero", "t_d_unparsable", "knot_nan", "missing_config", "invalid_config_value",
                  "unknown_set_key", "zero_knots", "too_many_knots", "unknown_model", "missing_command"]


def _with_outputs(args: list[str]) -> list[str]:
    return args + ([] if "--plot" in args else OUT)


def _config_files(folder: Path) -> dict[str, Path]:
    """Config files for the cases (placeholders ``{config}``, ``{bad_yaml}``, ... in BAD/OTHER)."""
    yaml_text = (REPO / "configs" / "catapult.yaml").read_text()
    subs = {
        "config": folder / "good.yaml",
        "missing": folder / "missing.yaml",
        "config_dir": folder,
        "bad_yaml": folder / "bad.yaml",
        "bad_value": folder / "bad_value.yaml",
        "bad_key": folder / "bad_key.yaml",
    }
    subs["config"].write_text(yaml_text)
    subs["bad_yaml"].write_text("leg: {projectile_mass: [\n")
    subs["bad_value"].write_text(yaml_text.replace("mass: 0.015", "mass: -0.015"))
    subs["bad_key"].write_text(yaml_text.replace("leg:\n", "leg:\n  colour: 1.0\n"))
    return subs


def _fill(args: list[str], subs: dict[str, Path]) -> list[str]:
    return [a.format(**subs) if "{" in a else a for a in args]


def _cli(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.pop("MPLBACKEND", None)
    return subprocess.run([sys.executable, "-m", "sysid.simulate", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Run every case of this file once, in parallel: ``name -> (CompletedProcess, cwd)``."""
    subs = _config_files(tmp_path_factory.mktemp("configs"))
    cases = {}
    for name, (args, *_rest) in REFERENCE.items():
        cases[name] = args
    cases.update(OTHER)
    for name in BAD_SUBPROCESS:
        cases[name] = _with_outputs(BAD[name][0])
    jobs = {}
    with ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 2)) as pool:
        for name, args in cases.items():
            cwd = tmp_path_factory.mktemp(name)
            jobs[name] = (pool.submit(_cli, _fill(args, subs), cwd), cwd)
        return {name: (fut.result(), cwd) for name, (fut, cwd) in jobs.items()}


def _ok(runs, name) -> tuple[dict, Path, subprocess.CompletedProcess]:
    proc, cwd = runs[name]
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1, proc.stdout
    return json.loads(lines[0]), cwd, proc


def _read_csv(path: Path) -> tuple[list[str], list[dict]]:
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        return list(reader.fieldnames), list(reader)


# ----------------------------------------------------------------------------- reference values
@pytest.mark.parametrize("name", list(REFERENCE))
def test_reference_values(runs, name):
    out, _, proc = _ok(runs, name)
    _, t_ref, om_ref = REFERENCE[name]
    assert out["launched"] is True
    assert out["t_launch_s"] == pytest.approx(t_ref, abs=T_TOL)
    assert out["omega_launch_rad_s"] == pytest.approx(om_ref, abs=OMEGA_TOL)
    assert out["theta_launch_rad"] == pytest.approx(2.0, abs=1e-9)  # launches at the spring's end
    assert out["command_clipped"] is False
    assert proc.stderr == ""


def test_json_keys_and_values(runs, params):
    for name in REFERENCE:
        out, _, _ = _ok(runs, name)
        for key in ("model", "launched", "t_launch_s", "omega_launch_rad_s", "theta_launch_rad", "modes",
                    "peak_tension_N", "f0_N", "command_clipped", "command"):
            assert key in out, (name, key)
        assert out["model"] == name.split("_")[0]
        modes = out["modes"]
        assert modes[0] == ["pre", 0.0] and modes[-1][0] == "post"
        assert all(isinstance(s, str) and isinstance(t, float) for s, t in modes)
        assert [t for _, t in modes] == sorted(t for _, t in modes)
        assert modes[-1][1] == out["t_launch_s"]
        assert out["peak_tension_N"] > 0
    simple, _, _ = _ok(runs, "simple_poly")
    assert simple["f0_N"] == pytest.approx(float(sysid.make_model("simple").default_f0(params)), rel=1e-12)
    assert simple["command"] == {"kind": "poly", "t_d_s": 0.1, "n": 2.0, "f0_N": simple["f0_N"]}
    assert [s for s, _ in simple["modes"]] == ["pre", "spring", "free", "post"]
    rotor, _, _ = _ok(runs, "rotor_poly")
    assert rotor["f0_N"] == 3.0  # f_max
    assert [s for s, _ in rotor["modes"]] == ["pre", "spring_taut", "nospring_taut", "post"]
    knots, _, _ = _ok(runs, "rotor_knots")
    assert knots["f0_N"] == 3.0  # the first knot
    assert knots["command"]["kind"] == "knots" and knots["command"]["n_knots"] == 41
    assert knots["command"]["knot_dt_s"] == 0.005
    assert knots["command"]["values_N"] == [3.0] * 8 + [-3.0] * 33


# ----------------------------------------------------------------------------- output files
@pytest.mark.parametrize("name", list(REFERENCE))
def test_trajectory_csv_round_trips_the_launch(runs, name):
    out, cwd, _ = _ok(runs, name)
    header, rows = _read_csv(cwd / "traj.csv")
    rotor = out["model"] == "rotor"
    expected = ["t_s", "theta_rad", "theta_dot_rad_s"] + (["x_m", "x_dot_m_s"] if rotor else []) + \
               ["command_N", "delivered_N", "tension_N", "state"]
    assert header == expected
    assert len(rows) > 20
    t = [float(r["t_s"]) for r in rows]
    assert t[0] == 0.0 and all(b >= a for a, b in zip(t, t[1:]))
    assert float(rows[0]["theta_rad"]) == pytest.approx(0.246)
    states = {r["state"] for r in rows}
    assert states <= {s for s, _ in out["modes"]}
    last = rows[-1]
    assert last["state"] == "post"
    assert float(last["t_s"]) == pytest.approx(out["t_launch_s"], abs=1e-12)
    assert float(last["theta_dot_rad_s"]) == pytest.approx(out["omega_launch_rad_s"], abs=1e-9)
    assert float(last["theta_rad"]) == pytest.approx(out["theta_launch_rad"], abs=1e-12)
    moving = [float(r["tension_N"]) for r in rows if r["state"] not in ("pre", "post")]
    assert min(moving) - 1e-9 <= out["peak_tension_N"] <= max(moving) + 1e-9
    f_max = 3.0 if rotor else float("inf")
    assert all(-f_max <= float(r["command_N"]) <= f_max for r in rows)
    assert sorted(os.listdir(cwd)) == sorted(["traj.csv"] + (["plot.png"] if name == "rotor_poly" else []))


def test_plot_is_a_png(runs):
    _, cwd, _ = _ok(runs, "rotor_poly")
    png = cwd / "plot.png"
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > 10_000
    assert not [p for p in os.listdir(cwd) if p.startswith(".")]  # no temporary files left behind


def test_clipped_command_warns_on_one_stderr_line(runs):
    out, _, proc = _ok(runs, "clipped")
    assert out["command_clipped"] is True
    assert out["f0_N"] == 6.0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("warning:") and "clipped" in lines[0]


def test_overrides_match_the_library(runs, params):
    out, _, proc = _ok(runs, "overrides")
    assert proc.stderr == ""
    assert out["overrides"] == {"actuator.mass": 0.02, "friction.law": "stribeck"}
    assert out["f0_N"] == 2.9 and out["command"]["f0_N"] == 2.9
    # the CLI is a thin layer: the same library calls give the same numbers
    p = params.with_overrides({"actuator.mass": 0.02, "friction.law": "stribeck"})
    res = sysid.solver.simulator.simulate(sysid.make_model("rotor"), p, sysid.PolyDecay(2.9, 0.1, 2.0))
    expected = res.summary(0)
    for key in ("launched", "t_launch_s", "omega_launch_rad_s", "theta_launch_rad", "peak_tension_N", "modes"):
        if isinstance(out[key], float):
            assert out[key] == pytest.approx(expected[key], rel=1e-12), key
        elif key == "modes":
            assert [m[0] for m in out[key]] == [m[0] for m in expected[key]]
            assert [m[1] for m in out[key]] == pytest.approx([m[1] for m in expected[key]], rel=1e-12)
        else:
            assert out[key] == expected[key], key
    assert out["t_launch_s"] != pytest.approx(REFERENCE["rotor_poly"][1], abs=T_TOL)


def test_negative_first_knot_is_a_value(runs):
    out, _, _ = _ok(runs, "negative_first_knot")
    assert out["command"]["values_N"] == [-3.0, 3.0] and out["f0_N"] == -3.0
    assert out["command"]["knot_dt_s"] == 0.01


def test_help(runs):
    proc, _ = runs["help"]
    assert proc.returncode == 0 and "--poly" in proc.stdout and "--knots" in proc.stdout


# ----------------------------------------------------------------------------- bad input
def _check_bad(code: int, stdout: str, stderr: str, cwd: Path, fragment: str) -> None:
    assert code == 2, (stdout, stderr)
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("error: ")
    assert fragment in lines[0]
    assert "Traceback" not in stderr
    assert stdout == ""
    assert os.listdir(cwd) == []  # no output files, not even the out/ folder


@pytest.mark.parametrize("name", BAD_SUBPROCESS)
def test_bad_input_exits_2_with_one_line(runs, name):
    proc, cwd = runs[name]
    _check_bad(proc.returncode, proc.stdout, proc.stderr, cwd, BAD[name][1])


@pytest.fixture(scope="module")
def config_files(tmp_path_factory):
    return _config_files(tmp_path_factory.mktemp("configs_inproc"))


@pytest.mark.parametrize("name", list(BAD))
def test_bad_input_in_process(name, config_files, tmp_path, monkeypatch, capsys):
    # same entry point as `python -m sysid.simulate` (run_cli(main)), without the interpreter start-up
    from sysid._cli import run_cli
    from sysid.simulate import main

    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as info:
        run_cli(main, _fill(_with_outputs(BAD[name][0]), config_files))
    captured = capsys.readouterr()
    _check_bad(info.value.code, captured.out, captured.err, tmp_path, BAD[name][1])


# ----------------------------------------------------------------------------- atomic outputs
def test_atomic_outputs_all_or_nothing(tmp_path):
    from sysid import InputError
    from sysid._cli import AtomicOutputs

    old = tmp_path / "a.csv"
    old.write_text("old")

    def fail(tmp):
        tmp.write_text("partial")
        raise OSError(28, "No space left on device")

    with pytest.raises(InputError, match=r"--plot: cannot write .*b\.png.*No space left"):
        with AtomicOutputs() as out:
            out.stage(old, lambda tmp: tmp.write_text("new"), what="--trajectory")
            out.stage(tmp_path / "b.png", fail, what="--plot")
    assert sorted(os.listdir(tmp_path)) == ["a.csv"] and old.read_text() == "old"

    with AtomicOutputs() as out:
        out.stage(old, lambda tmp: tmp.write_text("new"))
        out.stage(tmp_path / "sub" / "c.txt", lambda tmp: tmp.write_text("c"))
        assert old.read_text() == "old"  # nothing moves before commit
    assert old.read_text() == "new" and (tmp_path / "sub" / "c.txt").read_text() == "c"
    assert sorted(os.listdir(tmp_path)) == ["a.csv", "sub"]
    assert old.stat().st_mode & 0o044  # readable by others as a normal file (mkstemp makes 0600)


def test_parser_error_is_one_line(capsys):
    from sysid._cli import ArgumentParser

    ap = ArgumentParser(prog="tool")
    ap.add_argument("--x", type=int, required=True)
    with pytest.raises(SystemExit) as info:
        ap.parse_args(["--x", "y"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: argument --x: invalid int value")
    assert ap.parse_args(["--x", "-3"]).x == -3
