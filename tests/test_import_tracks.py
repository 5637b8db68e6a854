"""python -m sysid.import_tracks: the four trackers' files, written from bundled trials, import like the natives.

Each test writes the tracker files of a few bundled virtual-rig trials (synthetic) the way that
tracker lays them out (DeepLabCut: three header rows, pixels, y down, likelihood; DLTdv8: xypts,
pixels, y up, NaN; Tracker: `#multi:` export, metres, tabs, a time column; CSV: semicolons and
decimal commas), imports them, and checks that the imported dataset holds the same leg angle as the
native files (to round-off of the written decimals), preprocesses to the same launch, and fits to
the same estimates (within 0.1 %). Bad input gets one error line naming the file (exit 2), and
nothing is written.
"""

from __future__ import annotations

import gzip
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sysid._cli import run_cli
from sysid.data.dataset import load_dataset
from sysid.import_tracks import main as import_main

ROOT = Path(__file__).resolve().parents[1]
V1 = ROOT / "datasets" / "virtual-rig-v1"
MARKERS = ("pivot", "base", "arm")
MM_PER_PX = 0.125


def _fit_options():
    from sysid.identify.runner import FitOptions

    return FitOptions(fit=FIT_NAMES, n_starts=1)
TRIALS = ("p03_t1", "p03_t2", "k07_t1", "k07_t2")


def _native(tid: str) -> pd.DataFrame:
    return pd.read_csv(V1 / "trials" / f"{tid}.csv.gz")


def _source(tmp: Path, files: dict[str, str], writer) -> Path:
    """A --src folder: the bundled manifest's rows of TRIALS with `file` naming the tracker files."""
    src = tmp / "src"
    (src / "tracks").mkdir(parents=True)
    man = pd.read_csv(V1 / "manifest.csv", dtype=str, keep_default_na=False)
    man = man[man.trial_id.isin(TRIALS)].copy()
    for tid in man.trial_id:
        name = f"tracks/{tid}{files['suffix']}"
        (src / name).write_text(writer(_native(tid)), encoding="utf-8")
        man.loc[man.trial_id == tid, "file"] = name
    man.to_csv(src / "manifest.csv", index=False)
    return src


def write_dlc(df: pd.DataFrame, low: tuple[int, ...] = ()) -> str:
    parts = ["pivot", "base", "arm"]
    scorer = "DLC_resnet50_catapultDec17shuffle1_100000"
    lines = ["scorer," + ",".join([scorer] * 9), "bodyparts," + ",".join(p for p in parts for _ in range(3)),
             "coords," + ",".join(["x", "y", "likelihood"] * 3)]
    for i in range(len(df)):
        cells = [str(i)]
        for p in parts:
            x, y = df[f"{p}_x_mm"][i] / MM_PER_PX, 2000.0 - df[f"{p}_y_mm"][i] / MM_PER_PX  # y down, origin at top
            lik = 0.05 if (i in low and p == "arm") else 0.998
            cells += ["" if np.isnan(x) else f"{x:.6f}", "" if np.isnan(y) else f"{y:.6f}", f"{lik:.3f}"]
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


def write_dltdv(df: pd.DataFrame) -> str:
    lines = [",".join(f"pt{k}_cam1_{c}" for k in (1, 2, 3) for c in "XY")]
    for i in range(len(df)):
        lines.append(",".join("NaN" if np.isnan(v) else f"{v:.6f}" for p in MARKERS
                              for v in (df[f"{p}_x_mm"][i] / MM_PER_PX, df[f"{p}_y_mm"][i] / MM_PER_PX)))
    return "\n".join(lines) + "\n"


def write_tracker(df: pd.DataFrame) -> str:
    lines = ["#multi:", "\t" + "\t\t".join(["pivot", "base", "arm"]) + "\t", "t\t" + "\t".join(["x", "y"] * 3)]
    for i in range(len(df)):
        vals = [f"{df['t_s'][i]:.9E}"] + ["" if np.isnan(v) else f"{v / 1000.0:.9E}" for p in MARKERS
                                          for v in (df[f"{p}_x_mm"][i], df[f"{p}_y_mm"][i])]
        lines.append("\t".join(vals))
    return "\n".join(lines) + "\n"


