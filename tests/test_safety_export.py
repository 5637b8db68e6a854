"""Safety of what reaches the hardware: the export's limits, and no stale pipeline report.

* The force limit and the driver values that set ``count_max`` come from the hardware's parameter
  file (``configs/catapult.yaml``), never from a checkpoint: a crafted inverse-model checkpoint
  whose stored ``actuator.f_max`` (or knot ``bounds``) is raised to 4.11 N (100 % duty of the
  default driver) is refused with one line naming the checkpoint and the key, and nothing is
  written; one whose stored driver values would allow 100 % duty exports a table whose every
  count stays within the hardware's ``count_max`` (186) and every force within 3 N.
* A pipeline run that fails at a later stage leaves no top-level report of an earlier run in
  place looking current.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from learned.deploy.calibration import calibrate
from learned.export import main as export_main
from sysid import load_params
from sysid._cli import run_cli

GRID = ["90", "90", "1", "0.12", "0.12", "1"]       # one target that the refined export keeps


@pytest.fixture(scope="module")
def inverse_ckpt(tmp_path_factory) -> tuple[Path, dict]:
    from learned.inversion.system import InverseSystem

    torch.manual_seed(0)
    d = tmp_path_factory.mktemp("safety")
    inv = InverseSystem(box=[88.0, 104.0, 0.08, 0.14], hidden=[8], reach_hidden=[4])
    with torch.no_grad():               # an untrained head: deem every target reachable (the refinement decides)
        inv.reach.mlp[2].bias.fill_(5.0)
    ck = {"epoch": 0, "state_dict": inv.state_dict(), "hyper_parameters": dict(inv.hparams)}
    torch.save(ck, d / "inv.ckpt")
    return d / "inv.ckpt", ck


def _crafted(ck: dict, path: Path, *, physics: dict | None = None, bounds=None) -> Path:
    hp = dict(ck["hyper_parameters"])
    pp = {g: dict(v) for g, v in hp["physics_params"].items()}
    for key, value in (physics or {}).items():
        group, name = key.split(".")
        pp[group][name] = value
    hp["physics_params"] = pp
    if bounds is not None:
        hp["bounds"] = list(bounds)
    torch.save({**ck, "hyper_parameters": hp}, path)
    return path


def _run(argv, capsys) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exc:
        run_cli(export_main, argv)
    out, err = capsys.readouterr()
    return exc.value.code, out, err


@pytest.mark.parametrize("physics, bounds, key", [
    ({"actuator.f_max": 4.11}, [-4.11, 4.11], "actuator.f_max"),     # what the checkpoint's own training would store
    ({"actuator.f_max": 4.11}, None, "actuator.f_max"),
    (None, [-4.11, 4.11], "bounds"),                                 # the network's output box alone
])
def test_checkpoint_over_the_hardware_limit_is_refused(inverse_ckpt, tmp_path, capsys, physics, bounds, key):
    bad = _crafted(inverse_ckpt[1], tmp_path / "over.ckpt", physics=physics, bounds=bounds)
    out = tmp_path / "export"
    code, stdout, err = _run(["--checkpoint", str(bad), "--grid", *GRID, "--refine", "--out", str(out),
                              "--no-progress"], capsys)
    assert code == 2 and stdout == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err
    assert str(bad) in lines[0] and key in lines[0] and "4.11" in lines[0] and "3 N" in lines[0]
    assert not out.exists()


def test_hardware_limits_come_from_the_hardware_file(inverse_ckpt, tmp_path, capsys):
    """Driver values in a checkpoint that would map 3 N to 100 % duty are ignored: the table obeys configs/catapult.yaml."""
    hw = calibrate(load_params())
    assert hw.count_max == 186 and hw.pwm_top == 255
    # 2 V into 100 ohm: 0.05 N at full duty, so count_max would be TOP (255): 100 % duty = 4.11 N on the real rig
    crafted = _crafted(inverse_ckpt[1], tmp_path / "driver.ckpt",
                       physics={"driver.resistance": 100.0, "driver.supply_voltage": 2.0})
    out = tmp_path / "export"
    code, stdout, err = _run(["--checkpoint", str(crafted), "--grid", *GRID, "--refine", "--out", str(out),
                              "--no-progress"], capsys)
    assert code == 0, err
    doc = json.loads((out / "profiles.json").read_text())
    assert doc["count_max"] == hw.count_max and doc["pwm_top"] == hw.pwm_top
    assert doc["newtons_per_count"] == pytest.approx(hw.newtons_per_count, rel=1e-15)
    assert doc["calibration"]["resistance"] == 4.5 and doc["calibration"]["supply_voltage"] == 7.4
    assert doc["profiles"], "the refined export keeps its target"
    f_max = float(load_params().actuator.f_max)
    for pr in doc["profiles"]:
        assert max(abs(c) for c in pr["knots_counts"]) <= hw.count_max
        assert max(abs(v) for v in pr["knots_N"]) <= f_max
    header = (out / "profiles.h").read_text()
    assert f"#define PROFILES_COUNT_MAX {hw.count_max}" in header


# ----------------------------------------------------------------------------- the pipeline's report
def _stages(fail_at: str | None):
    from learned.orchestration.engine import Stage

    def make(name):
        def run(ctx):
            (ctx.out / "out.txt").write_text(name)
            if name == fail_at:
                raise RuntimeError(f"{name} failed mid-way")
            return {"ok": True}
        return run
    return [Stage("first", make("first")), Stage("second", make("second"), ("first",))]


def test_a_failed_stage_leaves_no_current_looking_report(tmp_path, monkeypatch, capsys):
    import learned.pipeline as lp

    ds = tmp_path / "ds"
    ds.mkdir()
    (ds / "manifest.csv").write_text("trial_id\n")
    run = tmp_path / "run"
    argv = ["--dataset", str(ds), "--out", str(run), "--no-progress"]
    monkeypatch.setattr("learned.orchestration.stages.build_stages", lambda dataset, config, settings: _stages(None))
    assert lp.main(argv) == 0
    first_json = (run / "report.json").read_text()
    assert json.loads(first_json)["stages"][1]["status"] == "ran"
    assert "<title>catapult pipeline report</title>" in (run / "report.html").read_text()
    (run / "notes.json").write_text("{}")                             # not the pipeline's: never touched
    # a later run whose second stage crashes
    monkeypatch.setattr("learned.orchestration.stages.build_stages", lambda dataset, config, settings: _stages("second"))
    with pytest.raises(RuntimeError, match="mid-way"):
        lp.main([*argv, "--force"])
    assert not (run / "report.json").exists() and not (run / "report.html").exists()
    assert (run / "report.stale.json").read_text() == first_json     # kept for reference, marked stale
    assert (run / "report.stale.html").is_file()
    assert (run / "notes.json").read_text() == "{}"
    # a report.json the pipeline did not write stays where it is
    (run / "report.json").write_text('{"mine": 1}\n')
    with pytest.raises(RuntimeError):
        lp.main([*argv, "--force"])
    assert (run / "report.json").read_text() == '{"mine": 1}\n'
    # a successful run writes a current report again
    monkeypatch.setattr("learned.orchestration.stages.build_stages", lambda dataset, config, settings: _stages(None))
    (run / "report.json").unlink()
    assert lp.main([*argv, "--resume"]) == 0
    assert json.loads((run / "report.json").read_text())["stages"][0]["name"] == "first"
    capsys.readouterr()
