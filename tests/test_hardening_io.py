"""Inputs that must not hurt: outputs over special files or over an input, manifest entries that leave the
dataset folder or repeat a table, and trial tables with rows cut short.

Each case asserts the exact one-line error, the exit status of the command (2) and that nothing was
written, replaced or deleted.
"""

from __future__ import annotations

import gzip
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from sysid import InputError
from sysid._cli import AtomicOutputs, run_cli
from sysid.data.dataset import DatasetWarning, load_dataset
from sysid.data.format import DatasetError

from test_dataset import MANIFEST_HEADER, csv_text, make_dataset, marker_frame

REPO = Path(__file__).resolve().parents[1]
POLY = ["--model", "rotor", "--poly", "0.1", "2"]
ROW = "{tid},A,{file},6000,poly,3,0.1,2,,,"


def _run(module: str, args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.pop("MPLBACKEND", None)
    return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=300)


def _one_error_line(code, stdout: str, stderr: str) -> str:
    assert code == 2, (stdout, stderr)
    assert "Traceback" not in stderr
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr
    return lines[0][len("error: "):]


def _simulate_in_process(args, capsys) -> str:
    from sysid.simulate import main

    with pytest.raises(SystemExit) as info:
        run_cli(main, args)
    out = capsys.readouterr()
    assert out.out == ""
    return _one_error_line(info.value.code, out.out, out.err)


# ============================================================================ item 8: the atomic writer
@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs os.mkfifo")
def test_fifo_as_trajectory_is_refused_and_stays_a_fifo(tmp_path):
    fifo = tmp_path / "traj.csv"
    os.mkfifo(fifo)
    proc = _run("sysid.simulate", POLY + ["--trajectory", str(fifo)], tmp_path)
    msg = _one_error_line(proc.returncode, proc.stdout, proc.stderr)
    assert msg == f"--trajectory: {str(fifo)!r} exists and is a FIFO; write to a regular file or a new path"
    assert proc.stdout == ""
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert sorted(os.listdir(tmp_path)) == ["traj.csv"]           # no temporary file left


def test_trajectory_equal_to_config_is_refused_and_config_unchanged(tmp_path):
    config = tmp_path / "c.yaml"
    config.write_text((REPO / "configs" / "catapult.yaml").read_text())
    before = config.read_bytes(), os.stat(config).st_mtime_ns
    proc = _run("sysid.simulate", POLY + ["--config", str(config), "--trajectory", str(config)], tmp_path)
    msg = _one_error_line(proc.returncode, proc.stdout, proc.stderr)
    assert msg == f"--trajectory: {str(config)!r} is the --config input; choose another path"
    assert (config.read_bytes(), os.stat(config).st_mtime_ns) == before
    assert sorted(os.listdir(tmp_path)) == ["c.yaml"]


def test_output_equal_to_config_through_another_name(tmp_path, monkeypatch, capsys):
    config = tmp_path / "c.yaml"
    config.write_text((REPO / "configs" / "catapult.yaml").read_text())
    (tmp_path / "sub").mkdir()
    monkeypatch.chdir(tmp_path / "sub")
    before = config.read_bytes()
    msg = _simulate_in_process(POLY + ["--config", str(config), "--plot", "../c.yaml"], capsys)
    assert msg == "--plot: '../c.yaml' is the --config input; choose another path"
    os.link(config, tmp_path / "hard.yaml")                          # the same file under another name
    msg = _simulate_in_process(POLY + ["--config", "../c.yaml", "--trajectory", "../hard.yaml"], capsys)
    assert msg == "--trajectory: '../hard.yaml' is the --config input; choose another path"
    assert config.read_bytes() == before