def write_csv_decimal_comma(df: pd.DataFrame) -> str:
    lines = ["time;" + ";".join(f"{p} {c}" for p in ("knee", "femur", "leg") for c in "xy")]
    for i in range(len(df)):
        vals = [f"{df['t_s'][i]:.8f}"] + ["" if np.isnan(v) else f"{v:.6f}" for p in MARKERS
                                          for v in (df[f"{p}_x_mm"][i], df[f"{p}_y_mm"][i])]
        lines.append(";".join(v.replace(".", ",") for v in vals))
    return "\n".join(lines) + "\n"


FORMATS = {
    "dlc": (write_dlc, ".csv", ["--mm-per-px", str(MM_PER_PX)]),
    "dltdv": (write_dltdv, "_xypts.csv", ["--mm-per-px", str(MM_PER_PX)]),
    "tracker": (write_tracker, ".txt", ["--unit", "m"]),
    "csv": (write_csv_decimal_comma, ".csv", ["--markers", "pivot=knee,base=femur,arm=leg"]),
}


def _import(argv, capsys) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as info:
        run_cli(import_main, argv)
    out = capsys.readouterr()
    return info.value.code, out.out, out.err


def _error(code, err) -> str:
    assert code == 2 and "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


def _theta(f: pd.DataFrame) -> np.ndarray:
    """The signed angle at the pivot from the base to the arm marker (counter-clockwise), unwrapped."""
    b = (f["base_x_mm"] - f["pivot_x_mm"]) + 1j * (f["base_y_mm"] - f["pivot_y_mm"])
    a = (f["arm_x_mm"] - f["pivot_x_mm"]) + 1j * (f["arm_y_mm"] - f["pivot_y_mm"])
    return np.unwrap(np.angle(a.to_numpy() / b.to_numpy()))


@pytest.fixture(scope="module")
def native_subset(tmp_path_factory):
    """The native files of TRIALS as their own dataset (the reference of every comparison)."""
    d = tmp_path_factory.mktemp("native") / "ds"
    (d / "trials").mkdir(parents=True)
    man = pd.read_csv(V1 / "manifest.csv", dtype=str, keep_default_na=False)
    man = man[man.trial_id.isin(TRIALS)]
    man.to_csv(d / "manifest.csv", index=False)
    for tid in TRIALS:
        shutil.copy(V1 / "trials" / f"{tid}.csv.gz", d / "trials" / f"{tid}.csv.gz")
    return d


@pytest.mark.parametrize("fmt", sorted(FORMATS))
def test_each_format_imports_to_the_native_angles(fmt, tmp_path, capsys, native_subset):
    writer, suffix, flags = FORMATS[fmt]
    src = _source(tmp_path, {"suffix": suffix}, writer)
    out = tmp_path / "imported"
    code, stdout, err = _import(["--format", fmt, "--src", str(src), "--out", str(out), *flags], capsys)
    assert code == 0, err
    assert f"imported {len(TRIALS)} trials ({len(TRIALS)} usable)" in stdout
    a, b = load_dataset(native_subset), load_dataset(out)
    assert [t.trial_id for t in a.trials] == [t.trial_id for t in b.trials]
    for ta, tb in zip(a.trials, b.trials):
        fa, fb = ta.frames, tb.frames
        np.testing.assert_array_equal(fb["t_s"], fa["t_s"])  # both written to 7 decimals
        # written to 1e-6 mm (or 1e-9 m): the leg angle agrees to ~1e-7 rad on tracked frames; on frames
        # the loader fills in (PCHIP in time) the native times' 7-decimal rounding moves it by ~1e-6 rad
        tracked = ~fa["interpolated"].to_numpy()
        np.testing.assert_allclose(_theta(fb)[tracked], _theta(fa)[tracked], atol=2e-6)
        np.testing.assert_allclose(_theta(fb), _theta(fa), atol=1e-5)
        assert ta.profile_id == tb.profile_id and ta.profile == tb.profile
    readme = (out / "README.md").read_text()
    assert readme.startswith("# Dataset imported from tracker files") and "tracks/p03_t1" in readme


