"""A corpus of bad inputs to the physics layer's commands: none of them may hurt.

Every case runs one command (``sysid.simulate``, ``sweep``, ``shoot``, ``fit``, ``fit_actuator``,
``rig``, ``plot_trials``) on one bad input (a device or FIFO as a file, a file over its size
limit, a gzip bomb, deeply nested or non-UTF-8 YAML, an unknown key, a non-finite or absurd
value, a count that would run for hours, a manifest entry that leaves the dataset or repeats a
table, a damaged trial table, an output that is an input or a link) and asserts the contract of
the command line: exit status 2, exactly one stderr line, ``error: `` and a text naming the file or
flag, no traceback, nothing on stdout, and the folder the command ran in unchanged (no output file
written, no input modified or removed).

Commands run in-process (:func:`sysid._cli.run_cli`) except where a regression would block or
exhaust the test process (a FIFO, ``/dev/zero``): those run in a subprocess with a timeout.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import os
import stat
import subprocess
import sys
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import pytest

from sysid._cli import run_cli
from sysid._io import MAX_TABLE_BYTES, MAX_TEXT_BYTES, MAX_YAML_DEPTH

from test_dataset import MANIFEST_HEADER, csv_text, marker_frame

REPO = Path(__file__).resolve().parents[1]
CONFIG = (REPO / "configs" / "catapult.yaml").read_text()
ROW = "{tid},A,{file},6000,poly,3,0.1,2,,,"
POLY = ["--model", "rotor", "--poly", "0.1", "2"]
needs_fifo = pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs os.mkfifo")
needs_dev_zero = pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="needs /dev/zero")


# ----------------------------------------------------------------------------- helpers
@dataclass
class Case:
    """One bad input: the command, its arguments, and a text the error line must contain."""

    module: str
    args: list[str]
    expect: str
    subprocess: bool = False          # run in a child process (a regression could block or exhaust memory)
    outputs: list[str] = field(default_factory=list)   # paths (relative to the folder) that must not appear


def _config(d: Path, text: str = CONFIG, name: str = "c.yaml") -> str:
    p = d / name
    p.write_text(text)
    return str(p)


def _dataset(d: Path, rows: list[str], tables: dict[str, bytes]) -> Path:
    root = d / "ds"
    (root / "trials").mkdir(parents=True)
    (root / "manifest.csv").write_text(MANIFEST_HEADER + "\n" + "\n".join(rows) + "\n")
    for name, data in tables.items():
        (root / "trials" / name).write_bytes(data)
    return root


def _good_table(fps: float = 6000.0) -> bytes:
    return csv_text(marker_frame(240, fps=fps)).encode()


@functools.lru_cache(maxsize=1)
def _gzip_bomb() -> bytes:
    """A gzip stream of zeros just over :data:`MAX_TABLE_BYTES` (about 0.3 MB on disk)."""
    c = zlib.compressobj(9, zlib.DEFLATED, 16 + zlib.MAX_WBITS)
    block = b"\0" * 2**20
    parts = [c.compress(block) for _ in range(MAX_TABLE_BYTES // 2**20 + 1)]
    return b"".join(parts) + c.flush()


def _fit(root: Path, *extra: str) -> Case:
    return Case("sysid.fit", ["--dataset", str(root), "--out", str(root.parent / "run"), *extra], "", outputs=["run"])


def _snapshot(d: Path) -> dict[str, tuple]:
    """Every entry under ``d``: its type and, for regular files, size and content hash (FIFOs are never opened)."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(d):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            st = os.lstat(p)
            key = str(p.relative_to(d))
            if stat.S_ISREG(st.st_mode):
                out[key] = ("file", st.st_size, st.st_mtime_ns, hashlib.sha1(p.read_bytes()).hexdigest())
            elif stat.S_ISLNK(st.st_mode):
                out[key] = ("link", os.readlink(p))
            else:
                out[key] = (stat.S_IFMT(st.st_mode),)
    return out