def test_symlink_as_output_is_refused(tmp_path, monkeypatch, capsys):
    target = tmp_path / "real.csv"
    target.write_text("keep")
    link = tmp_path / "link.csv"
    link.symlink_to(target)
    monkeypatch.chdir(tmp_path)
    msg = _simulate_in_process(POLY + ["--trajectory", "link.csv"], capsys)
    assert msg == "--trajectory: 'link.csv' exists and is a symbolic link; write to a regular file or a new path"
    assert link.is_symlink() and target.read_text() == "keep"


@pytest.mark.skipif(not os.path.exists("/dev/null"), reason="needs /dev/null")
def test_atomic_outputs_refuse_special_files_and_inputs(tmp_path):
    from sysid._cli import check_output_path

    with pytest.raises(InputError, match=r"^out: '/dev/null' exists and is a character device; write to a regular "
                                         r"file or a new path$"):
        with AtomicOutputs() as out:
            out.stage("/dev/null", lambda tmp: tmp.write_text("x"), what="out")
    assert stat.S_ISCHR(os.lstat("/dev/null").st_mode)
    with pytest.raises(InputError, match=r"exists and is a directory"):
        check_output_path(tmp_path, "out")
    src = tmp_path / "in.txt"
    src.write_text("input")
    with pytest.raises(InputError, match=r"^--out: '.*in\.txt' is the --in input; choose another path$"):
        with AtomicOutputs(inputs={"--in": src, "--other": None}) as out:
            out.stage(tmp_path / "ok.txt", lambda tmp: tmp.write_text("ok"), what="--ok")
            out.stage(tmp_path / "." / "in.txt", lambda tmp: tmp.write_text("x"), what="--out")
    assert src.read_text() == "input" and sorted(os.listdir(tmp_path)) == ["in.txt"]


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs os.mkfifo")
def test_atomic_outputs_recheck_at_commit(tmp_path):
    target = tmp_path / "a.csv"
    with pytest.raises(InputError, match=r"^--a: '.*a\.csv' exists and is a FIFO"):
        with AtomicOutputs() as out:
            out.stage(target, lambda tmp: tmp.write_text("new"), what="--a")
            os.mkfifo(target)                       # appears between staging and commit
    assert stat.S_ISFIFO(os.lstat(target).st_mode) and sorted(os.listdir(tmp_path)) == ["a.csv"]


def test_regular_file_and_new_path_still_written(tmp_path):
    old = tmp_path / "a.csv"
    old.write_text("old")
    with AtomicOutputs(inputs={"--config": tmp_path / "c.yaml"}) as out:
        out.stage(old, lambda tmp: tmp.write_text("new"))
        out.stage(tmp_path / "b.csv", lambda tmp: tmp.write_text("b"))
    assert old.read_text() == "new" and (tmp_path / "b.csv").read_text() == "b"


# ============================================================================ item 10: manifest file entries
def _dataset(tmp_path: Path, rows: list[str]) -> Path:
    good = csv_text(marker_frame())
    return make_dataset(tmp_path, rows, {"a1.csv": good, "a2.csv": good})


def _manifest_error(root: Path) -> str:
    with pytest.raises(DatasetError) as info:
        load_dataset(root)
    msg = str(info.value)
    assert "\n" not in msg
    return msg


def test_manifest_file_outside_the_dataset_is_a_hard_error(tmp_path):
    outside = tmp_path / "secret.csv"
    outside.write_text(csv_text(marker_frame()))
    root = _dataset(tmp_path, [ROW.format(tid="a1", file="trials/a1.csv"), ROW.format(tid="x", file="../secret.csv")])
    man = root / "manifest.csv"
    assert _manifest_error(root) == f"{man}: line 3: file '../secret.csv' is outside the dataset folder {str(root)!r}"
    # the whole manifest is checked, also when loading one profile, and in the middle of a path
    with pytest.raises(DatasetError, match=r"line 3: file '\.\./secret\.csv' is outside"):
        load_dataset(root, profile_id="B")
    root2 = _dataset(tmp_path / "2", [ROW.format(tid="x", file="trials/../../secret.csv")])
    assert _manifest_error(root2) == (f"{root2 / 'manifest.csv'}: line 2: file 'trials/../../secret.csv' is outside "
                                      f"the dataset folder {str(root2)!r}")


