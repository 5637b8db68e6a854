"""Stage / hash / resume machinery of learned.pipeline (cheap dummy stages), its CLI errors, and one
slow end-to-end tiny run through every stage."""

from __future__ import annotations

import json
import subprocess
import sys
from html import escape
from pathlib import Path

import pytest

from learned.orchestration.engine import STAGE_FILE, Pipeline, Stage
from learned.orchestration.settings import load_settings
from learned.pipeline import main
from sysid._errors import InputError

REPO = Path(__file__).resolve().parents[1]


class Calls:
    def __init__(self):
        self.n: dict[str, int] = {}

    def stage(self, name, deps=(), inputs=(), settings=None, fail=False):
        def run(ctx):
            self.n[name] = self.n.get(name, 0) + 1
            text = "".join((ctx.dep(d) / "out.txt").read_text() for d in deps)
            for _, p in (inputs() if callable(inputs) else inputs):
                text += Path(p).read_text()
            (ctx.out / "out.txt").write_text(f"{name}({text})")
            if fail:
                (ctx.out / "half.txt").write_text("half")
                raise RuntimeError(f"{name} failed mid-way")
            return {"len": len(text)}
        return Stage(name, run, tuple(deps), inputs, settings or {})


def chain(calls, src, *, b_settings=None, fail_b=False):
    """a <- src file; b <- a; c <- b; d independent (no deps)."""
    return [calls.stage("a", inputs=[("src", src)]),
            calls.stage("b", deps=("a",), settings=b_settings or {"k": 1}, fail=fail_b),
            calls.stage("c", deps=("b",)),
            calls.stage("d")]


@pytest.fixture
def src(tmp_path):
    p = tmp_path / "input.txt"
    p.write_text("x")
    return p


def test_resume_skips_finished_stages(tmp_path, src):
    calls = Calls()
    run = tmp_path / "run"
    r1 = Pipeline(chain(calls, src), run, progress=False).run()
    assert [r.status for r in r1] == ["ran"] * 4
    rec = json.loads((run / "c" / STAGE_FILE).read_text())
    assert rec["outputs"].keys() == {"out.txt"} and rec["wall_time_s"] >= 0 and rec["input_hash"]
    r2 = Pipeline(chain(calls, src), run, resume=True, progress=False).run()
    assert [r.status for r in r2] == ["skipped"] * 4
    assert calls.n == {"a": 1, "b": 1, "c": 1, "d": 1}
    # without --resume every stage reruns
    Pipeline(chain(calls, src), run, progress=False).run()
    assert calls.n == {"a": 2, "b": 2, "c": 2, "d": 2}


@pytest.mark.parametrize("damage", ["corrupt", "delete", "stage_json"])
def test_corrupt_output_redoes_stage_and_dependents(tmp_path, src, damage):
    calls = Calls()
    run = tmp_path / "run"
    Pipeline(chain(calls, src), run, progress=False).run()
    target = run / "b" / ("out.txt" if damage != "stage_json" else STAGE_FILE)
    if damage == "corrupt":
        target.write_text("garbage")
    elif damage == "delete":
        target.unlink()
    else:
        target.write_text("{not json")
    res = {r.name: r.status for r in Pipeline(chain(calls, src), run, resume=True, progress=False).run()}
    assert res == {"a": "skipped", "b": "ran", "c": "ran", "d": "skipped"}
    assert (run / "b" / "out.txt").read_text() == "b(a(x))"


def test_changed_input_invalidates_downstream(tmp_path, src):
    calls = Calls()
    run = tmp_path / "run"
    Pipeline(chain(calls, src), run, progress=False).run()
    src.write_text("y")
    res = {r.name: r.status for r in Pipeline(chain(calls, src), run, resume=True, progress=False).run()}
    assert res == {"a": "ran", "b": "ran", "c": "ran", "d": "skipped"}
    assert (run / "c" / "out.txt").read_text() == "c(b(a(y)))"


def test_changed_settings_invalidates_downstream(tmp_path, src):
    calls = Calls()
    run = tmp_path / "run"
    Pipeline(chain(calls, src), run, progress=False).run()
    res = {r.name: r.status for r in
           Pipeline(chain(calls, src, b_settings={"k": 2}), run, resume=True, progress=False).run()}
    assert res == {"a": "skipped", "b": "ran", "c": "ran", "d": "skipped"}


def test_stage_killed_midway_leaves_nothing_trusted(tmp_path, src):
    calls = Calls()
    run = tmp_path / "run"
    with pytest.raises(RuntimeError, match="mid-way"):
        Pipeline(chain(calls, src, fail_b=True), run, progress=False).run()
    assert (run / "a" / STAGE_FILE).is_file()
    assert not (run / "b").exists() and not (run / "c").exists()
    assert not [p for p in run.iterdir() if p.name.startswith(".")]          # no temporary folder left
    # a later run redoes b (and c), keeps a
    res = {r.name: r.status for r in Pipeline(chain(calls, src), run, resume=True, progress=False).run()}
    assert res == {"a": "skipped", "b": "ran", "c": "ran", "d": "ran"}


