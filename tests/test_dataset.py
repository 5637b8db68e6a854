"""The dataset format and its loader (sysid.data): every bad input gets its exact one-line error.

Tables are made here from a known leg angle, so that what the loader returns can be checked
against it; the rig's own round trip is in tests/test_rig.py.
"""

from __future__ import annotations

import gzip
import io
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sysid.data.dataset import DatasetWarning, load_dataset, load_trial
from sysid.data.format import MARKER_COLUMNS, DatasetError, ProfileSpec
from sysid.data.table import read_table
from sysid.data.validation import Limits

FPS = 6000.0
HEADER = "t_s," + ",".join(MARKER_COLUMNS)


def leg_angle(t: np.ndarray) -> np.ndarray:
    """A smooth test motion [rad]: rest at 0.25, then a quadratic swing."""
    return 0.25 + np.where(t > 0.01, 400.0 * (t - 0.01) ** 2, 0.0)


def marker_frame(n: int = 240, fps: float = FPS, rot: float = 0.4, off=(100.0, 50.0)) -> pd.DataFrame:
    t = np.arange(n) / fps
    th = leg_angle(t)
    R = np.array([[math.cos(rot), -math.sin(rot)], [math.sin(rot), math.cos(rot)]])
    pts = {"pivot": np.zeros((n, 2)), "base": np.tile([35.0, 0.0], (n, 1)),
           "arm": 45.0 * np.stack([np.cos(th), np.sin(th)], axis=1)}
    cols = {"t_s": t}
    for name, p in pts.items():
        img = p @ R.T + np.asarray(off)
        cols[f"{name}_x_mm"], cols[f"{name}_y_mm"] = img[:, 0], img[:, 1]
    return pd.DataFrame(cols)


def csv_text(df: pd.DataFrame) -> str:
    return df.to_csv(index=False, float_format="%.7f", na_rep="")


def write(tmp_path: Path, text: str, name: str = "a.csv") -> Path:
    p = tmp_path / name
    if name.endswith(".gz"):
        p.write_bytes(gzip.compress(text.encode(), mtime=0))
    else:
        p.write_text(text)
    return p


def lines(text: str) -> list[str]:
    return text.splitlines()


def with_line(text: str, line: int, new: str) -> str:
    """``text`` with its ``line``-th line (1 = header) replaced."""
    ls = lines(text)
    ls[line - 1] = new
    return "\n".join(ls) + "\n"


def error_of(path: Path, fps: float = FPS, **kw) -> str:
    with pytest.raises(DatasetError) as info:
        load_trial(path, fps, **kw)
    msg = str(info.value)
    assert "\n" not in msg
    return msg


# ============================================================================ good tables
def test_markers_round_trip_within_rounding(tmp_path):
    df = marker_frame()
    tr = load_trial(write(tmp_path, csv_text(df)), FPS, trial_id="x")
    assert tr.source == "markers" and tr.n_frames == len(df) and tr.flags == ()
    np.testing.assert_allclose(tr.frames[list(MARKER_COLUMNS)].to_numpy(), df[list(MARKER_COLUMNS)].to_numpy(), atol=1e-7)
    assert not tr.frames["interpolated"].any()


def test_theta_column_accepted_instead_of_markers(tmp_path):
    t = np.arange(200) / FPS
    df = pd.DataFrame({"t_s": t, "theta_rad": leg_angle(t)})
    tr = load_trial(write(tmp_path, csv_text(df)), FPS)
    assert tr.source == "theta"
    np.testing.assert_allclose(tr.frames["theta_rad"], leg_angle(t), atol=1e-7)


def test_extra_columns_ignored_and_header_whitespace_stripped(tmp_path):
    df = marker_frame()
    df.insert(0, "frame", np.arange(len(df)))
    text = csv_text(df).replace("arm_x_mm", " arm_x_mm ", 1)
    tr = load_trial(write(tmp_path, text), FPS)
    assert list(tr.frames.columns) == ["t_s", *MARKER_COLUMNS, "interpolated"]