def test_manifest_absolute_file_is_a_hard_error(tmp_path):
    outside = tmp_path / "secret.csv"
    outside.write_text(csv_text(marker_frame()))
    root = _dataset(tmp_path, [ROW.format(tid="x", file=str(outside))])
    assert _manifest_error(root) == (f"{root / 'manifest.csv'}: line 2: file {str(outside)!r} is an absolute path "
                                     f"(trial files are named relative to the dataset folder)")
    inside = _dataset(tmp_path / "2", [ROW.format(tid="x", file=str(tmp_path / "2" / "ds" / "trials" / "a1.csv"))])
    assert "is an absolute path" in _manifest_error(inside)


def test_manifest_symlink_leaving_the_dataset_is_a_hard_error(tmp_path):
    outside = tmp_path / "secret.csv"
    outside.write_text(csv_text(marker_frame()))
    root = _dataset(tmp_path, [ROW.format(tid="x", file="trials/link.csv")])
    (root / "trials" / "link.csv").symlink_to(outside)
    assert _manifest_error(root) == (f"{root / 'manifest.csv'}: line 2: file 'trials/link.csv' is outside the dataset "
                                     f"folder {str(root)!r}")


def test_manifest_same_file_twice_is_a_hard_error(tmp_path):
    root = _dataset(tmp_path, [ROW.format(tid="a1", file="trials/a1.csv"), ROW.format(tid="a2", file="trials/a2.csv"),
                               ROW.format(tid="a3", file="trials/./a1.csv")])
    assert _manifest_error(root) == (f"{root / 'manifest.csv'}: line 4: file 'trials/./a1.csv' is listed twice "
                                     f"(first on line 2); one recording is one trial")


def test_manifest_with_distinct_files_inside_loads(tmp_path):
    root = _dataset(tmp_path, [ROW.format(tid="a1", file="trials/a1.csv"), ROW.format(tid="a2", file="./trials/a2.csv")])
    ds = load_dataset(root)
    assert [t.trial_id for t in ds.trials] == ["a1", "a2"] and ds.rejected == ()


def test_fit_refuses_a_manifest_entry_outside_the_dataset(tmp_path):
    outside = tmp_path / "secret.csv"
    outside.write_text(csv_text(marker_frame()))
    root = _dataset(tmp_path, [ROW.format(tid="x", file="../secret.csv")])
    proc = _run("sysid.fit", ["--dataset", str(root), "--out", str(tmp_path / "run")], tmp_path)
    msg = _one_error_line(proc.returncode, proc.stdout, proc.stderr)
    assert msg == (f"{root.resolve() / 'manifest.csv'}: line 2: file '../secret.csv' is outside the dataset folder "
                   f"{str(root.resolve())!r}")
    assert not (tmp_path / "run").exists() and outside.exists()


# ============================================================================ item 11: rows cut short
def _table_lines(n: int = 240) -> list[str]:
    return csv_text(marker_frame(n)).splitlines()


def _one_trial(tmp_path: Path, name: str, data: bytes) -> Path:
    root = tmp_path / "ds"
    (root / "trials").mkdir(parents=True)
    (root / "manifest.csv").write_text(MANIFEST_HEADER + "\n" + ROW.format(tid="t1", file=f"trials/{name}") + "\n")
    (root / "trials" / name).write_bytes(data)
    return root


def _rejection(root: Path) -> tuple[str, str]:
    with pytest.warns(DatasetWarning) as rec:
        ds = load_dataset(root)
    assert ds.trials == () and len(ds.rejected) == 1 and len(rec) == 1
    assert str(rec[0].message) == str(ds.rejected[0])
    return ds.rejected[0].file, ds.rejected[0].reason