def test_failed_rerun_invalidates_old_dependents(tmp_path, src):
    """A stage that reruns removes its dependents' stage.json first: a crash later never leaves them trusted."""
    calls = Calls()
    run = tmp_path / "run"
    Pipeline(chain(calls, src), run, progress=False).run()
    src.write_text("z")
    with pytest.raises(RuntimeError):
        Pipeline(chain(calls, src, fail_b=True), run, resume=True, progress=False).run()
    assert not (run / "c" / STAGE_FILE).exists()
    assert not (run / "b" / STAGE_FILE).exists()
    assert not (run / "b" / "half.txt").exists()


def test_killed_process_temporary_folder_is_removed(tmp_path, src):
    calls = Calls()
    run = tmp_path / "run"
    (run / ".b.tmp-99999").mkdir(parents=True)
    (run / ".b.tmp-99999" / STAGE_FILE).write_text("{}")
    Pipeline(chain(calls, src), run, resume=True, progress=False).run()
    assert not (run / ".b.tmp-99999").exists()


def test_bad_stage_order_rejected(src):
    calls = Calls()
    with pytest.raises(ValueError, match="does not come before"):
        Pipeline([calls.stage("b", deps=("a",)), calls.stage("a")], "unused")


def test_settings_presets_and_errors(tmp_path):
    s = load_settings(REPO / "configs" / "pipeline.yaml", "tiny")
    assert s["residual"]["max_epochs"] == 1 and s["inverse"]["max_epochs"] == 1
    assert load_settings(REPO / "configs" / "pipeline.yaml")["residual"]["max_epochs"] > 1
    # a settings file that names one setting keeps the project's values (configs/pipeline.yaml) for the rest
    from learned.orchestration.settings import DEFAULT_SETTINGS
    assert load_settings(REPO / "configs" / "pipeline.yaml") == DEFAULT_SETTINGS == load_settings(None)
    part = tmp_path / "part.yaml"
    part.write_text("rounds: {retrain: true}\n")
    one = load_settings(part)
    assert one["rounds"]["retrain"] is True and one["fit"] == DEFAULT_SETTINGS["fit"]
    assert {k: v for k, v in one.items() if k != "rounds"} == {k: v for k, v in DEFAULT_SETTINGS.items() if k != "rounds"}
    bad = tmp_path / "bad.yaml"
    bad.write_text("residual: {epochs: 3}\n")
    with pytest.raises(InputError, match=r"bad.yaml.*'residual.epochs'"):
        load_settings(bad)
    bad.write_text("residual: {max_epochs: many}\n")
    with pytest.raises(InputError, match="residual.max_epochs"):
        load_settings(bad)
    with pytest.raises(InputError, match="--preset"):
        load_settings(REPO / "configs" / "pipeline.yaml", "huge")
    bad.write_text("export: {source: lookup}\n")
    with pytest.raises(InputError, match=r"bad.yaml: export.source must be one of shooting, inverse, got 'lookup'"):
        load_settings(bad)
    bad.write_text("export: {extra_args: [--refine]}\n")     # refining needs the inverse model's knots
    with pytest.raises(InputError, match=r"--refine.*export.source: inverse"):
        load_settings(bad)
    bad.write_text("inverse: {physics_variant: true}\n")      # the physics-only table is export.physics_table
    with pytest.raises(InputError, match="unknown setting 'inverse.physics_variant'"):
        load_settings(bad)
    bad.write_text("export: {robust_friction_scale: 0.5}\n")  # less friction than the fit's tests nothing
    with pytest.raises(InputError, match=r"bad.yaml: export.robust_friction_scale must be 0 \(off\) or at least 1, got 0.5"):
        load_settings(bad)
    bad.write_text("export: {robust_friction_scale: 20}\n")
    with pytest.raises(InputError, match=r"export.robust_friction_scale must be between 0.0 and 10.0, got 20"):
        load_settings(bad)
    bad.write_text("export: {robust_friction_scale: 0}\n")
    assert load_settings(bad)["export"]["robust_friction_scale"] == 0
    bad.write_text("rounds: {robust_friction_scale: 0.9}\n")  # the corrected rounds' test likewise
    with pytest.raises(InputError, match=r"bad.yaml: rounds.robust_friction_scale must be 0 \(off\) or at least 1, got 0.9"):
        load_settings(bad)
    assert load_settings(None)["rounds"]["robust_friction_scale"] == 2.0