def test_csv_csv_gz_and_parquet_give_identical_trials(tmp_path):
    pytest.importorskip("pyarrow")
    df = marker_frame()
    df.loc[50:52, ["arm_x_mm", "arm_y_mm"]] = np.nan
    text = csv_text(df)
    a = load_trial(write(tmp_path, text, "a.csv"), FPS, trial_id="t")
    b = load_trial(write(tmp_path, text, "a.csv.gz"), FPS, trial_id="t")
    parsed = pd.read_csv(io.StringIO(text))
    parsed.to_parquet(tmp_path / "a.parquet", index=False)
    c = load_trial(tmp_path / "a.parquet", FPS, trial_id="t")
    pd.testing.assert_frame_equal(a.frames, b.frames, check_exact=True)
    pd.testing.assert_frame_equal(a.frames, c.frames, check_exact=True)
    assert a.flags == b.flags == c.flags


def test_short_gap_interpolated_and_flagged(tmp_path):
    df = marker_frame()
    truth = df.copy()
    df.loc[100:104, ["arm_x_mm", "arm_y_mm"]] = np.nan      # 5 frames while the leg moves
    df.loc[30, "pivot_x_mm"] = np.nan
    tr = load_trial(write(tmp_path, csv_text(df)), FPS)
    flag = tr.frames["interpolated"].to_numpy()
    assert flag.sum() == 6 and flag[100:105].all() and flag[30]
    assert "interpolated 6 frames in 2 gaps" in tr.flags
    np.testing.assert_allclose(tr.frames.loc[100:104, ["arm_x_mm", "arm_y_mm"]], truth.loc[100:104, ["arm_x_mm", "arm_y_mm"]],
                               atol=5e-3)
    assert np.isfinite(tr.frames[list(MARKER_COLUMNS)].to_numpy()).all()


def test_edge_gaps_trimmed_or_held(tmp_path):
    df = marker_frame()
    df.loc[:2, ["arm_x_mm", "arm_y_mm"]] = np.nan
    df.loc[len(df) - 2:, ["base_x_mm"]] = np.nan
    tr = load_trial(write(tmp_path, csv_text(df)), FPS)
    assert tr.n_frames == len(df) - 3
    assert tr.frames["t_s"].iloc[0] == pytest.approx(3 / FPS, abs=1e-7)
    assert "trimmed 3 leading frames (the arm marker not tracked)" in tr.flags
    assert tr.frames["base_x_mm"].iloc[-1] == tr.frames["base_x_mm"].iloc[-3]


# ============================================================================ bad tables: exact messages
def test_empty_file(tmp_path):
    p = write(tmp_path, "")
    assert error_of(p) == f"{p}: empty file"


def test_empty_gz_file(tmp_path):
    p = write(tmp_path, "   \n", "a.csv.gz")
    assert error_of(p) == f"{p}: empty file"


def test_header_only(tmp_path):
    p = write(tmp_path, HEADER + "\n")
    assert error_of(p) == f"{p}: no data rows (only a header)"


def test_missing_column(tmp_path):
    df = marker_frame().drop(columns=["arm_y_mm"])
    p = write(tmp_path, csv_text(df))
    assert error_of(p) == (f"{p}: missing column(s) 'arm_y_mm' (expected the six marker columns "
                           f"{', '.join(MARKER_COLUMNS)}, or theta_rad)")


def test_missing_time_column(tmp_path):
    p = write(tmp_path, csv_text(marker_frame().drop(columns=["t_s"])))
    assert error_of(p) == f"{p}: missing column 't_s' (camera time in seconds)"


def test_unknown_unit(tmp_path):
    p = write(tmp_path, csv_text(marker_frame().rename(columns={"arm_x_mm": "arm_x_px"})))
    assert error_of(p) == f"{p}: column 'arm_x_px': unknown unit 'px' (the format wants arm_x_mm)"


def test_unknown_time_unit(tmp_path):
    p = write(tmp_path, csv_text(marker_frame().rename(columns={"t_s": "t_ms"})))
    assert error_of(p) == f"{p}: column 't_ms': unknown unit 'ms' (the format wants t_s)"


