"""Residual-network checkpoints are self-contained (:mod:`learned.residual.checkpoint`).

The parameter set is stored in the checkpoint: deleting or editing the ``params.yaml`` the network
was trained on changes nothing in what the checkpoint predicts. A checkpoint of the older format
(only the path) loads from the file with a warning while the file exists, and fails with one line
naming the checkpoint and the file otherwise. Garbage, truncated and 1-byte files, and checkpoints
holding arbitrary objects (refused by ``weights_only=True``), give one line, never a traceback.
"""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from learned.residual.checkpoint import CheckpointWarning, load_checkpoint, read_checkpoint
from learned.residual.system import PHYSICS_KEY, ResidualSystem
from sysid import InputError
from sysid.model.params import load_params
from sysid.solver.simulator import simulate
from sysid.model.profiles import batch_profile
from sysid.synth import V1_PROFILES

ROOT = Path(__file__).resolve().parents[1]


def _params_file(path: Path, damping: float) -> Path:
    fitted = load_params().replace(**{"actuator.damping": damping})
    path.write_text("# fitted by python -m sysid.fit\n" + yaml.safe_dump(fitted.to_dict(), sort_keys=False))
    return path


def _system(physics: Path, **kw) -> ResidualSystem:
    torch.manual_seed(3)
    rs = ResidualSystem(physics=str(physics), hidden=[8], **kw)
    with torch.no_grad():
        torch.nn.init.normal_(rs.net.head.weight, std=0.5)
        rs.net.head.bias.fill_(0.2)                                    # a non-zero residual
    return rs


def _save(rs: ResidualSystem, path: Path, *, old_format: bool = False) -> Path:
    """What Lightning writes: state_dict, hyper_parameters, then the module's on_save_checkpoint hook."""
    ck = {"epoch": 0, "state_dict": rs.state_dict(), "hyper_parameters": dict(rs.hparams),
          "datamodule_hyper_parameters": {"physics": rs.hparams.physics, "dataset": "somewhere"}}
    if not old_format:
        rs.on_save_checkpoint(ck)
    torch.save(ck, path)
    return path


def _predict(rs: ResidualSystem) -> dict[str, np.ndarray]:
    prof = batch_profile([p.spec for p in V1_PROFILES[:3]])
    with torch.no_grad():
        r = simulate(rs.hybrid, rs.params, prof, throw=False)
    return {"omega": r.omega_launch.numpy(), "t": r.t_launch.numpy(), "theta": r.theta_launch.numpy()}


