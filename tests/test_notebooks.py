"""The notebooks (notebooks/*.py, jupytext percent format) run in QUICK mode and match their .ipynb."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"

pytestmark = pytest.mark.notebooks

FIGURES = {
    "model_error_regimes": ("error_vs_launch_speed.png", "error_vs_rotor_speed_tension.png",
                            "residual_vs_rotor_velocity.png"),
}


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_notebook_runs_quick(name, tmp_path):
    """The jupytext source runs to the end in QUICK mode (Agg backend, a tmp working dir) and draws its figures."""
    out = tmp_path / "out"
    env = {**os.environ, "NOTEBOOK_QUICK": "1", "MPLBACKEND": "Agg", "NOTEBOOK_OUT": str(out),
           "PYTHONWARNINGS": "ignore", "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    env.pop("RESIDUAL_CKPT", None)
    r = subprocess.run([sys.executable, str(NOTEBOOKS / f"{name}.py")], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=170, check=False)
    assert r.returncode == 0, (r.stdout[-2000:], r.stderr[-3000:])
    for fig in FIGURES[name]:
        f = out / "figures" / fig
        assert f.is_file() and f.stat().st_size > 1000, f"{fig} was not written"
    assert "synthetic" in r.stdout      # the bundled dataset is labelled as synthetic
    assert "truth.json" not in r.stdout


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_ipynb_in_sync_with_source(name):
    """The committed .ipynb holds the same cells (kind and source) as the jupytext .py."""
    jupytext = pytest.importorskip("jupytext")
    py = jupytext.read(NOTEBOOKS / f"{name}.py")
    nb = jupytext.read(NOTEBOOKS / f"{name}.ipynb")
    cells = lambda n: [(c.cell_type, c.source.strip()) for c in n.cells]  # noqa: E731
    assert cells(nb) == cells(py), f"notebooks/{name}.ipynb is out of date: run jupytext --sync notebooks/{name}.py"


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_notebook_never_reads_truth(name):
    """No analysis reads the generator's truth (datasets/*/truth.json)."""
    assert "truth.json\"" not in (NOTEBOOKS / f"{name}.py").read_text()
    assert "truth.json'" not in (NOTEBOOKS / f"{name}.py").read_text()