def test_bracketed_unit(tmp_path):
    p = write(tmp_path, csv_text(marker_frame().rename(columns={"base_y_mm": "base_y [m]"})))
    assert error_of(p) == f"{p}: column 'base_y [m]': unknown unit 'm' (the format wants base_y_mm)"


def test_units_row(tmp_path):
    text = csv_text(marker_frame())
    ls = lines(text)
    text = "\n".join([ls[0], ",".join(["s"] + ["mm"] * 6)] + ls[1:]) + "\n"
    p = write(tmp_path, text)
    assert error_of(p) == (f"{p}: line 2: looks like a units row ('s'); units belong in the column names "
                           f"(t_s, arm_x_mm)")


def test_duplicated_column(tmp_path):
    text = csv_text(marker_frame())
    text = text.replace("pivot_y_mm", "pivot_x_mm", 1)
    p = write(tmp_path, text)
    assert error_of(p) == f"{p}: column 'pivot_x_mm' appears twice (positions 2 and 3)"


def test_non_numeric_cell(tmp_path):
    text = csv_text(marker_frame())
    ls = lines(text)
    cells = ls[9].split(",")
    cells[5] = "12.3.4"
    p = write(tmp_path, with_line(text, 10, ",".join(cells)))
    assert error_of(p) == f"{p}: line 10, column arm_x_mm: not a number: '12.3.4'"


def test_non_finite_value(tmp_path):
    text = csv_text(marker_frame())
    cells = lines(text)[19].split(",")
    cells[2] = "inf"
    p = write(tmp_path, with_line(text, 20, ",".join(cells)))
    assert error_of(p) == f"{p}: line 20, column pivot_y_mm: value is not finite (inf)"


def test_missing_time_cell(tmp_path):
    text = csv_text(marker_frame())
    cells = lines(text)[5].split(",")
    cells[0] = ""
    p = write(tmp_path, with_line(text, 6, ",".join(cells)))
    assert error_of(p) == f"{p}: line 6, column t_s: t_s is missing"


def test_duplicated_time(tmp_path):
    df = marker_frame()
    df.loc[40, "t_s"] = df.loc[39, "t_s"]
    p = write(tmp_path, csv_text(df))
    t = float("%.7f" % df.loc[39, "t_s"])
    assert error_of(p) == f"{p}: line 42, column t_s: duplicated time t_s = {t!r} (same as line 41)"


def test_non_monotonic_time(tmp_path):
    df = marker_frame()
    df.loc[40, "t_s"], df.loc[41, "t_s"] = df.loc[41, "t_s"], df.loc[40, "t_s"]
    p = write(tmp_path, csv_text(df))
    a, b = float("%.7f" % df.loc[41, "t_s"]), float("%.7f" % df.loc[40, "t_s"])
    assert error_of(p) == f"{p}: line 43, column t_s: time is not increasing (t_s = {a!r} after {b!r})"


def test_wrong_fps(tmp_path):
    p = write(tmp_path, csv_text(marker_frame(fps=5000.0)))
    assert error_of(p) == f"{p}: column t_s: time step 0.0002 s means 5000 fps, but the manifest says fps = 6000"


def test_dropped_frame_rows(tmp_path):
    df = marker_frame().drop(index=[77, 78]).reset_index(drop=True)
    p = write(tmp_path, csv_text(df))
    assert error_of(p) == f"{p}: line 79, column t_s: time step 0.0005 s is not one frame (1/6000 s = 0.000166667 s)"


def test_too_many_missing_frames(tmp_path):
    df = marker_frame(n=300)
    rng = np.random.default_rng(1)
    idx = rng.choice(np.arange(10, 290), size=40, replace=False)
    df.loc[idx, "base_x_mm"] = np.nan
    p = write(tmp_path, csv_text(df))
    assert error_of(p) == f"{p}: too many missing frames: the base marker is missing in 40 of 300 frames (13.3 %, limit 10 %)"