def test_stages_follow_the_knot_source():
    """export.source shooting: the tables come from the shooting solver on the fitted models (no inverse
    stage); inverse: the inverse models train first; physics_table adds the physics-only table."""
    from sysid._defaults import default_config_path

    from learned.orchestration.stages import build_stages

    ds = REPO / "datasets" / "virtual-rig-v1"
    s = load_settings(REPO / "configs" / "pipeline.yaml")
    plain = {st.name: st for st in build_stages(ds, default_config_path(), s)}
    assert list(plain) == ["data", "fit", "residual", "reachable", "export", "firmware", "closed_loop"]
    assert plain["export"].deps == ("fit", "residual", "reachable") and plain["closed_loop"].deps == ("export",)
    s["export"]["physics_table"] = True
    both = {st.name: st for st in build_stages(ds, default_config_path(), s)}
    assert "export_physics" in both and both["export_physics"].deps == ("fit", "reachable")
    assert both["closed_loop"].deps == ("export", "export_physics")
    s["export"]["source"] = "inverse"
    inv = {st.name: st for st in build_stages(ds, default_config_path(), s)}
    assert list(inv)[4:6] == ["inverse", "inverse_physics"]
    assert inv["export"].deps == ("fit", "inverse", "reachable")
    assert inv["export_physics"].deps == ("fit", "inverse_physics", "reachable")


def test_cli_errors(tmp_path):
    with pytest.raises(InputError, match="--dataset"):
        main(["--dataset", str(tmp_path / "none"), "--out", str(tmp_path / "run")])
    ds = tmp_path / "ds"
    ds.mkdir()
    (ds / "manifest.csv").write_text("trial_id\n")
    run = tmp_path / "run"
    run.mkdir()
    (run / "x").write_text("")
    with pytest.raises(InputError, match="--out.*--resume.*--force"):
        main(["--dataset", str(ds), "--out", str(run)])
    proc = subprocess.run([sys.executable, "-m", "learned.pipeline", "--dataset", str(tmp_path / "none"), "--out",
                           str(tmp_path / "r2")], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and proc.stderr.startswith("error: --dataset")


@pytest.mark.slow
def test_end_to_end_tiny(tiny_pipeline_run):
    """Every stage on a tiny rig dataset (1 epoch each, 3 x 3 grid); then --resume skips them all."""
    run, ds, wall, proc = tiny_pipeline_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    rep = json.loads((run / "report.json").read_text())
    names = [s["name"] for s in rep["stages"]]
    # the default knot source is the shooting solver: no inverse model trains, no physics-only table is made
    assert names == ["data", "fit", "residual", "reachable", "export", "firmware", "closed_loop"]
    assert all(isinstance(s["cpu_time_s"], float) and s["cpu_time_s"] >= 0 for s in rep["stages"])
    assert "CPU time" in (run / "report.html").read_text()
    for n in names:
        assert (run / n / STAGE_FILE).is_file()
    assert (run / "export" / "profiles.h").is_file() and (run / "firmware" / "profiles.h").is_file()
    cl = rep["closed_loop"]
    assert set(cl) == {"hybrid"}
    for name in ("hybrid",):
        for key in ("median_abs_domega_rad_s", "median_abs_dt_s", "p95_abs_domega_rad_s", "p95_abs_dt_s", "n_targets"):
            assert key in cl[name]["all"] and cl[name][key] == cl[name]["all"][key]
    html = (run / "report.html").read_text()
    assert "data:image/png;base64," in html and "<img" in html
    # the report says whether the fitted physics explains what it was fitted to (else it absorbs model error)
    assert isinstance(rep["model_adequacy"]["absorbs"], bool) and escape(rep["model_adequacy"]["summary"]) in html
    print(f"end-to-end tiny: {wall:.1f} s; " + ", ".join(f"{s['name']} {s['wall_time_s']:.1f}s" for s in rep["stages"]))
    # no timing assertion (machines are noisy): the wall time is printed and recorded in the notes
    # (issue 9's target is < 180 s; measured 115-145 s on the 2-core CPU)
    proc = subprocess.run([sys.executable, "-m", "learned.pipeline", "--dataset", str(ds), "--out", str(run),
                           "--preset", "tiny", "--no-progress", "--resume"], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert all(s["status"] == "skipped" for s in json.loads((run / "report.json").read_text())["stages"])


def test_export_options_from_settings():
    from learned.orchestration.stages import export_options

    assert export_options([]) == {"refine": False, "pwm_hz": None, "supply_v": None, "tolerances": (1.5, 3e-3)}
    o = export_options(["--refine", "--tol-omega", "2", "--pwm-hz", "50000"])
    assert o["refine"] and o["pwm_hz"] == 50000.0 and o["tolerances"] == (2.0, 3e-3)
    with pytest.raises(InputError, match="export.extra_args.*unknown argument '--grid'"):
        export_options(["--grid", "1"])
    with pytest.raises(InputError, match="--tol-t needs a value"):
        export_options(["--tol-t"])
    with pytest.raises(InputError, match="must be > 0"):
        export_options(["--supply-v", "-1"])


def test_quiet_honours_its_argument(capsys):
    from learned.orchestration.stages import _quiet

    with _quiet(True):
        print("to stderr")
    with _quiet(False):
        print("to stdout")
    out, err = capsys.readouterr()
    assert out == "to stdout\n" and err == "to stderr\n"
