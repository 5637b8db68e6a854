"""learned.closed_loop: replaying exported tables on the virtual rig (the only reader of truth.json)."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from learned.orchestration import engine
from learned.orchestration import stages as pipeline_stages
from learned.orchestration.settings import REPO_ROOT, load_settings
from learned.deploy.closed_loop import load_truth, replay, run_closed_loop, summarize
from sysid.model.params import default_config_path, load_params
from sysid.model.profiles import Knots
from sysid.model.rotor import RotorModel
from sysid.control.shooting import solve_shooting
from sysid.solver.simulator import simulate

NPC = 0.016122  # N per count (learned.export's default calibration, ~)


@pytest.fixture(scope="module")
def params():
    return load_params()


@pytest.fixture(scope="module")
def solved(params):
    """Two shooting-solved profiles of the plain model (config parameters, coulomb friction)."""
    res = solve_shooting(RotorModel(), params, np.array([[90.0, 0.07], [84.0, 0.10]]))
    assert res.converged.all()
    return res


def _table(knots_N: np.ndarray, knot_dt: float, params, targets) -> dict:
    counts = np.round(knots_N / NPC).astype(int)
    forces = counts * NPC
    res = simulate(RotorModel(), params, Knots(torch.tensor(forces, dtype=torch.float64), knot_dt=knot_dt))
    return {"knot_dt_s": knot_dt, "pwm_top": 255, "newtons_per_count": NPC, "model_hash": "test",
            "profiles": [{"index": i, "target_omega_rad_s": float(w), "target_t_launch_s": float(t),
                          "knots_counts": counts[i].tolist(), "knots_N": forces[i].tolist(),
                          "predicted": {"omega_launch_rad_s": float(res.omega_launch[i]),
                                        "t_launch_s": float(res.t_launch[i])}}
                         for i, (w, t) in enumerate(targets)],
            "left_out": []}


def _plain_truth(tmp_path: Path, params) -> Path:
    p = tmp_path / "truth.json"
    p.write_text(json.dumps({"base_parameters": params.to_dict(), "friction_law": {"name": "coulomb"}}))
    return p


def test_replay_on_plain_physics_reproduces_prediction(tmp_path, params, solved):
    """Invariant: with truth = the model (config parameters, coulomb law), the replay IS the prediction."""
    table = _table(solved.knots, solved.knot_dt, params, solved.targets)
    truth = load_truth(_plain_truth(tmp_path, params))
    rows = replay(table, truth)
    for r in rows:
        assert r["launched"]
        assert r["achieved_omega_rad_s"] == pytest.approx(r["predicted_omega_rad_s"], abs=1e-9)
        assert r["achieved_t_launch_s"] == pytest.approx(r["predicted_t_launch_s"], abs=1e-12)
        # and the quantised profile still hits the shooting target closely (quantisation: < 1 LSB per knot)
        assert abs(r["domega_rad_s"]) < 0.5 and abs(r["dt_s"]) < 1e-3
    s = summarize(rows)
    assert s["all"]["n_targets"] == 2 and s["high"]["n_targets"] == 2 and s["low"]["n_targets"] == 0
    assert s["all"]["median_abs_domega_rad_s"] < 0.5


def test_a_profile_stuck_mid_stroke_counts_as_a_fizzle(tmp_path, params):
    """A drop to -1 N then a 2.5 N hold makes a full stroke on the plain physics but sticks mid-stroke on a
    rig with 1.2x its Coulomb and static friction (tests/test_export.py's fragile profile): that row
    "launches" at a crawl with full_stroke False, a shallow dip to 2 N strokes fully on both, and
    n_full_stroke counts them (the fizzles are n_targets - n_full_stroke), in targets.csv too."""
    def dip_then_hold(dip):
        k = np.full(41, 3.0)
        k[10], k[11:] = dip, 2.5
        return k
    table = _table(np.array([dip_then_hold(-1.0), dip_then_hold(2.0)]), 0.005, params, [(81.4, 0.1), (81.4, 0.1)])
    plain = replay(table, load_truth(_plain_truth(tmp_path, params)))
    assert [r["full_stroke"] for r in plain] == [True, True] and summarize(plain)["all"]["n_full_stroke"] == 2
    hard = params.to_dict()
    hard["friction"]["coulomb"] *= 1.2
    hard["friction"]["static"] *= 1.2
    rig = tmp_path / "hard.json"
    rig.write_text(json.dumps({"base_parameters": hard, "friction_law": {"name": "coulomb"}}))
    rows = replay(table, load_truth(rig))
    assert [r["full_stroke"] for r in rows] == [False, True]
    assert rows[0]["launched"] and rows[0]["achieved_omega_rad_s"] < 40.0         # a crawl, not a launch
    s = summarize(rows)["all"]
    assert s["n_targets"] == 2 and s["n_launched"] == 2 and s["n_full_stroke"] == 1 and s["n_fizzled"] == 1
    (tmp_path / "t.json").write_text(json.dumps(table))
    run_closed_loop({"hybrid": tmp_path / "t.json"}, rig, tmp_path / "out")
    csv_rows = list(csv.DictReader((tmp_path / "out" / "targets.csv").open()))
    assert [r["full_stroke"] for r in csv_rows] == ["False", "True"]


def test_rig_law_truth_changes_slow_releases(tmp_path, params):
    """With the rig's low-speed friction a held command (slow release) launches later than the model says."""
    knots = np.array([[3.0] + [1.8] * 40, [3.0] + [-3.0] * 40])
    table = _table(knots, 0.005, params, [(85.0, 0.1), (99.0, 0.05)])
    rig = tmp_path / "rig.json"
    rig.write_text(json.dumps({"base_parameters": params.to_dict(),
                               "friction_law": {"name": "rig_low_speed", "kappa": 5.0, "lam": 3.0},
                               "settings": {"variation": {"friction.coulomb": 0.015}}}))
    rows = replay(table, load_truth(rig), variations=2, seed=0)
    slow, fast = rows
    assert slow["achieved_t_launch_s"] - slow["predicted_t_launch_s"] > 5e-3
    assert abs(fast["achieved_t_launch_s"] - fast["predicted_t_launch_s"]) < slow["achieved_t_launch_s"] - slow["predicted_t_launch_s"]
    assert "varied_abs_domega_median_rad_s" in slow


def test_firmware_playback_within_one_lsb(tmp_path, params, solved):
    pytest.importorskip("learned.deploy.firmware_model")
    from learned.deploy.closed_loop import play_check

    table = _table(solved.knots, solved.knot_dt, params, solved.targets)
    chk = play_check(table)
    assert chk["ticks_per_knot"] == 250 and chk["within_1_lsb"], chk


def test_run_closed_loop_writes_both_pipelines(tmp_path, params, solved):
    table = _table(solved.knots, solved.knot_dt, params, solved.targets)
    for name in ("a", "b"):
        (tmp_path / f"{name}.json").write_text(json.dumps(table))
    rep = run_closed_loop({"physics": tmp_path / "a.json", "hybrid": tmp_path / "b.json"},
                          _plain_truth(tmp_path, params), tmp_path / "out")
    assert set(rep["closed_loop"]) == {"physics", "hybrid"}
    for key in ("median_abs_domega_rad_s", "median_abs_dt_s", "p95_abs_domega_rad_s", "p95_abs_dt_s", "n_targets"):
        assert key in rep["closed_loop"]["hybrid"]["all"] and key in rep["closed_loop"]["hybrid"]
    assert (tmp_path / "out" / "closed_loop.png").is_file() and (tmp_path / "out" / "targets.csv").is_file()


@pytest.fixture(scope="module")
def rig_dataset(tmp_path_factory):
    from sysid.rig import main as rig_main

    out = tmp_path_factory.mktemp("rig") / "ds"
    assert rig_main(["--profiles", "knots:3;-3,poly:0.05:2", "--trials", "1", "--seed", "3", "--out", str(out)]) == 0
    return out


_OPENS: list = []


def _hook(event, args):
    if event == "open" and args and str(args[0]).endswith("truth.json"):
        _OPENS.append(engine.ACTIVE_STAGE)


def test_truth_is_read_only_by_closed_loop(tmp_path, rig_dataset, params):
    settings = load_settings(REPO_ROOT / "configs" / "pipeline.yaml", "tiny")
    stages = pipeline_stages.build_stages(rig_dataset, default_config_path(), settings)
    for st in stages:
        labels = [label for label, _ in st.input_files()]
        assert ("dataset/truth.json" in labels) == (st.name == "closed_loop"), st.name
    sys.addaudithook(_hook)
    _OPENS.clear()
    engine.Pipeline([st for st in stages if st.name == "data"], tmp_path / "run", progress=False).run()
    assert _OPENS == []
    # the closed-loop stage does read it (while it is the active stage)
    _OPENS.clear()
    engine.ACTIVE_STAGE = "closed_loop"
    try:
        load_truth(rig_dataset / "truth.json")
    finally:
        engine.ACTIVE_STAGE = None
    assert _OPENS == ["closed_loop"]


def test_no_truth_skips_with_note(tmp_path):
    ds = tmp_path / "ds"
    ds.mkdir()
    stage = pipeline_stages._stage_closed_loop(ds, physics_table=False)
    out = tmp_path / "o"
    out.mkdir()
    ctx = engine.StageContext("closed_loop", out, tmp_path, {"variations": 0, "seed": 0, "split_rad_s": 80.0}, False, {})
    s = stage(ctx)
    assert s["skipped"] and "truth.json" in s["note"]