def test_dlc_low_likelihood_frames_become_missing(tmp_path, capsys):
    src = _source(tmp_path, {"suffix": ".csv"}, lambda df: write_dlc(df, low=(100, 101, 102)))
    out = tmp_path / "imported"
    code, _, err = _import(["--format", "dlc", "--src", str(src), "--out", str(out), "--mm-per-px", str(MM_PER_PX)],
                           capsys)
    assert code == 0, err
    t = pd.read_csv(out / "trials" / "p03_t1.csv.gz")
    assert t.loc[100:102, ["arm_x_mm", "arm_y_mm"]].isna().all().all()
    assert not t.loc[99, ["arm_x_mm", "pivot_x_mm"]].isna().any() and not t.loc[100, ["pivot_x_mm"]].isna().any()
    # with the threshold lowered below 0.05 they are kept
    code, _, err = _import(["--format", "dlc", "--src", str(src), "--out", str(out), "--mm-per-px", str(MM_PER_PX),
                            "--min-likelihood", "0.01", "--force"], capsys)
    assert code == 0, err
    assert not pd.read_csv(out / "trials" / "p03_t1.csv.gz").loc[100:102, "arm_x_mm"].isna().any()


#: the default fit with one start (fewer parameters leave some unidentified on four trials, and an
#: unidentified estimate moves with the last digits of its input)
FIT_NAMES = ("actuator.mass", "actuator.damping", "friction.coulomb", "friction.static")


@pytest.fixture(scope="module")
def native_fit(native_subset):
    from sysid.identify.runner import fit_dataset
    from sysid.model.params import load_params

    return fit_dataset(native_subset, load_params(), _fit_options()).report["estimates"]


@pytest.mark.slow
@pytest.mark.parametrize("fmt", sorted(FORMATS))
def test_imported_dataset_fits_to_the_native_estimates(fmt, tmp_path, capsys, native_fit):
    from sysid.identify.runner import fit_dataset
    from sysid.model.params import load_params

    writer, suffix, flags = FORMATS[fmt]
    src = _source(tmp_path, {"suffix": suffix}, writer)
    out = tmp_path / "imported"
    code, _, err = _import(["--format", fmt, "--src", str(src), "--out", str(out), *flags], capsys)
    assert code == 0, err
    eb = fit_dataset(out, load_params(), _fit_options()).report["estimates"]
    assert native_fit.keys() == eb.keys() and native_fit
    for k in native_fit:
        assert eb[k]["value"] == pytest.approx(native_fit[k]["value"], rel=1e-3), k


def test_mirrored_import_is_not_silent(tmp_path, capsys):
    """DeepLabCut files read as y up (the wrong convention) run the leg backwards: the loader names it."""
    writer, suffix, flags = FORMATS["dlc"]
    src = _source(tmp_path, {"suffix": suffix}, writer)
    out = tmp_path / "imported"
    code, stdout, err = _import(["--format", "dlc", "--src", str(src), "--out", str(out), *flags, "--y-up"], capsys)
    assert code == 0, err
    warned = [ln for ln in err.splitlines() if "the leg angle decreases over the stroke" in ln]
    assert len(warned) == len(TRIALS) and all("try --y-down" in ln for ln in warned), err
    assert len(err.strip().splitlines()) == len(TRIALS)  # one line per trial: the loader's skip is not repeated
    assert "(0 usable)" in stdout
    # read the right way round: no such warning
    code, stdout, err = _import(["--format", "dlc", "--src", str(src), "--out", str(out), *flags, "--force"], capsys)
    assert code == 0 and "decreases over the stroke" not in err