@pytest.mark.parametrize("gz", [False, True])
def test_trial_truncated_mid_row_is_rejected_naming_the_line(tmp_path, gz):
    ls = _table_lines()
    last = ls[-1].split(",")
    text = "\n".join(ls[:-1] + [",".join(last[:3]) + "," + last[3][:3]])        # cut inside the 4th field, no newline
    name = "t1.csv.gz" if gz else "t1.csv"
    data = gzip.compress(text.encode(), mtime=0) if gz else text.encode()
    root = _one_trial(tmp_path, name, data)
    file, reason = _rejection(root)
    assert file == str(root / "trials" / name)
    assert reason == f"line {len(ls)}: the file ends mid-row (truncated: 4 of 7 fields)"
    with pytest.raises(DatasetError) as info:
        load_dataset(root, strict=True)
    assert str(info.value) == f"{root / 'trials' / name}: line {len(ls)}: the file ends mid-row (truncated: 4 of 7 fields)"


def test_gzip_stream_cut_short_is_rejected(tmp_path):
    data = gzip.compress("\n".join(_table_lines()).encode(), mtime=0)
    root = _one_trial(tmp_path, "t1.csv.gz", data[: len(data) // 2])
    _, reason = _rejection(root)
    assert reason.startswith("not a valid gzip file (")


def test_row_with_4_of_7_fields_is_rejected_naming_the_line(tmp_path):
    ls = _table_lines()
    ls[100] = ",".join(ls[100].split(",")[:4])                                  # line 101
    root = _one_trial(tmp_path, "t1.csv", ("\n".join(ls) + "\n").encode())
    file, reason = _rejection(root)
    assert file == str(root / "trials" / "t1.csv")
    assert reason == "line 101: 4 of 7 fields (a row cut short; a missing value is an empty field)"


def test_empty_fields_in_a_complete_row_stay_tracking_loss(tmp_path):
    ls = _table_lines()
    for i in (100, 101):
        cells = ls[i].split(",")
        ls[i] = ",".join(cells[:5] + ["", ""])                                  # arm lost: 7 fields, 2 empty
    cells = ls[102].split(",")
    ls[102] = ",".join(cells[:5] + ["nan", "NaN"])
    root = _one_trial(tmp_path, "t1.csv", ("\n".join(ls) + "\n").encode())
    ds = load_dataset(root)
    assert ds.rejected == () and ds.trials[0].n_interpolated == 3
    assert ds.trials[0].n_frames == 240


def test_fit_with_only_truncated_trials_exits_2(tmp_path):
    ls = _table_lines()
    ls[100] = ",".join(ls[100].split(",")[:4])
    root = _one_trial(tmp_path, "t1.csv", ("\n".join(ls) + "\n").encode())
    proc = _run("sysid.fit", ["--dataset", str(root), "--out", str(tmp_path / "run")], tmp_path)
    msg = _one_error_line(proc.returncode, proc.stdout, proc.stderr)
    assert msg == (f"{root.resolve()}: no usable trials (all 1 rejected by the loader; first: "
                   f"{root.resolve() / 'trials' / 't1.csv'}: skipped: line 101: 4 of 7 fields (a row cut short; "
                   f"a missing value is an empty field))")
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("tool, args, message", [
    ("learned.train", ["--data.dataset", "/nonexistent-dataset", "--trainer.max_epochs", "1"],
     "error: --data.dataset: /nonexistent-dataset has no manifest.csv"),
    ("learned.train_inverse", ["--model.physics", "/nonexistent-physics.yaml"],
     "error: /nonexistent-physics.yaml: cannot read config"),
])
def test_training_tools_missing_file_exit_2_one_error_line(tool, args, message, tmp_path):
    """A missing dataset or physics file: exit 2, an ``error:`` line last, no traceback."""
    r = subprocess.run([sys.executable, "-m", tool, *args], capture_output=True, text=True, cwd=tmp_path,
                       env={**os.environ, "PYTHONWARNINGS": "ignore"}, timeout=300)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith(message)