def test_long_gap(tmp_path):
    df = marker_frame(n=300)
    df.loc[100:119, ["arm_x_mm"]] = np.nan
    p = write(tmp_path, csv_text(df))
    assert error_of(p) == f"{p}: gap of 20 frames (3.33 ms) in the arm marker at lines 102-121 (limit 12 frames)"


def test_marker_jump_is_a_tracking_swap(tmp_path):
    df = marker_frame()
    df.loc[150:, ["arm_x_mm", "base_x_mm"]] = df.loc[150:, ["base_x_mm", "arm_x_mm"]].to_numpy()
    df.loc[150:, ["arm_y_mm", "base_y_mm"]] = df.loc[150:, ["base_y_mm", "arm_y_mm"]].to_numpy()
    p = write(tmp_path, csv_text(df))
    msg = error_of(p)
    assert msg.startswith(f"{p}: line 152: the base marker jumps ")
    assert msg.endswith(" mm in one frame (limit 5 mm per frame; a tracking swap?)")


def test_jump_across_a_gap_is_per_frame(tmp_path):
    df = marker_frame()
    df.loc[60:63, ["pivot_x_mm", "pivot_y_mm"]] = np.nan
    df.loc[64:, "pivot_x_mm"] += 30.0                                 # 30 mm over 5 frames
    p = write(tmp_path, csv_text(df))
    assert error_of(p) == (f"{p}: line 66: the pivot marker jumps 30 mm per frame over 5 frames "
                           f"(limit 5 mm per frame; a tracking swap?)")


def test_theta_jump(tmp_path):
    t = np.arange(200) / FPS
    th = leg_angle(t)
    th[120:] += 2.0
    p = write(tmp_path, csv_text(pd.DataFrame({"t_s": t, "theta_rad": th})))
    assert error_of(p) == f"{p}: line 122: theta_rad jumps 2.001 rad in one frame (limit 0.5 rad per frame; a tracking swap?)"


def test_too_few_frames(tmp_path):
    p = write(tmp_path, csv_text(marker_frame(n=30)))
    assert error_of(p) == f"{p}: only 30 usable frames (at least 60 needed)"


def test_bad_gzip(tmp_path):
    p = tmp_path / "a.csv.gz"
    p.write_bytes(b"not gzip at all")
    assert error_of(p).startswith(f"{p}: not a valid gzip file (")


def test_unknown_table_suffix(tmp_path):
    p = write(tmp_path, "x", "a.xlsx")
    assert error_of(p) == f"{p}: unknown table format '.xlsx' (expected .csv, .csv.gz, .parquet)"


def test_file_not_found(tmp_path):
    assert error_of(tmp_path / "nope.csv") == f"{tmp_path / 'nope.csv'}: file not found"


def test_malformed_csv(tmp_path):
    text = csv_text(marker_frame())
    text = with_line(text, 7, lines(text)[6] + ",1,2,3")
    p = write(tmp_path, text)
    assert error_of(p).startswith(f"{p}: malformed CSV (")


def test_parquet_error_names_rows(tmp_path):
    pytest.importorskip("pyarrow")
    df = marker_frame()
    df.loc[40, "t_s"] = df.loc[39, "t_s"]
    df.to_parquet(tmp_path / "a.parquet", index=False)
    p = tmp_path / "a.parquet"
    t = float(df.loc[39, "t_s"])
    assert error_of(p) == f"{p}: row 41, column t_s: duplicated time t_s = {t!r} (same as row 40)"


def test_not_a_parquet_file(tmp_path):
    pytest.importorskip("pyarrow")
    p = write(tmp_path, "t_s\n1\n", "a.parquet")
    assert error_of(p).startswith(f"{p}: not a readable Parquet file (")