@pytest.mark.parametrize("fmt, flags, message", [
    ("dlc", [], "dlc files are in pixels: give --mm-per-px"),
    ("dltdv", ["--unit", "mm"], "dltdv files are in pixels: give --mm-per-px, not --unit"),
    ("tracker", [], "Tracker exports carry no length unit: give --unit"),
    ("csv", [], "no columns pivot_x and pivot_y"),
    ("dlc", ["--mm-per-px", "0.1", "--markers", "pivot=knee"], "no body part 'knee' (the file has: arm, base, pivot)"),
    ("dlc", ["--mm-per-px", "0.1", "--markers", "elbow=x"], "--markers: unknown marker 'elbow'"),
    ("dlc", ["--mm-per-px", "-1"], "--mm-per-px must be in (0, 1000]"),
    ("dlc", ["--mm-per-px", "0.1", "--min-likelihood", "2"], "--min-likelihood must be in [0, 1]"),
])
def test_bad_options_one_error_line_nothing_written(fmt, flags, message, tmp_path, capsys):
    writer = {"csv": write_csv_decimal_comma}.get(fmt, FORMATS[fmt][0])
    src = _source(tmp_path, {"suffix": FORMATS[fmt][1]}, writer)
    out = tmp_path / "imported"
    code, _, err = _import(["--format", fmt, "--src", str(src), "--out", str(out), *flags], capsys)
    assert message in _error(code, err)
    assert not out.exists() and [p.name for p in tmp_path.iterdir()] == ["src"]


def test_truncated_tracker_file_names_its_line(tmp_path, capsys):
    src = _source(tmp_path, {"suffix": ".txt"}, write_tracker)
    f = src / "tracks" / "k07_t1.txt"
    text = f.read_text().splitlines()
    f.write_text("\n".join(text[:500] + [text[500].split("\t")[0]]) + "\n")
    code, _, err = _import(["--format", "tracker", "--src", str(src), "--out", str(tmp_path / "o"), "--unit", "m"],
                           capsys)
    msg = _error(code, err)
    assert "k07_t1.txt: line 501: 1 fields, the header has 7" in msg
    assert not (tmp_path / "o").exists()


def test_single_track_export_is_explained(tmp_path, capsys):
    src = _source(tmp_path, {"suffix": ".txt"}, lambda df: "mass A\nt\tx\ty\n0\t1\t2\n")
    code, _, err = _import(["--format", "tracker", "--src", str(src), "--out", str(tmp_path / "o"), "--unit", "m"],
                           capsys)
    assert "holds one track ('mass A')" in _error(code, err)


def test_existing_out_is_never_replaced_unless_ours(tmp_path, capsys):
    writer, suffix, flags = FORMATS["dltdv"]
    src = _source(tmp_path, {"suffix": suffix}, writer)
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    (theirs / "keep.txt").write_text("mine")
    code, _, err = _import(["--format", "dltdv", "--src", str(src), "--out", str(theirs), *flags, "--force"], capsys)
    assert "exists and was not written by" in _error(code, err)
    assert (theirs / "keep.txt").read_text() == "mine"
    ours = tmp_path / "ours"
    assert _import(["--format", "dltdv", "--src", str(src), "--out", str(ours), *flags], capsys)[0] == 0
    code, _, err = _import(["--format", "dltdv", "--src", str(src), "--out", str(ours), *flags], capsys)
    assert "add --force" in _error(code, err)
    assert _import(["--format", "dltdv", "--src", str(src), "--out", str(ours), *flags, "--force"], capsys)[0] == 0


def test_manifest_file_outside_src_is_refused(tmp_path, capsys):
    writer, suffix, flags = FORMATS["dltdv"]
    src = _source(tmp_path, {"suffix": suffix}, writer)
    man = (src / "manifest.csv").read_text().replace("tracks/p03_t1_xypts.csv", "../p03_t1_xypts.csv")
    (src / "manifest.csv").write_text(man)
    code, _, err = _import(["--format", "dltdv", "--src", str(src), "--out", str(tmp_path / "o"), *flags], capsys)
    assert "leaves the --src folder" in _error(code, err) and "line 2" in err


def test_gzip_of_written_tables_is_deterministic(tmp_path, capsys):
    writer, suffix, flags = FORMATS["tracker"]
    src = _source(tmp_path, {"suffix": suffix}, writer)
    for name in ("a", "b"):
        assert _import(["--format", "tracker", "--src", str(src), "--out", str(tmp_path / name), *flags], capsys)[0] == 0
    for tid in TRIALS:
        assert (tmp_path / "a" / "trials" / f"{tid}.csv.gz").read_bytes() == \
            (tmp_path / "b" / "trials" / f"{tid}.csv.gz").read_bytes()
    assert gzip.decompress((tmp_path / "a" / "trials" / "p03_t1.csv.gz").read_bytes()).startswith(b"t_s,pivot_x_mm")
