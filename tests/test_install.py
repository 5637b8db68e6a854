"""A non-editable install works: the default configurations ship as package data.

Builds the project's wheel, installs it (without dependencies: those of this environment serve)
into a fresh folder, and runs a command from another working directory with only that folder on
the path: the defaults (`configs/catapult.yaml` and the learned tools' configs) come from the
package, and no file of the install points back into the checkout.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    base = tmp_path_factory.mktemp("install")
    src = base / "src"  # a copy, so that the build leaves nothing in the checkout
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "build", "*.egg-info")
    for name in ("sysid", "learned", "configs"):
        shutil.copytree(ROOT / name, src / name, symlinks=True, ignore=ignore)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    wheels = base / "wheels"
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                          str(wheels), str(src)], capture_output=True, text=True, cwd=base, timeout=600)
    if res.returncode != 0 and "No module named" in res.stderr:
        pytest.skip(f"cannot build a wheel here: {res.stderr.strip().splitlines()[-1]}")
    assert res.returncode == 0, res.stderr
    wheel = next(wheels.glob("*.whl"))
    target = base / "site"
    res = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    return wheel, target


def _run(target: Path, code: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(target)
    return subprocess.run([sys.executable, *code], capture_output=True, text=True, cwd=cwd, env=env, timeout=300)


def test_wheel_carries_the_default_configs(installed):
    wheel, _ = installed
    names = zipfile.ZipFile(wheel).namelist()
    for f in ("catapult.yaml", "residual.yaml", "inverse.yaml", "pipeline.yaml"):
        assert f"sysid/configs/{f}" in names


def test_installed_package_runs_from_elsewhere_on_its_own_configs(installed, tmp_path):
    _, target = installed
    probe = ("import sysid.model.params as p, learned._paths as lp; "
             "print(p.__file__); print(p.default_config_path()); print(lp.resolve_path('configs/residual.yaml')); "
             "print(p.load_params().leg.theta0)")
    res = _run(target, ["-c", probe], tmp_path)
    assert res.returncode == 0, res.stderr
    module, config, residual, theta0 = res.stdout.split()
    assert Path(module).is_relative_to(target)  # the installed copy, not the checkout
    assert Path(config).is_relative_to(target) and Path(residual).is_relative_to(target)
    assert float(theta0) == 0.246
    res = _run(target, ["-m", "sysid.simulate", "--model", "rotor", "--poly", "0.1", "2"], tmp_path)
    assert res.returncode == 0, res.stderr
    assert '"omega_launch_rad_s": 88.2' in res.stdout