def _same(a: dict, b: dict) -> None:
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_checkpoint_stores_the_parameter_set_and_survives_its_file(tmp_path):
    physics = _params_file(tmp_path / "params.yaml", 6.0)
    rs = _system(physics)
    ckpt = _save(rs, tmp_path / "r.ckpt")
    assert read_checkpoint(ckpt)[PHYSICS_KEY] == rs.params.to_dict()
    expected = _predict(rs)
    assert np.isfinite(expected["omega"]).all()
    loaded, dm_hp = load_checkpoint(ckpt)
    _same(expected, _predict(loaded))
    assert dm_hp["dataset"] == "somewhere"
    # edited file: the checkpoint still means what it meant
    _params_file(physics, 9.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", CheckpointWarning)
        edited, _ = load_checkpoint(ckpt)
    assert float(edited.params.actuator.damping) == 6.0
    _same(expected, _predict(edited))
    # deleted file
    physics.unlink()
    gone, _ = load_checkpoint(ckpt)
    _same(expected, _predict(gone))
    assert gone.params.to_dict() == rs.params.to_dict()


def test_friction_law_override_is_stored(tmp_path):
    physics = _params_file(tmp_path / "params.yaml", 6.0)
    rs = _system(physics, friction_law="stribeck")
    ckpt = _save(rs, tmp_path / "r.ckpt")
    assert read_checkpoint(ckpt)[PHYSICS_KEY]["friction"]["law"] == "stribeck"
    physics.unlink()
    loaded, _ = load_checkpoint(ckpt)
    assert loaded.params.friction.law.name == "stribeck"
    _same(_predict(rs), _predict(loaded))


def test_old_checkpoint_loads_from_its_file_with_a_warning(tmp_path):
    physics = _params_file(tmp_path / "params.yaml", 6.0)
    rs = _system(physics)
    ckpt = _save(rs, tmp_path / "old.ckpt", old_format=True)
    with pytest.warns(CheckpointWarning, match=r"old\.ckpt.*old checkpoint.*params\.yaml"):
        loaded, _ = load_checkpoint(ckpt)
    _same(_predict(rs), _predict(loaded))


def test_old_checkpoint_without_its_file_fails_with_one_line(tmp_path):
    physics = _params_file(tmp_path / "params.yaml", 6.0)
    ckpt = _save(_system(physics), tmp_path / "old.ckpt", old_format=True)
    physics.unlink()
    with pytest.raises(InputError) as exc:
        load_checkpoint(ckpt)
    msg = str(exc.value)
    assert "\n" not in msg and str(ckpt) in msg and str(physics) in msg and "does not exist" in msg


@pytest.mark.parametrize("content", [b"x", b"not a checkpoint\n", b"PK\x03\x04garbage"])
def test_garbage_checkpoint_is_one_line(tmp_path, content):
    bad = tmp_path / "bad.ckpt"
    bad.write_bytes(content)
    with pytest.raises(InputError, match="weights_only=True") as exc:
        load_checkpoint(bad)
    assert "\n" not in str(exc.value) and str(bad) in str(exc.value)


def test_truncated_and_foreign_checkpoints_are_one_line(tmp_path):
    physics = _params_file(tmp_path / "params.yaml", 6.0)
    good = _save(_system(physics), tmp_path / "good.ckpt").read_bytes()
    cut = tmp_path / "cut.ckpt"
    cut.write_bytes(good[: len(good) // 2])
    with pytest.raises(InputError, match="weights_only=True"):
        load_checkpoint(cut)
    # an arbitrary object inside: weights_only refuses to unpickle it
    foreign = tmp_path / "foreign.ckpt"
    torch.save({"state_dict": {}, "hyper_parameters": {}, "obj": Path("x")}, foreign)
    with pytest.raises(InputError, match="weights_only=True"):
        load_checkpoint(foreign)
    plain = tmp_path / "plain.pt"
    torch.save({"a": torch.zeros(2)}, plain)
    with pytest.raises(InputError, match="not a Lightning checkpoint"):
        load_checkpoint(plain)
    other = tmp_path / "other.ckpt"
    torch.save({"state_dict": {}, "hyper_parameters": {"colour": 1}, PHYSICS_KEY: load_params().to_dict()}, other)
    with pytest.raises(InputError, match="not those of a ResidualSystem"):
        load_checkpoint(other)


@pytest.mark.parametrize("module, extra", [
    ("learned.evaluate", ["--dataset", str(ROOT / "datasets" / "virtual-rig-v2"), "--out", "OUT"]),
    ("learned.inverse", ["--target", "90", "0.1"]),
])
def test_one_byte_checkpoint_on_the_command_line(tmp_path, module, extra):
    bad = tmp_path / "one.ckpt"
    bad.write_bytes(b"\0")
    extra = [str(tmp_path / "out") if a == "OUT" else a for a in extra]
    r = subprocess.run([sys.executable, "-m", module, "--checkpoint", str(bad), *extra], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 2 and r.stdout == "", r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr
    assert str(bad) in r.stderr and not (tmp_path / "out").exists()


def test_every_torch_load_in_the_tree_is_weights_only():
    offenders = []
    for folder in ("sysid", "learned", "benchmarks", "scripts", "notebooks"):
        for f in (ROOT / folder).rglob("*.py"):
            for i, line in enumerate(f.read_text().splitlines(), 1):
                if "torch.load(" in line and "weights_only=True" not in line:
                    offenders.append(f"{f.relative_to(ROOT)}:{i}")
    assert not offenders, offenders
