"""Tests of ``python -m learned.export``: calibration, safety, exactness, round trip, determinism, CLI errors."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from learned.deploy import calibration as lc
from learned.deploy import export as ex
from learned.deploy import sources as ls
from learned.deploy import table_format as tf
from learned.export import main as export_main
from sysid import InputError, RotorModel, SimpleModel
from sysid._cli import run_cli
from sysid.control.targets import grid_targets
from sysid.model.profiles import Knots
from sysid.solver.simulator import simulate

GRID_W = np.array([85.0, 95.0])
GRID_T = np.array([0.08, 0.15])


@pytest.fixture(scope="module")
def solved(params):
    """Shooting solution of the 2 x 2 grid: (targets (4, 2), knots (4, 41), converged (4,))."""
    fn = ls.shooting_source(RotorModel(), params, knot_dt=0.005, n_knots=41, progress=False)
    targets = grid_targets(GRID_W, GRID_T)
    knots, conv, _ = fn(targets)
    assert conv.all()
    return targets, knots, conv


def _fixed_source(knots, reach=None, reasons=None):
    def fn(targets):
        r = np.ones(targets.shape[0], dtype=bool) if reach is None else np.asarray(reach)
        return np.array(knots, dtype=float), r, {"reasons": reasons}
    return fn


def _export(*args, out_dir=None, **kw) -> dict:
    """``export_table(...)``, written to ``out_dir`` when given; the ``profiles.json`` content."""
    res = ex.export_table(*args, **kw)
    if out_dir is not None:
        res.write(out_dir)
    return res.doc


def _files(d: Path) -> dict[str, bytes]:
    return {n: (d / n).read_bytes() for n in ex.OUTPUT_FILES}


# ----------------------------------------------------------------------------- the target grid
def test_grid_targets_row_orders():
    from sysid.control.targets import TargetGrid

    g = TargetGrid(80.0, 90.0, 3, 0.1, 0.2, 2)
    assert g.omega.tolist() == [80.0, 85.0, 90.0] and g.t.tolist() == [0.1, 0.2]
    rows = g.targets()                                    # launch rate major: row i * NT + j
    assert rows.shape == (6, 2) and rows[1].tolist() == [80.0, 0.2] and rows[2].tolist() == [85.0, 0.1]
    by_t = g.targets(fastest="omega").reshape(2, 3, 2)    # omega fastest: (NT, NW, 2)
    assert by_t[1, 2].tolist() == [90.0, 0.2] and np.array_equal(np.sort(by_t.reshape(-1, 2), 0), np.sort(rows, 0))
    assert TargetGrid(80.0, 80.0, 1, 0.1, 0.1, 1).targets().tolist() == [[80.0, 0.1]]
    r = TargetGrid(80.123456789, 90.0, 2, 0.0612345678, 0.19, 2).rounded()
    assert r.omega_lo == float("80.1235") and r.args() == ["80.1235", "90", "2", "0.0612346", "0.19", "2"]
    assert TargetGrid.from_dict(g.to_dict()) == g


# ----------------------------------------------------------------------------- calibration
def test_calibration_default_driver(params):
    cal = lc.calibrate(params)
    assert cal.pwm_top == 255 == tf.pwm_top_for(62500)
    assert cal.newtons_per_count == pytest.approx(2.5 * 7.4 / (4.5 * 255), rel=1e-15)
    assert cal.count_max == 186 == math.floor(3.0 / cal.newtons_per_count)
    assert cal.count_max * cal.newtons_per_count <= cal.f_max
    assert cal.c_emf == pytest.approx(2.5 ** 2 / 4.5)
    assert cal.c_emf <= cal.damping


def test_calibration_overrides(params):
    cal = lc.calibrate(params, pwm_hz=50_000, supply_v=12.0)
    assert cal.pwm_top == 319
    assert cal.newtons_per_count == pytest.approx(2.5 * 12.0 / (4.5 * 319))
    assert cal.count_max == math.floor(3.0 / cal.newtons_per_count) <= cal.pwm_top
    # a low supply: full scale below f_max, so count_max is TOP
    low = lc.calibrate(params, supply_v=3.0)
    assert low.count_max == low.pwm_top == 255
    with pytest.raises(InputError, match="not an integer"):
        lc.calibrate(params, pwm_hz=61_000)


def test_calibration_refuses_back_emf_above_damping(params):
    bad = params.with_overrides({"actuator.damping": 1.0})
    with pytest.raises(InputError, match="back-EMF"):
        lc.calibrate(bad)


def test_quantise_clips_to_count_max_and_command_range(params):
    cal = lc.calibrate(params)
    k = np.array([[5.0, -5.0, 3.0, -3.0, 0.0, 0.5 * cal.newtons_per_count * 1.0001, 1e9]])
    c = lc.quantise(k, cal, -3.0, 3.0)
    assert c.dtype == np.int64
    assert c.tolist() == [[186, -186, 186, -186, 0, 1, 186]]
    assert lc.quantise(k, cal, 0.0, 3.0).min() == 0          # simple model: no negative force
    with pytest.raises(InputError, match="non-finite"):
        lc.quantise(np.array([[np.nan, 0.0]]), cal)


# ----------------------------------------------------------------------------- the export
@pytest.fixture(scope="module")
def exported(solved, params, tmp_path_factory):
    targets, knots, _ = solved
    out = tmp_path_factory.mktemp("exp") / "a"
    doc = _export("shooting", _fixed_source(knots), RotorModel(), params, GRID_W, GRID_T, out_dir=out,
                          progress=False)
    return doc, out


def test_files_and_exact_knots(exported, params):
    doc, out = exported
    assert sorted(p.name for p in out.iterdir()) == sorted(ex.OUTPUT_FILES)
    on_disk = json.loads((out / "profiles.json").read_text())
    assert on_disk == doc
    npc, cmax = doc["newtons_per_count"], doc["count_max"]
    for key in ("format_version", "knot_dt_s", "pwm_hz", "pwm_top", "count_max", "newtons_per_count", "bits",
                "model_hash", "crc16", "source", "grid", "calibration", "profiles", "left_out"):
        assert key in doc
    assert doc["source"] == "shooting" and doc["bits"] == 16 and len(doc["profiles"]) == 4
    for r, pr in enumerate(on_disk["profiles"]):
        assert pr["index"] == r
        assert len(pr["knots_counts"]) == 41
        assert all(isinstance(c, int) and abs(c) <= cmax for c in pr["knots_counts"])
        assert pr["knots_N"] == [c * npc for c in pr["knots_counts"]]           # exactly, after the JSON trip
        assert max(abs(v) for v in pr["knots_N"]) <= params.actuator.f_max
    # profiles.csv: one row per (profile, knot), same values
    lines = (out / "profiles.csv").read_text().splitlines()
    assert lines[0] == ("index,knot,t_s,target_omega_rad_s,target_t_launch_s,count,force_N,"
                        "predicted_omega_rad_s,predicted_t_launch_s")
    assert len(lines) == 1 + 4 * 41
    row = lines[1 + 41 + 7].split(",")
    pr = doc["profiles"][1]
    assert int(row[0]) == 1 and int(row[1]) == 7 and int(row[5]) == pr["knots_counts"][7]
    assert float(row[6]) == pr["knots_N"][7]


def test_predicted_is_the_resimulated_quantised_profile(exported, params):
    doc, _ = exported
    k = torch.tensor([pr["knots_N"] for pr in doc["profiles"]], dtype=torch.float64)
    r = simulate(RotorModel(), params, Knots(k, doc["knot_dt_s"]), throw=False)
    for i, pr in enumerate(doc["profiles"]):
        assert pr["predicted"]["omega_launch_rad_s"] == pytest.approx(float(r.omega_launch[i]), abs=1e-9)
        assert pr["predicted"]["t_launch_s"] == pytest.approx(float(r.t_launch[i]), abs=1e-12)
        assert abs(pr["predicted"]["omega_launch_rad_s"] - pr["target_omega_rad_s"]) <= 1.5
        assert abs(pr["predicted"]["t_launch_s"] - pr["target_t_launch_s"]) <= 3e-3


def test_header_round_trip(exported):
    doc, out = exported
    table = tf.parse_header((out / "profiles.h").read_text())
    assert table.counts.tolist() == [pr["knots_counts"] for pr in doc["profiles"]]
    assert np.allclose(table.target_omega_rad_s, [pr["target_omega_rad_s"] for pr in doc["profiles"]], atol=5e-3)
    assert np.allclose(table.target_t_launch_s, [pr["target_t_launch_s"] for pr in doc["profiles"]], atol=5e-6)
    assert table.model_hash == doc["model_hash"] and tf.table_crc16(table) == doc["crc16"]
    assert table.newtons_per_count == doc["newtons_per_count"] and table.count_max == doc["count_max"]
    assert table.pwm_top == doc["pwm_top"] and table.bits == doc["bits"]


def test_report_contents(exported):
    doc, out = exported
    text = (out / "report.txt").read_text()
    for needle in ("c_emf", "actuator.damping", "32256 B", "2048 B", "worst error", "left out (0)", "fits"):
        assert needle in text
    q = doc["statistics"]["quantisation"]
    assert q["max_abs_counts"] <= 0.5 + 1e-9 + (3.0 - 186 * doc["newtons_per_count"]) / doc["newtons_per_count"]


def test_byte_identical_reexport_cli(tmp_path, capsys):
    argv = ["--shoot-grid", "--grid", "85", "95", "2", "0.08", "0.15", "2", "--no-progress"]
    for name in ("a", "b"):
        with pytest.raises(SystemExit) as e:
            run_cli(export_main, argv + ["--out", str(tmp_path / name)])
        assert e.value.code == 0
    a, b = _files(tmp_path / "a"), _files(tmp_path / "b")
    assert a == b
    # --force replaces the files with the same bytes
    with pytest.raises(SystemExit) as e:
        run_cli(export_main, argv + ["--out", str(tmp_path / "a"), "--force"])
    assert e.value.code == 0
    assert _files(tmp_path / "a") == b


def test_cli_robust_friction_checks_the_table(tmp_path, capsys):
    """--robust-friction 1.2 on a grid away from the slowest strokes: no profile is fragile, the knots are
    those of the plain export, and profiles.json says what was checked."""
    argv = ["--shoot-grid", "--grid", "85", "95", "2", "0.08", "0.15", "2", "--no-progress"]
    docs = []
    for name, extra in (("plain", []), ("robust", ["--robust-friction", "1.2"])):
        with pytest.raises(SystemExit) as e:
            run_cli(export_main, argv + extra + ["--out", str(tmp_path / name)])
        assert e.value.code == 0, capsys.readouterr().err
        docs.append(json.loads((tmp_path / name / "profiles.json").read_text()))
    plain, robust = docs
    assert "robust" not in plain["source_info"]
    assert robust["source_info"]["robust"] == {"friction_scale": 1.2, "n_fragile": 0, "replaced": [], "still_fragile": []}
    assert [p["knots_counts"] for p in robust["profiles"]] == [p["knots_counts"] for p in plain["profiles"]]


def test_model_hash_depends_on_inputs(solved, params, tmp_path):
    _, knots, _ = solved
    src = _fixed_source(knots)
    h0 = _export("shooting", src, RotorModel(), params, GRID_W, GRID_T, out_dir=None, progress=False)
    h1 = _export("shooting", src, RotorModel(), params, GRID_W, GRID_T, out_dir=None, progress=False,
                         supply_v=7.5)
    ck = tmp_path / "c.ckpt"
    ck.write_bytes(b"weights-1")
    h2 = _export("inverse", src, RotorModel(), params, GRID_W, GRID_T, out_dir=None, checkpoint=ck)
    ck.write_bytes(b"weights-2")
    h3 = _export("inverse", src, RotorModel(), params, GRID_W, GRID_T, out_dir=None, checkpoint=ck)
    hashes = [d["model_hash"] for d in (h0, h1, h2, h3)]
    assert len(set(hashes)) == 4 and all(len(h) == 16 for h in hashes)


# ----------------------------------------------------------------------------- safety
def test_source_beyond_limits_is_clipped(solved, params, tmp_path):
    _, knots, _ = solved
    k = knots.copy()
    k[k >= 2.99] = 5.0
    k[k <= -2.99] = -5.0
    assert (np.abs(k) == 5.0).any()
    k = np.vstack([k[:3], np.tile([5.0, -5.0], 21)[:41]])      # last target: a wild +-5 N profile
    doc = _export("shooting", _fixed_source(k), RotorModel(), params, GRID_W, GRID_T, out_dir=tmp_path / "o",
                          progress=False)
    f_max, cmax = params.actuator.f_max, doc["count_max"]
    for pr in doc["profiles"]:
        assert max(abs(c) for c in pr["knots_counts"]) <= cmax <= doc["pwm_top"]
        assert max(abs(v) for v in pr["knots_N"]) <= f_max
    assert doc["statistics"]["quantisation"]["n_clipped_knots"] > 0
    assert doc["statistics"]["quantisation"]["max_excess_N"] == pytest.approx(2.0)
    table = tf.parse_header((tmp_path / "o" / "profiles.h").read_text())
    assert int(np.abs(table.counts).max()) <= cmax


@pytest.mark.parametrize("how", ["counts", "f_max"])
def test_out_of_range_table_is_refused_and_nothing_written(solved, params, tmp_path, monkeypatch, how):
    _, knots, _ = solved
    if how == "counts":   # a broken quantiser: counts beyond count_max
        real = ex.quantise
        monkeypatch.setattr(ex, "quantise", lambda *a, **k: real(*a, **k) + 40)
        match = "count"
    else:                 # a broken calibration: count_max * newtons_per_count > f_max
        real_cal, real_q = ex.calibrate, ex.quantise
        monkeypatch.setattr(ex, "calibrate", lambda *a, **k: dataclasses.replace(real_cal(*a, **k), count_max=255))
        monkeypatch.setattr(ex, "quantise", lambda knots, cal, lo=None, hi=None: real_q(knots, cal))
        match = "f_max"
    out = tmp_path / "o"
    with pytest.raises(InputError, match=match):
        _export("shooting", _fixed_source(knots * 2), RotorModel(), params, GRID_W, GRID_T, out_dir=out,
                        progress=False, tolerances=(1e3, 1.0))
    assert not out.exists()


def test_corrupted_header_is_refused(exported):
    _, out = exported
    text = (out / "profiles.h").read_text()
    bad = text.replace("/* 0 */ {\n    186,", "/* 0 */ {\n    250,", 1)
    assert bad != text
    with pytest.raises(InputError):
        tf.parse_header(bad)


def test_simple_model_counts_non_negative(params, tmp_path):
    # the simple model clips commands to >= 0: counts never negative
    k = np.tile(np.r_[np.full(10, 5.0), np.full(31, -5.0)], (1, 1))
    doc = _export("shooting", _fixed_source(k), SimpleModel(), params, [100.0], [0.05], out_dir=None,
                          tolerances=(1e3, 1.0))
    assert min(doc["profiles"][0]["knots_counts"]) == 0


def test_256_profile_table_fits_the_uno(params, tmp_path):
    # 16 x 16 targets; step profiles +f_max then -f_max, released at different knots; wide tolerances keep all
    W, T = np.linspace(80, 98, 16), np.linspace(0.06, 0.19, 16)
    tg = grid_targets(W, T)
    rel = np.clip(np.round((tg[:, 1] - 0.045) / 0.005).astype(int), 1, 38)
    k = np.full((256, 41), 3.0)
    for i, j in enumerate(rel):
        k[i, j:] = -3.0
    doc = _export("shooting", _fixed_source(k), RotorModel(), params, W, T, out_dir=tmp_path / "o",
                          tolerances=(1e3, 1.0))
    assert len(doc["profiles"]) == 256 and doc["bits"] == 16
    b = doc["budget"]
    assert b["counts_bytes"] == 256 * 41 * 2
    assert b["table_bytes"] == 256 * 41 * 2 + 2 * (2 * 256 + 16 + 16)
    assert b["flash_fits"] and b["flash_total_bytes"] <= ex.UNO_FLASH_B and b["ram_fits"]
    assert "fits" in (tmp_path / "o" / "report.txt").read_text()


def test_unreachable_targets_left_out(params, tmp_path):
    # 120 rad/s is out of reach (max ~99 rad/s): the shooting solver does not converge
    fn = ls.shooting_source(RotorModel(), params, knot_dt=0.005, n_knots=41, progress=False, restarts=0)
    doc = _export("shooting", fn, RotorModel(), params, [90.0, 120.0], [0.1], out_dir=tmp_path / "o")
    assert [pr["target_omega_rad_s"] for pr in doc["profiles"]] == [90.0]
    assert len(doc["left_out"]) == 1
    lo = doc["left_out"][0]
    assert lo["target_omega_rad_s"] == 120.0 and "not converged" in lo["reason"]
    text = (tmp_path / "o" / "report.txt").read_text()
    assert "left out (1)" in text and "not converged" in text


def test_quantised_miss_is_left_out(solved, params):
    _, knots, _ = solved
    # tight tolerances: quantisation shifts the launch by more than 1e-9 s, so everything is left out
    with pytest.raises(InputError, match="none of the 4 targets"):
        _export("shooting", _fixed_source(knots), RotorModel(), params, GRID_W, GRID_T, out_dir=None,
                        tolerances=(1e-9, 1e-12))
    k = knots.copy()
    k[1] = 3.0      # never releases: does not launch
    doc = _export("shooting", _fixed_source(k), RotorModel(), params, GRID_W, GRID_T, out_dir=None)
    assert len(doc["profiles"]) == 3 and "quantised profile" in doc["left_out"][0]["reason"]


# ----------------------------------------------------------------------------- the inverse source (fake policy)
class FakePolicy:
    def __init__(self, params, knots_by_target, p_low=()):
        self.model, self.params = RotorModel(), params
        self.knot_dt, self.n_knots, self.f_max = 0.005, 41, float(params.actuator.f_max)
        self._k, self._low = knots_by_target, set(p_low)

    def predict(self, targets):
        tg = np.asarray(targets, dtype=float)
        knots = np.stack([self._k.get((round(w, 6), round(t, 6)), np.zeros(41)) for w, t in tg])
        p = np.array([0.1 if (round(w, 6), round(t, 6)) in self._low else 0.9 for w, t in tg])
        return {"knots_N": knots, "p_reachable": p}


@pytest.mark.parametrize("refine", [False, True])
def test_checkpoint_path_with_fake_policy(solved, params, tmp_path, monkeypatch, capsys, refine):
    import learned.inversion.network as inv

    targets, knots, _ = solved
    by = {(round(w, 6), round(t, 6)): k for (w, t), k in zip(targets, knots)}
    low = [(95.0, 0.15)]
    monkeypatch.setattr(inv, "load_inverse", lambda path: FakePolicy(params, by, low))
    ck = tmp_path / "inv.ckpt"
    ck.write_bytes(b"fake weights")
    argv = ["--checkpoint", str(ck), "--grid", "85", "95", "2", "0.08", "0.15", "2", "--out", str(tmp_path / "o"),
            "--no-progress"] + (["--refine"] if refine else [])
    with pytest.raises(SystemExit) as e:
        run_cli(export_main, argv)
    assert e.value.code == 0, capsys.readouterr().err
    doc = json.loads((tmp_path / "o" / "profiles.json").read_text())
    assert doc["source"] == ("inverse+shooting" if refine else "inverse")
    assert len(doc["profiles"]) == 3
    assert doc["left_out"] == [{"target_omega_rad_s": 95.0, "target_t_launch_s": 0.15,
                                "reason": "inverse: predicted unreachable (p_reachable 0.100)"}]


# ----------------------------------------------------------------------------- CLI errors
@pytest.mark.parametrize("extra, match", [
    (["--shoot-grid", "--grid", "98", "80", "3", "0.06", "0.19", "3"], "--grid"),
    (["--shoot-grid", "--grid", "80", "98", "0", "0.06", "0.19", "3"], "NW"),
    (["--shoot-grid", "--grid", "80", "98", "3", "0.06", "0.25", "3"], "horizon"),
    (["--shoot-grid", "--grid", "80", "x", "3", "0.06", "0.19", "3"], "W_HI"),
    (["--checkpoint", "/nonexistent/inv.ckpt"], "--checkpoint"),
    (["--shoot-grid", "--refine"], "--refine"),
    (["--shoot-grid", "--pwm-hz", "61000"], "pwm_hz"),
    (["--shoot-grid", "--supply-v", "-1"], "--supply-v"),
    (["--shoot-grid", "--tol-omega", "0"], "--tol"),
    ([], "required"),
    (["--shoot-grid", "--checkpoint", "x"], "not allowed"),
    (["--shoot-grid", "--robust-friction", "0.5"], "--robust-friction must be 0 (off) or from 1 to 10"),
    (["--shoot-grid", "--robust-friction", "nan"], "--robust-friction"),
    (["--shoot-grid", "--robust-friction", "1.2", "--land-grid", "0.5", "1.0", "2", "0.2", "0.3", "2"],
     "--robust-friction applies to launch grids only"),
])
def test_cli_bad_input(tmp_path, capsys, extra, match):
    out = tmp_path / "o"
    with pytest.raises(SystemExit) as e:
        run_cli(export_main, extra + ["--out", str(out), "--no-progress"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and match in err
    assert not out.exists()


def test_cli_existing_out_needs_force(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    with pytest.raises(SystemExit) as e:
        run_cli(export_main, ["--shoot-grid", "--grid", "85", "95", "2", "0.08", "0.15", "2", "--out", str(out)])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "--force" in err
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]


# ----------------------------------------------------------------------------- the C header compiles
@pytest.mark.skipif(shutil.which("avr-gcc") is None, reason="avr-gcc not installed")
def test_header_compiles_for_the_uno(exported, tmp_path):
    doc, out = exported
    src = tmp_path / "t.c"
    src.write_text('#include "profiles.h"\n'
                   "const void *use[] = {PROFILES_TABLE, PROFILES_TARGET_OMEGA_CRAD_S, PROFILES_TARGET_T_10US,\n"
                   "                     PROFILES_GRID_OMEGA_CRAD_S, PROFILES_GRID_T_10US};\n")
    obj = tmp_path / "t.o"
    subprocess.run(["avr-gcc", "-mmcu=atmega328p", "-Os", "-Wall", "-Werror", "-I", str(out), "-c", str(src),
                    "-o", str(obj)], check=True, capture_output=True, text=True)
    size = subprocess.run(["avr-size", "-A", str(obj)], check=True, capture_output=True, text=True).stdout
    progmem = sum(int(line.split()[1]) for line in size.splitlines() if line.startswith(".progmem"))
    assert progmem == doc["budget"]["table_bytes"]


def _dip_then_hold(dip: float, hold: float, switch: int = 10, n_knots: int = 41) -> np.ndarray:
    """+3 N until knot ``switch``, ``dip`` [N] for one knot, then ``hold`` [N]."""
    k = np.full(n_knots, 3.0)
    k[switch] = dip
    k[switch + 1:] = hold
    return k


def test_fragile_profiles_fail_a_full_stroke_with_more_friction():
    """fragile: on the physics of configs/catapult.yaml, a drop to -1 N then a hold at 2.5 N launches a full
    stroke at 81.45 rad/s with the fitted friction but not with 1.2x its Coulomb and static levels (the
    hold catches the leg), while a shallow dip to 2 N then the same hold launches at the same rate either
    way; at 1x nothing is fragile; a scale that is not positive is an error."""
    from sysid import RotorModel, load_params
    from sysid.control.evaluation import evaluate_knots

    from learned.deploy.sources import fragile

    p = load_params()
    k = np.array([_dip_then_hold(-1.0, 2.5), _dip_then_hold(2.0, 2.5)])
    ev = evaluate_knots(RotorModel(), p, torch.as_tensor(k), 0.005)
    assert ev.launched.all() and ev.omega.numpy() == pytest.approx([81.45, 81.44], abs=0.02)
    assert fragile(RotorModel(), p, k, 0.005, 1.2).tolist() == [True, False]
    assert not fragile(RotorModel(), p, k, 0.005, 1.0).any()
    assert fragile(RotorModel(), p, np.zeros((0, 41)), 0.005).shape == (0,)
    with pytest.raises(InputError, match="friction_scale must be a positive number"):
        fragile(RotorModel(), p, k, 0.005, 0.0)


def test_robust_source_re_solves_a_fragile_solution_from_its_robust_neighbour():
    """robust_source: the fragile solution of one target is re-solved from its robust neighbour's knots,
    delayed to its launch time; the replacement lands on the target (within the shooting tolerance), is
    not fragile, and is named in the summary; the robust target keeps its knots."""
    from sysid import RotorModel, load_params
    from sysid.control.evaluation import evaluate_knots

    from learned.deploy.sources import fragile, robust_source

    p = load_params()
    k = np.array([_dip_then_hold(-1.0, 2.5), _dip_then_hold(2.0, 2.5)])
    # the targets: the robust profile's outcome switched two knots (10 ms) earlier, and switched at knot 10;
    # the fragile profile reaches the first within the shooting tolerance (0.5 rad/s, 1 ms)
    ev = evaluate_knots(RotorModel(), p, torch.as_tensor(np.array([_dip_then_hold(2.0, 2.5, switch=8), k[1], k[0]])),
                        0.005)
    targets = np.column_stack([ev.omega.numpy(), ev.t.numpy()])[:2]
    miss = np.abs([float(ev.omega[2]) - targets[0, 0], float(ev.t[2]) - targets[0, 1]])
    assert targets[1, 1] - targets[0, 1] == pytest.approx(0.010, abs=1e-9) and miss[0] < 0.5 and miss[1] < 1e-3

    def base(tg):
        return k.copy(), np.ones(len(tg), dtype=bool), {"reasons": [None] * len(tg), "summary": {"solver": "given"}}

    knots, ok, info = robust_source(base, RotorModel(), p, knot_dt=0.005, n_knots=41)(targets)
    assert ok.all() and np.array_equal(knots[1], k[1]) and not np.array_equal(knots[0], k[0])
    assert not fragile(RotorModel(), p, knots, 0.005, 1.2).any()
    ev2 = evaluate_knots(RotorModel(), p, torch.as_tensor(knots[:1]), 0.005)
    assert abs(float(ev2.omega[0]) - targets[0, 0]) < 0.5 and abs(float(ev2.t[0]) - targets[0, 1]) < 1e-3
    rob = info["summary"]["robust"]
    assert info["summary"]["solver"] == "given" and rob["n_fragile"] == 1 and rob["still_fragile"] == []
    assert rob["replaced"] == [pytest.approx(targets[0].tolist())]