# ============================================================================ fuzz
_ALPHABET = st.sampled_from(list("0123456789.,-+eE\n\r\" ;naNIfy_tsmx\x00é"))
_CELLS = st.one_of(st.text(_ALPHABET, max_size=60), st.sampled_from(["t_s", "nan", "inf", "-1e400", '"1,2"', ",,,,,,"]))
_HEADER_CHOICES = st.sampled_from([HEADER, "t_s,theta_rad", "t_ms,theta_rad", HEADER + ",t_s", ""])


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(header=_HEADER_CHOICES, body=st.lists(_CELLS, max_size=30), gz=st.booleans())
def test_fuzz_csv_reader_raises_only_dataset_error(tmp_path, header, body, gz):
    text = header + "\n" + "\n".join(body)
    p = write(tmp_path, text, "f.csv.gz" if gz else "f.csv")
    try:
        load_trial(p, FPS, limits=Limits(min_frames=1))
    except DatasetError as exc:
        assert "\n" not in str(exc) and str(exc).startswith(str(p))


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=400), gz=st.booleans())
def test_fuzz_bytes_raise_only_dataset_error(tmp_path, data, gz):
    p = tmp_path / ("b.csv.gz" if gz else "b.csv")
    p.write_bytes(gzip.compress(data, mtime=0) if gz and len(data) % 2 else data)
    try:
        read_table(p)
    except DatasetError:
        pass


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(values=st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.just("")), min_size=7 * 3,
                       max_size=7 * 80))
def test_fuzz_numeric_cells(tmp_path, values):
    rows = [values[i:i + 7] for i in range(0, len(values) - 6, 7)]
    text = HEADER + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n"
    p = write(tmp_path, text)
    try:
        load_trial(p, FPS, limits=Limits(min_frames=1))
    except DatasetError:
        pass


# ============================================================================ datasets
MANIFEST_HEADER = "trial_id,profile_id,file,fps,profile_kind,f0_N,t_d_s,n,knot_dt_s,knots_N,notes"


def make_dataset(tmp_path: Path, rows: list[str], tables: dict[str, str]) -> Path:
    root = tmp_path / "ds"
    (root / "trials").mkdir(parents=True)
    (root / "manifest.csv").write_text(MANIFEST_HEADER + "\n" + "\n".join(rows) + "\n")
    for name, text in tables.items():
        write(root / "trials", text, name)
    return root


def test_dataset_loads_and_skips_bad_trials_with_warnings(tmp_path):
    good = csv_text(marker_frame())
    bad = csv_text(marker_frame().drop(columns=["arm_x_mm"]))
    rows = ["a1,A,trials/a1.csv,6000,poly,3,0.1,2,,,synthetic test",
            "a2,A,trials/a2.csv.gz,6000,poly,3,0.1,2,,,",
            "a3,A,trials/a3.csv,6000,poly,3,0.1,2,,,",
            "b1,B,trials/b1.csv,6000,knots,,,,0.005,3;3;-3,",
            "c1,C,trials/c1.csv,6000,ramp,,,,,,",
            "d1,D,trials/missing.csv,6000,poly,3,0.1,2,,,",
            "a4,A,trials/a4.csv,6000,poly,3,0.2,2,,,",
            "a1,A,trials/a5.csv,6000,poly,3,0.1,2,,,"]
    root = make_dataset(tmp_path, rows, {"a1.csv": good, "a2.csv.gz": good, "a3.csv": bad, "b1.csv": good,
                                         "a4.csv": good, "a5.csv": good})
    with pytest.warns(DatasetWarning) as rec:
        ds = load_dataset(root)
    assert [t.trial_id for t in ds.trials] == ["a1", "a2", "b1"]
    assert ds.synthetic
    assert ds.by_profile("A")[1].profile == ProfileSpec("poly", 3.0, 0.1, 2.0)
    assert ds.trial("b1").profile.knots_N == (3.0, 3.0, -3.0)
    assert ds.profile_ids == ("A", "B", "C", "D")
    reasons = {r.trial_id: (r.file, r.reason) for r in ds.rejected}
    man = root / "manifest.csv"
    assert reasons["a3"][1].startswith("missing column(s) 'arm_x_mm'")
    assert reasons["a3"][0] == str(root / "trials/a3.csv")
    assert reasons["c1"][1] == f"{man}: line 6: unknown profile_kind 'ramp' (expected poly or knots)"
    assert reasons["d1"][1] == "file not found"
    assert reasons["a4"][1] == f"{man}: line 8: profile 'A' has a different command than on line 2"
    assert any(r.reason == f"{man}: line 9: duplicated trial_id 'a1' (first on line 2)" for r in ds.rejected)
    assert len(rec) == len(ds.rejected) == 5                    # never silently
    assert all(str(w.message).startswith(f"{w.message}"[:5]) and "skipped: " in str(w.message) for w in rec)
    summary = ds.summary()
    assert list(summary["trial_id"]) == ["a1", "a2", "b1"] and (summary["n_frames"] == 240).all()