# ----------------------------------------------------------------------------- the corpus
def _dev_zero_config(d):
    return Case("sysid.simulate", [*POLY, "--config", "/dev/zero"], "/dev/zero: config is a character device",
                subprocess=True)


def _fifo_config(d):
    os.mkfifo(d / "c.yaml")
    return Case("sysid.sweep", ["--model", "simple", "--config", str(d / "c.yaml"), "--out", str(d / "out")],
                f"{d / 'c.yaml'}: config is a FIFO, not a regular file", subprocess=True, outputs=["out"])


def _fifo_trial(d):
    root = _dataset(d, [ROW.format(tid="t1", file="trials/t1.csv")], {})
    os.mkfifo(root / "trials" / "t1.csv")
    c = _fit(root)
    c.expect, c.subprocess = f"{root / 'trials' / 't1.csv'}: skipped: trial table is a FIFO, not a regular file", True
    return c


def _dev_zero_record(d):
    return Case("sysid.fit_actuator", ["--csv", "/dev/zero", "--out", str(d / "run")],
                "/dev/zero: record is a character device", subprocess=True, outputs=["run"])


def _gzip_bomb_trial(d):
    root = _dataset(d, [ROW.format(tid="t1", file="trials/t1.csv.gz")], {"t1.csv.gz": _gzip_bomb()})
    c = _fit(root)
    c.expect = f"{root / 'trials' / 't1.csv.gz'}: skipped: gzip data expands beyond the limit of 256 MiB"
    return c


