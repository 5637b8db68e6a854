"""The recording loop: the export's recording plan, recording it on the virtual rig, the recorded
outcomes, the model-based correction of the targets, and the pipeline's rounds."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from sysid.data.dataset import load_dataset
from sysid.model.params import default_config_path, load_params
from sysid.model.rotor import RotorModel

from learned.deploy.record_plan import record_plan
from learned.orchestration.correction import corrected_source, desired_aims, model_errors
from learned.orchestration.rounds import recorded_outcomes

REPO = Path(__file__).resolve().parents[1]
TRUTH = REPO / "datasets" / "virtual-rig-v1" / "truth.json"
NPC = 3.0 / 255


def _doc():
    """A two-profile table as the export writes it (fast drop; hold at 0 N), 41 knots at 5 ms."""
    k1 = [255] * 8 + [-255] * 33
    k2 = [255] + [0] * 40
    return {"knot_dt_s": 0.005, "newtons_per_count": NPC, "model_hash": "0123456789abcdef",
            "profiles": [{"index": 0, "target_omega_rad_s": 97.0, "target_t_launch_s": 0.06, "knots_counts": k1,
                          "predicted": {"omega_launch_rad_s": 97.1, "t_launch_s": 0.0601}},
                         {"index": 1, "target_omega_rad_s": 95.0, "target_t_launch_s": 0.03, "knots_counts": k2,
                          "predicted": {"omega_launch_rad_s": 95.2, "t_launch_s": 0.0302}}]}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    root = tmp_path_factory.mktemp("plan")
    plan = record_plan(_doc(), root / "record", trials=3, aims={1: (95.5, 0.0299)})
    rec = root / "recordings"
    proc = subprocess.run([sys.executable, "-m", "sysid.rig", "--plan", str(plan), "--truth", str(TRUTH), "--seed", "5",
                           "--out", str(rec)], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return plan, rec


def test_record_plan_is_the_tables_profiles_as_a_manifest(recorded):
    plan, _ = recorded
    with open(plan / "manifest.csv", newline="") as fh:
        man = list(csv.DictReader(fh))
    assert [r["trial_id"] for r in man] == ["t000_t1", "t000_t2", "t000_t3", "t001_t1", "t001_t2", "t001_t3"]
    # the forces the firmware delivers: counts * newtons_per_count, exactly
    knots = [float(v) for v in man[0]["knots_N"].split(";")]
    assert knots == [c * NPC for c in _doc()["profiles"][0]["knots_counts"]]
    with open(plan / "plan.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert float(rows[1]["aim_omega_rad_s"]) == 95.5 and float(rows[0]["aim_omega_rad_s"]) == 97.0
    assert rows[0]["trials"] == "3" and rows[0]["model_hash"] == "0123456789abcdef"


def test_rig_records_the_plan_as_the_closed_loop_replays_it(recorded):
    """The recordings are the plan's trials on the rig of truth.json: labelled synthetic, the trigger
    synchronised, and their launches those of the closed-loop replay of the same knots on that rig."""
    from learned.deploy.closed_loop import load_truth, replay

    plan, rec = recorded
    ds = load_dataset(rec)
    assert len(ds) == 6 and ds.synthetic and all(t.t_trigger_s is not None for t in ds)
    assert (rec / "plan.csv").read_bytes() == (plan / "plan.csv").read_bytes()
    assert ds.by_profile("t000")[0].profile.knots_N == tuple(c * NPC for c in _doc()["profiles"][0]["knots_counts"])
    rows = recorded_outcomes([rec])
    rep = replay(_doc(), load_truth(TRUTH))
    made = json.loads((rec / "truth.json").read_text())["trials"]
    for r, q in zip(rows, rep):
        assert r["n_launched"] == 3
        true = [m for m in made if m["profile_id"] == r["profile_id"]]
        w_true = np.mean([m["omega_launch_rad_s"] for m in true])
        t_true = np.mean([m["t_launch_s"] for m in true])
        # the rig's trials scatter (~1-3 % in its parameters) around the closed loop's base-truth replay
        assert abs(w_true - q["achieved_omega_rad_s"]) < 0.6 and abs(t_true - q["achieved_t_launch_s"]) < 5e-4
        # what the recordings measure: the launch detector on the tracked markers (it reads fast launches
        # 0.3-0.7 rad/s high), the time from the synchronised trigger
        assert abs(r["omega_mean_rad_s"] - w_true) < 1.5 and abs(r["t_mean_s"] - t_true) < 3e-4
        assert 0 < r["omega_sd_rad_s"] < 1.0 and 0 < r["t_sd_s"] < 1e-3


def test_rig_plan_errors(recorded, tmp_path):
    plan, _ = recorded
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "manifest.csv").write_text((plan / "manifest.csv").read_text())
    for args, msg in ((["--plan", str(bad)], "no plan.csv"),
                      (["--plan", str(plan), "--profiles", "v1"], "one of --profiles"),
                      (["--plan", str(plan), "--truth", str(tmp_path / "none.json")], "does not exist")):
        proc = subprocess.run([sys.executable, "-m", "sysid.rig", *args, "--seed", "1", "--out", str(tmp_path / "o")],
                              capture_output=True, text=True, cwd=REPO)
        assert proc.returncode == 2 and proc.stderr.startswith("error: ") and msg in proc.stderr, proc.stderr
        assert proc.stderr.strip().count("\n") == 0 and not (tmp_path / "o").exists()


def test_correction_aims_at_target_minus_model_error(recorded):
    """e = recorded - model(knots): a model that is off by a known amount moves the aim by exactly it."""
    _, rec = recorded
    params = load_params(default_config_path())
    model = RotorModel()
    rows = recorded_outcomes([rec])
    e0 = model_errors(rows, model, params)
    shifted = [dict(r, omega_mean_rad_s=r["omega_mean_rad_s"] + 0.7, t_mean_s=r["t_mean_s"] + 1e-3) for r in rows]
    e1 = model_errors(shifted, model, params)
    assert np.allclose(e1 - e0, [[0.7, 1e-3]] * 2)
    targets = np.array([[97.0, 0.06], [95.0, 0.03], [96.9, 0.058]])
    aims, src = desired_aims(targets, rows, e1, spacing=(1.0, 0.01))
    assert list(src) == [0, 1, 0]                   # the unrecorded target takes its nearest neighbour's error
    assert np.allclose(aims, targets - e1[src])
    # no aim leaves the recorded table's grid (below its slowest target the rig may not launch)
    clipped, _ = desired_aims(targets, rows, e1 + [[5.0, 0.0]], spacing=(1.0, 0.01), bounds=(95.0, 97.0, 0.03, 0.06))
    assert clipped[:, 0].min() == 95.0 and np.all(clipped[:, 1] >= 0.03) and np.all(clipped[:, 1] <= 0.06)


def test_corrected_source_re_aims_until_the_model_lands(monkeypatch):
    """A base source that lands 0.4 rad/s low is solved again for a moved aim; a miss beyond tolerance is left out."""
    from learned.deploy.calibration import calibrate

    params = load_params(default_config_path())
    model = RotorModel()
    cal = calibrate(params)

    def fake_eval(q):
        return np.stack([q[:, 0] * 10.0, np.full(len(q), 0.05)], axis=1)

    import sysid.control.evaluation as ev_mod

    class Ev:
        def __init__(self, y):
            import torch

            self.omega, self.t = torch.as_tensor(y[:, 0]), torch.as_tensor(y[:, 1])
            self.launched = torch.ones(len(y), dtype=torch.bool)

    monkeypatch.setattr(ev_mod, "evaluate_knots", lambda m, p, k, dt: Ev(fake_eval(k.numpy())))

    def base(aims):        # knot 0 = aim / 10 - 0.04 N: lands 0.4 rad/s low on the fake model
        k = np.zeros((len(aims), 41))
        k[:, 0] = aims[:, 0] / 10.0 - 0.04
        return k, np.ones(len(aims), dtype=bool), {"reasons": [None] * len(aims)}

    src = corrected_source(base, model, params, lambda t: t + [[0.5, 0.0]], calibration=cal, knot_dt=0.005,
                           tolerances=(0.2, 1e-3), iterations=3)
    knots, reach, info = src(np.array([[25.0, 0.05]]))
    assert reach[0] and abs(info["model_outcome"][0, 0] - 25.5) < 0.2       # within the tolerance of the aim
    one = corrected_source(base, model, params, lambda t: t, calibration=cal, knot_dt=0.005, tolerances=(0.2, 1e-3),
                           iterations=1)
    _, reach1, info1 = one(np.array([[25.0, 0.05]]))
    assert not reach1[0] and "misses the aim" in info1["reasons"][0]



def test_corrected_knots_far_from_the_recorded_ones_keep_the_recorded_knots():
    """The trust region: the error was measured at the recorded knots u0; corrected knots that move a knot by
    more than max_knot_move from u0 (or a target the source cannot solve) keep u0; near ones are used."""
    from learned.deploy.calibration import calibrate

    params = load_params(default_config_path())
    model = RotorModel()
    cal = calibrate(params)
    u0 = np.zeros((3, 41))
    u0[:, 5:] = -2.0                                   # the recorded profiles: release at knot 5 to -2 N

    def base(aims):        # target 0: a small change; target 1: a release 3 knots earlier; target 2: unsolved
        k = np.tile(u0[0], (len(aims), 1))
        k[0, 10] += 0.3
        k[1, 2:5] = -2.0
        return k, np.array([True, True, False]), {"reasons": [None, None, "no solution"]}

    recorded = lambda t: np.vstack([u0[:2], np.full((1, 41), np.nan)]) if len(t) == 3 else None  # noqa: E731
    src = corrected_source(base, model, params, lambda t: t, calibration=cal, knot_dt=0.005,
                           tolerances=(100.0, 1.0), iterations=1, recorded_knots=recorded, max_knot_move=1.0)
    targets = np.array([[85.0, 0.1], [86.0, 0.1], [87.0, 0.1]])
    knots, reach, info = src(targets)
    assert info["kept_recorded"] == [1] and info["summary"]["kept_recorded_knots"] == 1
    assert knots[0, 10] == pytest.approx(-1.7) and np.array_equal(knots[1], u0[1])    # near: used; far: kept
    assert reach[1] and not reach[2] and info["reasons"][2] == "no solution"           # no recording: no fallback
    src_off = corrected_source(base, model, params, lambda t: t, calibration=cal, knot_dt=0.005,
                               tolerances=(100.0, 1.0), iterations=1, recorded_knots=recorded, max_knot_move=5.0)
    knots_off, _, info_off = src_off(targets)
    assert info_off["kept_recorded"] == [] and knots_off[1, 2] == -2.0

@pytest.mark.slow
def test_pipeline_rounds_tiny(tmp_path):
    """Two rounds on a tiny rig dataset: round 2 learns from round 1's recordings (namespaced), corrects its
    targets, and the loop's report has the closed loop per round and the rig's repeatability; --resume skips."""
    ds = tmp_path / "tiny"
    subprocess.run([sys.executable, "-m", "sysid.rig", "--profiles", "knots:3;-3,knots:3;0,knots:3;1.8,poly:0.05:2",
                    "--trials", "2", "--seed", "1", "--out", str(ds)], check=True, cwd=REPO, capture_output=True)
    run = tmp_path / "run"
    # the inverse models make both tables here (the main job's default, the shooting solver, is covered by
    # the end-to-end test): round 2 corrects through the inverse source and learns on the recorded knots
    settings = tmp_path / "settings.yaml"
    base = yaml.safe_load((REPO / "configs" / "pipeline.yaml").read_text())
    base["export"].update({"source": "inverse", "physics_table": True, "extra_args": ["--refine"]})
    settings.write_text(yaml.safe_dump(base))
    cmd = [sys.executable, "-m", "learned.pipeline", "--dataset", str(ds), "--out", str(run), "--preset", "tiny",
           "--settings", str(settings), "--no-progress", "--rounds", "2"]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rep = json.loads((run / "report.json").read_text())
    assert rep["n_rounds"] == 2
    r2 = json.loads((run / "round2" / "report.json").read_text())
    names = [s["name"] for s in r2["stages"]]
    assert "recorded" in names and names.index("recorded") < names.index("export")
    assert [s["name"] for s in r2["sources"]] == ["tiny", "round1"]
    assert r2["sources"][1]["plan"] and r2["sources"][1]["synthetic"]
    assert {"inverse", "inverse_physics", "export_physics"} <= set(names)
    corr = json.loads((run / "round2" / "export" / "correction.json").read_text())
    assert corr["table"] and all("moved_omega_rad_s" in t for t in corr["table"])
    assert (run / "round2" / "export" / "record" / "manifest.csv").is_file()
    for r in rep["rounds"]:
        for part in ("all", "low", "high"):
            assert "median_abs_domega_rad_s" in r["closed_loop"]["hybrid"][part]
        assert r["repeatability"]["omega_sd_median_rad_s"] is not None
        assert r["model_adequacy"] and isinstance(r["fit_absorbs_model_error"], bool)
    assert "data:image/png;base64," in (run / "report.html").read_text()
    proc = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for k in (1, 2):
        assert all(s["status"] == "skipped" for s in json.loads((run / f"round{k}" / "report.json").read_text())["stages"])


def test_stages_of_a_round(recorded):
    """A folder with a plan adds the recorded stage before the exports; without retraining, the model stages
    see the base folders only (their input hashes are the round before's, so a resumed round keeps them)."""
    from learned.orchestration.settings import load_settings
    from learned.orchestration.stages import build_stages

    _, rec = recorded
    base = REPO / "datasets" / "virtual-rig-v1"
    settings = load_settings(REPO / "configs" / "pipeline.yaml")
    assert settings["rounds"]["retrain"] is False                   # the default: correct, keep the models
    settings["rounds"]["retrain"] = True
    first = {s.name: s for s in build_stages(base, default_config_path(), settings)}
    assert "recorded" not in first
    both = {s.name: s for s in build_stages([base, rec], default_config_path(), settings)}
    names = list(both)
    assert names.index("recorded") < names.index("export") and "recorded" in both["export"].deps
    labels = {lab for lab, _ in both["fit"].input_files()}
    assert any(lab.startswith("dataset/recordings/") for lab in labels)
    # retraining: the recordings' trials weigh rounds.recording_weight base trials in the fit and the residual
    w = settings["rounds"]["recording_weight"]
    assert both["fit"].settings["weights"] == {rec.resolve().name: w} == both["residual"].settings["weights"]
    assert "weights" not in first["fit"].settings and "weights" not in first["residual"].settings
    settings["rounds"]["retrain"] = False
    keep = {s.name: s for s in build_stages([base, rec], default_config_path(), settings)}
    assert keep["fit"].input_files() == first["fit"].input_files()
    assert keep["fit"].settings == first["fit"].settings      # the same hash as the round before: resumed
    assert any(lab.startswith("dataset/recordings/") for lab, _ in keep["recorded"].input_files())


def test_learning_on_the_knots_moves_the_recorded_knots_least():
    """warm_source: from recorded knots u0 whose model outcome is y0, the aim y0 + (0.3 rad/s, -0.4 ms) is
    reached (on the model, within the solver's inner tolerance) by a small change of u0: much smaller than
    the cold solve's distance from u0, which rebuilds the profile from the seed library."""
    import torch

    from sysid.control.evaluation import evaluate_knots

    from learned.deploy.sources import shooting_source
    from learned.orchestration.correction import warm_source

    params = load_params(default_config_path())
    model = RotorModel()
    t = np.arange(41) * 0.005
    u0 = np.where(t < 0.04, 3.0, -1.0)[None, :] * np.ones((2, 1))
    u0[1, 8:] = -2.0                                  # a second profile: a harder pull after the release
    ev = evaluate_knots(model, params, torch.as_tensor(u0), 0.005)
    y0 = np.stack([ev.omega.numpy(), ev.t.numpy()], axis=1)
    aims = y0 + [[0.3, -4e-4], [0.3, -4e-4]]
    k, conv, info = warm_source(model, params, knot_dt=0.005, n_knots=41)(aims, u0)
    assert conv.all() and info["summary"]["learned_converged"] == 2
    ev1 = evaluate_knots(model, params, torch.as_tensor(k), 0.005)
    assert np.all(np.abs(ev1.omega.numpy() - aims[:, 0]) < 0.05) and np.all(np.abs(ev1.t.numpy() - aims[:, 1]) < 1e-4)
    warm_move = np.abs(k - u0).max(axis=1)
    kc, convc, _ = shooting_source(model, params, knot_dt=0.005, n_knots=41, progress=False)(aims)
    assert convc.all()
    cold_move = np.abs(kc - u0).max(axis=1)
    assert np.all(warm_move < 1.0) and np.all(warm_move < 0.5 * cold_move), (warm_move, cold_move)


def test_corrected_source_learns_from_recorded_knots_where_there_are_some():
    """With a warm solver, targets that have recorded knots are solved from them; the others by the base source."""
    from learned.deploy.calibration import calibrate

    params = load_params(default_config_path())
    cal = calibrate(params)
    u0 = np.vstack([np.full((1, 41), 1.0), np.full((1, 41), np.nan)])
    calls = {"warm": [], "base": []}

    def base(aims):
        calls["base"].append(len(aims))
        return np.full((len(aims), 41), 2.0), np.ones(len(aims), dtype=bool), {"reasons": ["b"] * len(aims)}

    def warm(aims, start):
        calls["warm"].append(np.array(start))
        return start + 0.01, np.ones(len(aims), dtype=bool), {"reasons": [None] * len(aims), "summary": {}}

    src = corrected_source(base, RotorModel(), params, lambda t: t, calibration=cal, knot_dt=0.005,
                           tolerances=(100.0, 1.0), iterations=1, recorded_knots=lambda t: u0, warm=warm)
    knots, reach, info = src(np.array([[85.0, 0.1], [86.0, 0.1]]))
    assert calls["base"] == [1] and len(calls["warm"]) == 1 and np.array_equal(calls["warm"][0], u0[:1])
    assert np.allclose(knots[0], 1.01) and np.allclose(knots[1], 2.0)
    assert info["summary"]["learned_from_recorded_knots"] == 1 and info["reasons"][1] == "b"


class _LinearEv:
    """``evaluate_knots`` of a fake model: omega = 80 rad/s + the first knot [N] x 1 rad/s/N, t = 50 ms;
    a full stroke (theta 3 rad) unless the second knot exceeds 0.5 N (theta 0.25 rad: launched early)."""

    def __init__(self, knots):
        import torch

        k = knots.numpy()
        self.omega = torch.as_tensor(80.0 + k[:, 0])
        self.t = torch.full((len(k),), 0.05, dtype=torch.float64)
        self.launched = torch.ones(len(k), dtype=torch.bool)
        self.theta = torch.as_tensor(np.where(k[:, 1] > 0.5, 0.25, 3.0))


def test_knots_beyond_the_trust_region_are_pulled_back_onto_it(monkeypatch):
    """Partly corrected: corrected knots 2 N from the recorded ones (trust region 1 N) are pulled back to 1 N
    along their step when the model lands them nearer the aim than u0; a step the wrong way keeps u0; an
    aim the solve did not reach still takes its closest knots when they land nearer."""
    import sysid.control.evaluation as ev_mod

    from learned.deploy.calibration import calibrate

    monkeypatch.setattr(ev_mod, "evaluate_knots", lambda m, p, k, dt: _LinearEv(k))
    params = load_params(default_config_path())
    u0 = np.zeros((3, 41))

    def base(aims):
        k = np.zeros((3, 41))
        k[0, 0], k[1, 0], k[2, 0] = 2.0, -2.0, 0.6       # towards the aim; away from it; short of it (unsolved)
        return k, np.array([True, True, False]), {"reasons": [None, None, "not converged"]}

    src = corrected_source(base, RotorModel(), params, lambda t: t, calibration=calibrate(params), knot_dt=0.005,
                           tolerances=(0.1, 1e-3), iterations=1, recorded_knots=lambda t: u0, max_knot_move=1.0)
    knots, reach, info = src(np.array([[82.0, 0.05], [82.0, 0.05], [82.0, 0.05]]))
    assert info["partly_corrected"] == [0, 2] and info["kept_recorded"] == [1]
    assert knots[0, 0] == pytest.approx(1.0) and np.all(knots[0, 1:] == 0.0)      # on the trust region's edge
    assert knots[2, 0] == pytest.approx(0.6) and np.array_equal(knots[1], u0[1])
    assert reach.all() and info["reasons"][2] is None
    assert info["model_outcome"][0, 0] == pytest.approx(81.0, abs=0.01)


def test_fragile_corrections_move_only_part_of_their_step(monkeypatch):
    """Robust pull-back: a corrected profile that fails the fragility test at the scale, where its
    recorded knots pass, moves the largest part of its step that passes, or keeps its recorded knots;
    one whose recorded knots fail too is left as solved, and so is one for which neither a part of its
    step nor its recorded knots make a full stroke on the model; one that passes is untouched; without
    a test nothing moves. The fake test: a first knot below -2/scale N (a deeper brake) fails."""
    import sysid.control.evaluation as ev_mod

    from learned.deploy.calibration import calibrate

    monkeypatch.setattr(ev_mod, "evaluate_knots", lambda m, p, k, dt: _LinearEv(k))
    params = load_params(default_config_path())
    u0 = np.zeros((6, 41))
    u0[:, 0] = [0.0, 0.0, -0.9, -0.99, -1.5, -0.99]  # row 4: its recorded knots fail too
    u0[5, 1] = 1.0                                   # row 5: no full stroke on the model, nor any part of its step
    solved = [-2.0, -0.5, -1.2, -1.5, -2.5, -1.5]

    def base(aims):
        k = np.zeros((6, 41))
        k[:, 0] = solved
        k[5, 1] = 1.0
        return k, np.ones(6, dtype=bool), {"reasons": [None] * 6}

    def fragile(knots, scale):
        return np.asarray(knots)[:, 0] < -2.0 / scale - 1e-9

    def make(test):
        return corrected_source(base, RotorModel(), params, lambda t: t, calibration=calibrate(params),
                                knot_dt=0.005, tolerances=(5.0, 1e-3), iterations=1, recorded_knots=lambda t: u0,
                                warm=None, max_knot_move=10.0, fragile=test, robust_scale=2.0)
    targets = np.array([[78.0, 0.05], [79.5, 0.05], [78.1, 0.05], [78.5, 0.05], [77.5, 0.05], [78.5, 0.05]])
    knots, reach, info = make(fragile)(targets)
    assert reach.all()
    # at scale 2 a first knot below -1 N fails. Row 0: -2 and 0.75 (-1.5 N) fail, 0.5 (-1.0 N) passes;
    # row 2: 0.75 (-1.125 N) fails, 0.5 (-1.05 N) fails, 0.25 (-0.975 N) passes;
    # row 3: u0 + 0.25 (-1.1175 N) still fails -> u0
    assert sorted(info["robust_pulled_back"]) == [(0, 0.5), (2, 0.25), (3, 0.0)]
    assert knots[0, 0] == pytest.approx(-1.0, abs=1e-12) and knots[2, 0] == pytest.approx(-0.975, abs=1e-12)
    assert np.array_equal(knots[3], u0[3])
    assert knots[1, 0] == -0.5 and knots[4, 0] == -2.5                # passes; u0 fails too: as solved
    assert knots[5, 0] == -1.5                 # neither a part of the step nor u0 strokes fully on the model: as solved
    assert info["model_outcome"][0, 0] == pytest.approx(79.0, abs=0.02)
    assert info["summary"]["robust_pulled_back"] == 3
    plain, _, info_off = make(None)(targets)
    assert np.array_equal(plain[:, 0], solved) and info_off["robust_pulled_back"] == []
    assert "robust_pulled_back" not in info_off["summary"]


def test_aims_do_not_ask_the_rig_below_its_slowest_reliable_launch():
    """rig_floor: the lowest recorded mean among profiles that launched every trial and are model errors;
    an aim never asks the rig (aim + e) for less than it, nor the model for more than the target."""
    from learned.orchestration.correction import rig_floor

    def row(w, t, mean, n=3, launched=3):
        return {"target_omega_rad_s": w, "target_t_launch_s": t, "omega_mean_rad_s": mean, "n_trials": n,
                "n_launched": launched}

    rows = [row(79.4, 0.1, 79.8), row(79.4, 0.2, 79.6, launched=2), row(82.0, 0.1, 82.3), row(79.4, 0.3, 3.0)]
    e = np.array([[0.4, 0.0], [0.2, 0.0], [0.3, 0.0], [np.nan, np.nan]])
    assert rig_floor(rows, e) == pytest.approx(79.8)             # not the partly launched one, not the fizzle
    assert rig_floor(rows[3:], e[3:]) is None
    targets = np.array([[79.4, 0.1], [82.0, 0.1], [79.0, 0.1]])
    free, src = desired_aims(targets, rows, e, spacing=(1.0, 0.1))
    floored, _ = desired_aims(targets, rows, e, spacing=(1.0, 0.1), rig_floor=79.8)
    assert np.allclose(free[:, 0], [79.0, 81.7, 78.6]) and list(src) == [0, 2, 0]
    # 79.4 - 0.4 would ask the rig for 79.4 < 79.8: raised to 79.8 - 0.4; above the floor: unchanged;
    # a target below the floor is aimed at itself, never above it
    assert np.allclose(floored[:, 0], [79.4, 81.7, 79.0]) and np.allclose(floored[:, 1], free[:, 1])


def test_a_corrected_round_keeps_the_recorded_tables_targets():
    """recorded_only: targets the recorded table had left out stay out (with the reason); the others are
    solved by the wrapped source, and its per-target info lines up with the full target list."""
    from learned.orchestration.correction import recorded_only

    seen = []

    def src(targets):
        seen.append(np.array(targets))
        info = {"reasons": ["r"] * len(targets), "aims": targets + 1.0, "model_outcome": targets + 2.0,
                "kept_recorded": [1], "partly_corrected": [0], "summary": {"n": len(targets)}}
        return np.tile(targets[:, :1], (1, 4)), np.ones(len(targets), dtype=bool), info

    targets = np.array([[80.0, 0.1], [81.0, 0.1], [82.0, 0.1]])
    knots, reach, info = recorded_only(src, lambda t: t[:, 0] != 81.0)(targets)
    assert np.array_equal(seen[0], targets[[0, 2]]) and list(reach) == [True, False, True]
    assert info["reasons"][1].startswith("not in the recorded table") and info["reasons"][0] == "r"
    assert np.all(np.isnan(knots[1])) and np.allclose(knots[2], 82.0)
    assert np.allclose(info["aims"][2], [83.0, 1.1]) and np.all(np.isnan(info["model_outcome"][1]))
    assert info["kept_recorded"] == [2] and info["partly_corrected"] == [0]
    assert info["summary"] == {"n": 2, "not_in_recorded_table": 1}
    _, none, _ = recorded_only(src, lambda t: np.zeros(len(t), dtype=bool))(targets)
    assert not none.any()


def test_several_rounds_recordings_correct_each_target_from_its_latest():
    """latest_per_target: a target recorded in several rounds (folders oldest first) is corrected from its
    latest recording, fizzled or not (a fizzled one then takes a neighbour's error and a fresh solve)."""
    from learned.orchestration.correction import latest_per_target

    rows = [{"target_omega_rad_s": w, "target_t_launch_s": t} for w, t in
            [(80.0, 0.1), (82.0, 0.1), (84.0, 0.1), (80.0, 0.1), (82.0, 0.1 + 1e-12)]]
    assert latest_per_target(rows) == [3, 4, 2]


def test_learning_gain_scales_the_move_on_a_linear_rig():
    """eq. S1 on a rig whose outcome is y = G m + c of the model's (G, c unknown to the correction): the
    aim m + L (y* - y) leaves (1 - L G) of the recorded miss, per component; L = 1 is y* - e, L = 1/G
    lands exactly; the floor applies to the rig's rate; a neighbour's error is borrowed at gain 1;
    a gain that is not positive is an error."""
    G, c = np.array([1.3, 1.25]), np.array([-24.0, -0.02])
    targets = np.array([[82.0, 0.08], [86.0, 0.12], [90.0, 0.16]])
    m = targets + [[-0.7, 0.004], [0.3, -0.006], [0.5, 0.01]]          # the model's outcome of the recorded knots
    y = G * m + c
    rows = [{"target_omega_rad_s": w, "target_t_launch_s": t, "omega_mean_rad_s": yw, "t_mean_s": yt}
            for (w, t), (yw, yt) in zip(targets, y)]
    e = y - m
    for L in ((1.0, 1.0), (0.9, 0.8), tuple(1.0 / G)):
        aims, src = desired_aims(targets, rows, e, spacing=(1.0, 0.01), learning_gain=L)
        assert list(src) == [0, 1, 2]
        miss = (G * aims + c) - targets
        assert miss == pytest.approx((1.0 - np.asarray(L) * G) * (y - targets), abs=1e-9)
    assert desired_aims(targets, rows, e, spacing=(1.0, 0.01))[0] == pytest.approx(targets - e)
    # the floor asks the rig for no less than its slowest reliable launch at full gain (floor - e, not
    # through L: near its floor the rig moves less than the model); targets above it keep theirs
    L = tuple(1.0 / G)
    damped = desired_aims(targets, rows, e, spacing=(1.0, 0.01), learning_gain=L)[0]
    floored, _ = desired_aims(targets, rows, e, spacing=(1.0, 0.01), rig_floor=82.2, learning_gain=L)
    assert damped[0, 0] < 82.2 - e[0, 0] < targets[0, 0]                      # the floor binds, the target does not
    assert floored[0, 0] == pytest.approx(82.2 - e[0, 0]) and np.allclose(floored[1:], damped[1:])
    assert floored[0, 1] == pytest.approx(damped[0, 1])                         # the floor moves rates only
    lifted, _ = desired_aims(targets + [[0.6, 0.0], [0, 0], [0, 0]], rows, e, spacing=(1.0, 0.01), rig_floor=82.4,
                             learning_gain=L)
    assert lifted[0] == pytest.approx(targets[0] + [0.6, 0.0] - e[0])          # borrowed: gain 1
    with pytest.raises(ValueError, match="learning_gain must be positive"):
        desired_aims(targets, rows, e, spacing=(1.0, 0.01), learning_gain=(1.0, 0.0))


def test_fizzled_trials_do_not_count_as_launches(recorded):
    """recorded_outcomes: a trial whose launch rate is further than fizzle_rad_s from its target counts
    as not launched (mean and spread over the others); the bundled rig launches this plan near its
    targets, so the default (15 rad/s) counts every trial, and a bound tighter than any trial's miss
    counts none."""
    _, rec = recorded
    every = recorded_outcomes([rec], fizzle_rad_s=None)
    assert recorded_outcomes([rec]) == every and all(r["n_launched"] == 3 for r in every)
    miss = max(abs(r["omega_mean_rad_s"] - r["target_omega_rad_s"]) for r in every)
    none = recorded_outcomes([rec], fizzle_rad_s=1e-9)
    assert miss > 1e-9 and all(r["n_launched"] == 0 and r["omega_mean_rad_s"] is None and r["n_trials"] == 3
                               for r in none)


def test_a_profile_at_the_rigs_edge_is_not_aimed_slower():
    """desired_aims: a target whose own recording fizzled in some trials (n_launched < n_trials) keeps
    at least the model's rate of its recorded knots (y - e); its time is corrected as usual; a target
    that borrows that recording's error, and one whose every trial launched, are aimed as before."""
    def row(w, t, y, launched):
        return {"target_omega_rad_s": w, "target_t_launch_s": t, "omega_mean_rad_s": y[0], "t_mean_s": y[1],
                "n_trials": 3, "n_launched": launched}

    rows = [row(79.4, 0.10, (80.0, 0.102), 2), row(79.4, 0.20, (80.1, 0.203), 3)]
    e = np.array([[0.6, 0.002], [0.7, 0.003]])
    targets = np.array([[79.4, 0.10], [79.4, 0.20], [79.5, 0.10]])
    aims, src = desired_aims(targets, rows, e, spacing=(1.0, 0.1), learning_gain=(0.9, 0.8))
    assert list(src) == [0, 1, 0]
    assert aims[0, 0] == pytest.approx(80.0 - 0.6)                             # not slower than m = 79.4
    assert aims[0, 1] == pytest.approx(0.102 - 0.002 + 0.8 * (0.10 - 0.102))   # the time as usual
    assert aims[1] == pytest.approx([80.1 - 0.7 + 0.9 * (79.4 - 80.1), 0.203 - 0.003 + 0.8 * (0.20 - 0.203)])
    assert aims[2] == pytest.approx([79.5 - 0.6, 0.10 - 0.002])                # borrowed: gain 1, no edge rule


def test_targets_below_the_rigs_recorded_reach_are_named_and_left_out_of_within_reach():
    """below_rig_floor: a target more than the rig's spread below its slowest reliable launch is below its
    reach (none without a floor; no margin without a spread); the loop report's within-reach closed loop
    leaves exactly those targets out (matched by target_key), and says nothing when none is below."""
    from learned.orchestration.correction import below_rig_floor
    from learned.orchestration.round_report import _within_reach

    targets = np.array([[79.0, 0.1], [79.85, 0.1], [80.5, 0.2]])
    assert below_rig_floor(targets, 80.0, 0.2).tolist() == [True, False, False]
    assert below_rig_floor(targets, 80.0, None).tolist() == [True, True, False]
    assert not below_rig_floor(targets, None, 0.2).any() and not below_rig_floor(targets, float("nan"), 0.2).any()

    corr = {"below_rig_floor": {"rig_floor_rad_s": 80.0, "spread_rad_s": 0.2},
            "targets": [{"target_omega_rad_s": 79.0, "target_t_launch_s": 0.1, "below_rig_floor": True},
                        {"target_omega_rad_s": 79.85, "target_t_launch_s": 0.1, "below_rig_floor": False}]}
    rows = [{"target_omega_rad_s": w, "target_t_launch_s": t + 1e-12, "domega_rad_s": d, "dt_s": 1e-4, "launched": True}
            for (w, t), d in zip(targets, (0.9, 0.3, -0.1))]
    r = _within_reach(corr, rows, 80.0)
    assert r["n_targets"] == 1 and r["rig_floor_rad_s"] == 80.0
    inside = r["closed_loop_within_reach"]
    assert inside["all"]["n_targets"] == 2 and inside["all"]["median_abs_domega_rad_s"] == pytest.approx(0.2)
    assert inside["low"]["n_targets"] == 1 and inside["low"]["median_abs_domega_rad_s"] == pytest.approx(0.3)
    corr["targets"][0]["below_rig_floor"] = False
    assert _within_reach(corr, rows, 80.0) is None and _within_reach({"targets": []}, rows, 80.0) is None