def test_dataset_strict_raises_first_problem(tmp_path):
    root = make_dataset(tmp_path, ["a1,A,trials/a1.csv,6000,poly,3,0.1,-2,,,"], {"a1.csv": csv_text(marker_frame())})
    with pytest.raises(DatasetError, match=r"line 2: n must be > 0, got -2$"):
        load_dataset(root, strict=True)


@pytest.mark.parametrize("row, reason", [
    ("a,A,trials/a.csv,fast,poly,3,0.1,2,,,", "line 2: fps is not a number ('fast')"),
    ("a,A,trials/a.csv,6000,poly,3,,2,,,", "line 2: t_d_s is empty"),
    ("a,A,trials/a.csv,6000,knots,,,,0.005,3;x;1,", "line 2: knots_N value 2 is not a number ('x')"),
    ("a,A,trials/a.csv,6000,knots,,,,0.005,,", "line 2: knots_N is empty (knot forces in N joined by ';')"),
    ("a,A,trials/a.csv,6000,knots,,,,0,3,", "line 2: knot_dt_s must be > 0, got 0"),
    (",A,trials/a.csv,6000,poly,3,0.1,2,,,", "line 2: trial_id is empty"),
])
def test_manifest_row_errors(tmp_path, row, reason):
    root = make_dataset(tmp_path, [row], {"a.csv": csv_text(marker_frame())})
    with pytest.warns(DatasetWarning):
        ds = load_dataset(root)
    assert ds.trials == () and ds.rejected[0].reason == f"{root / 'manifest.csv'}: {reason}"


def test_manifest_problems_raise(tmp_path):
    with pytest.raises(DatasetError, match=r"not a dataset folder"):
        load_dataset(tmp_path / "none")
    (tmp_path / "e").mkdir()
    with pytest.raises(DatasetError, match=r"manifest.csv: not found"):
        load_dataset(tmp_path / "e")
    (tmp_path / "e" / "manifest.csv").write_text("trial_id,profile_id,file,fps\na,A,a.csv,6000\n")
    with pytest.raises(DatasetError) as info:
        load_dataset(tmp_path / "e")
    assert str(info.value) == (f"{tmp_path / 'e' / 'manifest.csv'}: missing column(s) 'profile_kind', 'f0_N', 't_d_s', "
                               f"'n', 'knot_dt_s', 'knots_N' (expected trial_id, profile_id, file, fps, profile_kind, "
                               f"f0_N, t_d_s, n, knot_dt_s, knots_N[, notes])")
    (tmp_path / "e" / "manifest.csv").write_text(MANIFEST_HEADER + "\n")
    with pytest.raises(DatasetError, match=r"manifest.csv: no trials listed$"):
        load_dataset(tmp_path / "e")


def test_profile_spec_to_profile():
    import torch

    poly = ProfileSpec("poly", 3.0, 0.1, 2.0).to_profile()
    assert float(poly.value(torch.tensor([0.05]))) == pytest.approx(3.0 * (1 - 0.25))
    kn = ProfileSpec("knots", knot_dt_s=0.005, knots_N=(3.0, -3.0)).to_profile()
    assert float(kn.value(torch.tensor([0.0025]))) == pytest.approx(0.0)
    with pytest.raises(DatasetError, match="unknown profile kind 'ramp'"):
        ProfileSpec("ramp")