def _big_config(d):
    text = CONFIG + "#" * 79 + "\n"
    text = text * (5 * 2**20 // len(text) + 1)                 # 5 MB of (repeated, commented) YAML
    assert len(text) > MAX_TEXT_BYTES
    cfg = _config(d, text)
    return Case("sysid.sweep", ["--model", "simple", "--config", cfg, "--out", str(d / "out")],
                f"{cfg}: config is 5 MiB, over the limit of 4 MiB", outputs=["out"])


def _deep_flow_config(d):
    cfg = _config(d, CONFIG + "extra: " + "[" * 100_000 + "]" * 100_000 + "\n")
    return Case("sysid.shoot", ["--config", cfg, "--target", "85", "0.06"],
                f"{cfg}: config nests deeper than {MAX_YAML_DEPTH} levels")


def _deep_block_profiles(d):
    p = d / "profiles.yaml"
    p.write_text("".join("  " * k + f"- k{k}:\n" for k in range(200)) + "  " * 200 + "  1\n")
    return Case("sysid.rig", ["--profiles", str(p), "--seed", "1", "--out", str(d / "out")],
                f"--profiles: {p}: profile set nests deeper than {MAX_YAML_DEPTH} levels", outputs=["out"])


def _non_utf8_config(d):
    p = d / "c.yaml"
    p.write_bytes(CONFIG.encode().replace(b"# kg, steel ball", b"# kg, caf\xe9 ball"))
    return Case("sysid.rig", ["--config", str(p), "--profiles", "v1", "--seed", "1", "--out", str(d / "out")],
                f"{p}: config is not UTF-8 text (byte 0xe9 on line 5)", outputs=["out"])


def _yaml_syntax_error(d):
    cfg = _config(d, CONFIG.replace("  mass: 0.015", "  mass: [0.015"))
    return Case("sysid.simulate", [*POLY, "--config", cfg], f"{cfg}: invalid YAML at line ")


def _unknown_key(d):
    cfg = _config(d, CONFIG.replace("  f_max: 3.0", "  f_max: 3.0\n  f_maxx: 4.0"))
    c = _fit(_dataset(d, [ROW.format(tid="t1", file="trials/t1.csv")], {"t1.csv": _good_table()}), "--config", cfg)
    c.expect = f"{cfg}: unknown key 'actuator.f_maxx'"
    return c


def _nan_override(d):
    return Case("sysid.simulate", [*POLY, "--set", "actuator.mass=nan", "--trajectory", str(d / "t.csv")],
                "--set: 'actuator.mass' must be finite, got 'nan'", outputs=["t.csv"])


def _absurd_stiffness(d):
    return Case("sysid.simulate", [*POLY, "--set", "extensor.k=1e300", "--plot", str(d / "p.png")],
                "--set: 'extensor.k' = 1e+300 N/m is outside the physical range (|value| <= 1e+07 N/m)",
                outputs=["p.png"])


def _absurd_stiffness_in_config(d):
    cfg = _config(d, CONFIG.replace("k: 2780.0", "k: 1.0e300"))
    return Case("sysid.sweep", ["--model", "rotor", "--config", cfg, "--out", str(d / "out")],
                f"{cfg}: 'extensor.k' = 1e+300 N/m is outside the physical range", outputs=["out"])


def _rig_billion_trials(d):
    return Case("sysid.rig", ["--profiles", "v1", "--trials", "1000000000", "--seed", "1", "--out", str(d / "out")],
                "--trials must be between 1 and 10000, got 1000000000", outputs=["out"])


def _rig_too_many_in_all(d):
    return Case("sysid.rig", ["--profiles", "v2", "--trials", "5000", "--seed", "1", "--out", str(d / "out")],
                "--trials: 30 profiles x 5000 trials = 150000 trials, more than the limit of 100000", outputs=["out"])


def _sweep_huge_grid(d):
    return Case("sysid.sweep", ["--model", "simple", "--points", "100000", "100000", "--out", str(d / "out")],
                "--points: NT * NN must be at most 100000, got 10000000000", outputs=["out"])


def _shoot_huge_grid(d):
    return Case("sysid.shoot", ["--grid", "80", "95", "1000000", "0.05", "0.2", "1000000", "--out", str(d / "out")],
                "--grid: NW must be between 1 and 1000, got 1000000", outputs=["out"])


def _shoot_too_many_knots(d):
    return Case("sysid.shoot", ["--target", "85", "0.06", "--knot-dt", "1e-9"],
                "--horizon/--knot-dt: at most 1000 knots")


def _zero_knot_dt(d):
    return Case("sysid.simulate", ["--model", "rotor", "--knots", "3,1", "--knot-dt", "0"],
                "--knot-dt must be > 0, got 0")


def _negative_decay_time(d):
    return Case("sysid.simulate", ["--model", "simple", "--poly", "-0.1", "2"], "--poly: t_d must be > 0, got -0.1")


def _zero_grid_count(d):
    return Case("sysid.sweep", ["--model", "simple", "--points", "0", "4", "--out", str(d / "out")],
                "--points: NT must be between 1 and 100000, got 0", outputs=["out"])


def _fit_many_starts(d):
    root = _dataset(d, [ROW.format(tid="t1", file="trials/t1.csv")], {"t1.csv": _good_table()})
    c = _fit(root, "--starts", "1000000")
    c.expect = "--starts must be at most 100, got 1000000"
    return c


def _actuator_zero_decimation(d):
    rec = d / "rec.csv"
    rec.write_text("t_s,force_N,position_m\n" + "".join(f"{k * 1e-3},0,0\n" for k in range(300)))
    return Case("sysid.fit_actuator", ["--csv", str(rec), "--decimation", "0", "--out", str(d / "run")],
                "--decimation must be >= 1, got 0", outputs=["run"])


def _manifest_parent_file(d):
    (d / "secret.csv").write_bytes(_good_table())
    root = _dataset(d, [ROW.format(tid="t1", file="../secret.csv")], {})
    c = _fit(root)
    c.expect = f"{root / 'manifest.csv'}: line 2: file '../secret.csv' is outside the dataset folder"
    return c


def _manifest_duplicate_file(d):
    root = _dataset(d, [ROW.format(tid="t1", file="trials/t1.csv"), ROW.format(tid="t2", file="trials/t1.csv")],
                    {"t1.csv": _good_table()})
    return Case("sysid.plot_trials", ["--dataset", str(root), "--out", str(d / "f.png")],
                f"{root / 'manifest.csv'}: line 3: file 'trials/t1.csv' is listed twice (first on line 2)",
                outputs=["f.png"])


def _manifest_too_many_rows(d):
    rows = [ROW.format(tid=f"t{k}", file=f"trials/t{k}.csv") for k in range(100_001)]
    root = _dataset(d, rows, {})
    return Case("sysid.plot_trials", ["--dataset", str(root), "--out", str(d / "f.png")],
                f"{root / 'manifest.csv'}: 100001 trials listed, more than the limit of 100000 per manifest",
                outputs=["f.png"])


def _truncated_trial_row(d):
    lines = _good_table().decode().splitlines()
    lines[-1] = ",".join(lines[-1].split(",")[:3])
    root = _dataset(d, [ROW.format(tid="t1", file="trials/t1.csv")], {"t1.csv": "\n".join(lines).encode()})
    return Case("sysid.plot_trials", ["--dataset", str(root), "--out", str(d / "f.png")],
                f"{root / 'trials' / 't1.csv'}: skipped: line 241: the file ends mid-row (truncated: 3 of 7 fields)",
                outputs=["f.png"])


def _fps_mismatch(d):
    root = _dataset(d, [ROW.format(tid="t1", file="trials/t1.csv")], {"t1.csv": _good_table(fps=5000.0)})
    c = _fit(root)
    c.expect = (f"t1.csv: skipped: column t_s: time step 0.0002 s means 5000 fps, but {root / 'manifest.csv'} "
                f"line 2 (trial 't1') says fps = 6000")
    return c


def _missing_dataset(d):
    return Case("sysid.plot_trials", ["--dataset", str(d / "nope"), "--out", str(d / "f.png")],
                f"{d / 'nope'}: not a dataset folder (no such directory)", outputs=["f.png"])


def _missing_dataset_fit(d):
    c = _fit(d / "nope")
    c.expect = f"--dataset: {d / 'nope'} is not a folder"
    return c


def _trajectory_is_config(d):
    cfg = _config(d)
    return Case("sysid.simulate", [*POLY, "--config", cfg, "--trajectory", cfg],
                f"--trajectory: {cfg!r} is the --config input; choose another path")


def _fit_out_overwrites_config(d):
    root = _dataset(d, [ROW.format(tid="t1", file="trials/t1.csv")], {"t1.csv": _good_table()})
    (d / "run").mkdir()
    cfg = _config(d / "run", name="params.yaml")
    c = _fit(root, "--config", cfg, "--force")
    c.expect, c.outputs = f"--out: {cfg!r} is the --config input; choose another path", []
    return c


def _symlink_plot(d):
    (d / "target.png").write_bytes(b"keep")
    (d / "f.png").symlink_to(d / "target.png")
    root = _dataset(d, [ROW.format(tid="t1", file="trials/t1.csv")], {"t1.csv": _good_table()})
    return Case("sysid.plot_trials", ["--dataset", str(root), "--out", str(d / "f.png")],
                f"--out: {str(d / 'f.png')!r} exists and is a symbolic link")


def _symlink_in_sweep_out(d):
    (d / "out").mkdir()
    (d / "elsewhere.csv").write_text("keep\n")
    (d / "out" / "sweep.csv").symlink_to(d / "elsewhere.csv")
    return Case("sysid.sweep", ["--model", "simple", "--points", "2", "2", "--out", str(d / "out")],
                f"--out: {str(d / 'out' / 'sweep.csv')!r} exists and is a symbolic link")


def _bad_profiles_knots(d):
    p = d / "profiles.yaml"
    p.write_text("- {id: a, kind: knots, knots_N: [" + ",".join(["1"] * 20_000) + "]}\n")
    return Case("sysid.rig", ["--profiles", str(p), "--seed", "1", "--out", str(d / "out")],
                f"--profiles: {p}: entry 1: 20000 knots, more than the limit of 10000", outputs=["out"])


CASES: dict[str, tuple[Callable[[Path], Case], tuple]] = {
    "dev-zero-config": (_dev_zero_config, (needs_dev_zero,)),
    "fifo-config": (_fifo_config, (needs_fifo,)),
    "fifo-trial": (_fifo_trial, (needs_fifo,)),
    "dev-zero-record": (_dev_zero_record, (needs_dev_zero,)),
    "gzip-bomb-trial": (_gzip_bomb_trial, ()),
    "5MB-config": (_big_config, ()),
    "deep-flow-yaml-config": (_deep_flow_config, ()),
    "deep-block-yaml-profiles": (_deep_block_profiles, ()),
    "non-utf8-config": (_non_utf8_config, ()),
    "yaml-syntax-error": (_yaml_syntax_error, ()),
    "unknown-config-key": (_unknown_key, ()),
    "nan-override": (_nan_override, ()),
    "k-1e300-override": (_absurd_stiffness, ()),
    "k-1e300-config": (_absurd_stiffness_in_config, ()),
    "rig-billion-trials": (_rig_billion_trials, ()),
    "rig-too-many-trials": (_rig_too_many_in_all, ()),
    "sweep-huge-grid": (_sweep_huge_grid, ()),
    "shoot-huge-grid": (_shoot_huge_grid, ()),
    "shoot-too-many-knots": (_shoot_too_many_knots, ()),
    "zero-knot-dt": (_zero_knot_dt, ()),
    "negative-t_d": (_negative_decay_time, ()),
    "zero-grid-count": (_zero_grid_count, ()),
    "fit-million-starts": (_fit_many_starts, ()),
    "actuator-zero-decimation": (_actuator_zero_decimation, ()),
    "manifest-parent-file": (_manifest_parent_file, ()),
    "manifest-duplicate-file": (_manifest_duplicate_file, ()),
    "manifest-100001-rows": (_manifest_too_many_rows, ()),
    "truncated-trial-row": (_truncated_trial_row, ()),
    "fps-mismatch": (_fps_mismatch, ()),
    "missing-dataset-plot": (_missing_dataset, ()),
    "missing-dataset-fit": (_missing_dataset_fit, ()),
    "trajectory-is-config": (_trajectory_is_config, ()),
    "fit-out-overwrites-config": (_fit_out_overwrites_config, ()),
    "symlink-plot-out": (_symlink_plot, ()),
    "symlink-in-sweep-out": (_symlink_in_sweep_out, ()),
    "too-many-knots-profile": (_bad_profiles_knots, ()),
}


def _run_subprocess(case: Case, cwd: Path) -> tuple[int, str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), str(REPO / "tests"), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["OMP_NUM_THREADS"] = "1"
    try:
        proc = subprocess.run([sys.executable, "-m", case.module, *case.args], cwd=cwd, env=env, capture_output=True,
                              text=True, timeout=120)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{case.module} {' '.join(case.args)} blocked (no answer in 120 s)")
    return proc.returncode, proc.stdout, proc.stderr


def _run_in_process(case: Case, capsys) -> tuple[int, str, str]:
    main = importlib.import_module(case.module).main
    with pytest.raises(SystemExit) as info:
        run_cli(main, case.args)
    cap = capsys.readouterr()
    return info.value.code, cap.out, cap.err


@pytest.mark.parametrize("name", [pytest.param(k, marks=marks, id=k) for k, (_, marks) in CASES.items()])
def test_bad_input_is_one_error_line_and_writes_nothing(name, tmp_path, monkeypatch, capsys):
    work = tmp_path / "w"
    work.mkdir()
    case = CASES[name][0](work)
    monkeypatch.chdir(work)
    before = _snapshot(work)
    code, out, err = _run_subprocess(case, work) if case.subprocess else _run_in_process(case, capsys)
    assert "Traceback" not in err, err
    lines = err.splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error: "), (code, err)
    assert case.expect in lines[0], lines[0]
    assert out == ""
    for rel in case.outputs:
        assert not os.path.lexists(work / rel), rel
    assert _snapshot(work) == before                     # nothing written, replaced or removed


def test_the_corpus_covers_every_command():
    import inspect

    text = inspect.getsource(sys.modules[__name__])
    for module in ("simulate", "sweep", "shoot", "fit", "fit_actuator", "rig", "plot_trials"):
        assert f'"sysid.{module}"' in text
    assert len(CASES) >= 22
