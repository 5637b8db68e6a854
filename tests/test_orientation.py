"""A recording the wrong way round is never silently misread: mirrored, marker-swapped, mis-scaled trials.

Each case transforms a bundled (synthetic) trial the way the mistake would and loads it: the loader
skips it with one reason naming the likely cause; the untouched trial and harmless transforms
(rotation, translation, another unit scale within range) load unchanged.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sysid.data.dataset import DatasetWarning, load_dataset, load_trial
from sysid.data.format import DatasetError
from sysid.data.orientation import check_orientation, marker_theta

ROOT = Path(__file__).resolve().parents[1]
TRIAL = ROOT / "datasets" / "virtual-rig-v1" / "trials" / "p03_t1.csv.gz"
XY = [(m, c) for m in ("pivot", "base", "arm") for c in "xy"]


def _write(df: pd.DataFrame, path: Path) -> Path:
    df.to_csv(path, index=False, float_format="%.6f")
    return path


def _native() -> pd.DataFrame:
    return pd.read_csv(TRIAL)


def mirror(df):
    out = df.copy()
    for m in ("pivot", "base", "arm"):
        out[f"{m}_y_mm"] = 500.0 - df[f"{m}_y_mm"]  # image coordinates: y down from the top edge
    return out


def swap(df):
    out = df.copy()
    for c in "xy":
        out[f"base_{c}_mm"], out[f"arm_{c}_mm"] = df[f"arm_{c}_mm"], df[f"base_{c}_mm"]
    return out


def metres(df):
    out = df.copy()
    for m, c in XY:
        out[f"{m}_{c}_mm"] = df[f"{m}_{c}_mm"] / 1000.0
    return out


def rotate(df, a=2.1):
    out = df.copy()
    ca, sa = np.cos(a), np.sin(a)
    for m in ("pivot", "base", "arm"):
        x, y = df[f"{m}_x_mm"], df[f"{m}_y_mm"]
        out[f"{m}_x_mm"], out[f"{m}_y_mm"] = ca * x - sa * y + 40.0, sa * x + ca * y - 75.0
    return out


@pytest.mark.parametrize("transform, message", [
    (mirror, "the leg angle decreases over the stroke"),
    (swap, "the leg angle decreases over the stroke"),
    (metres, "positions in metres (or another unit) labelled millimetres?"),
])
def test_wrong_way_round_is_refused_naming_the_cause(tmp_path, transform, message):
    path = _write(transform(_native()), tmp_path / "t.csv")
    with pytest.raises(DatasetError, match=message.replace("(", r"\(").replace(")", r"\)").replace("?", r"\?")) as e:
        load_trial(path, 6000)
    assert str(e.value).startswith(str(path)) and "\n" not in str(e.value)
    if transform is not metres:
        assert "mirrored recording" in str(e.value) and "swapped base/arm markers" in str(e.value)


def test_harmless_transforms_load_unchanged(tmp_path):
    base = load_trial(_write(_native(), tmp_path / "a.csv"), 6000)
    rot = load_trial(_write(rotate(_native()), tmp_path / "b.csv"), 6000)
    tracked = ~base.frames["interpolated"].to_numpy()  # gap filling (PCHIP per column) is not rotation-invariant
    np.testing.assert_allclose(marker_theta(rot.frames)[tracked], marker_theta(base.frames)[tracked], atol=1e-5)
    cm = _native()
    for m, c in XY:
        cm[f"{m}_{c}_mm"] = cm[f"{m}_{c}_mm"] * 0.1  # a 10x smaller rig (arm still over 2 mm)
    assert check_orientation(cm) is None


def test_the_loader_skips_a_mirrored_trial_with_a_warning(tmp_path):
    d = tmp_path / "ds"
    (d / "trials").mkdir(parents=True)
    man = pd.read_csv(ROOT / "datasets" / "virtual-rig-v1" / "manifest.csv", dtype=str, keep_default_na=False)
    man = man[man.trial_id.isin(["p03_t1", "p03_t2"])].copy()
    man["file"] = ["trials/p03_t1.csv", "trials/p03_t2.csv"]
    man.to_csv(d / "manifest.csv", index=False)
    _write(mirror(_native()), d / "trials" / "p03_t1.csv")
    _write(pd.read_csv(TRIAL.with_name("p03_t2.csv.gz")), d / "trials" / "p03_t2.csv")
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always", DatasetWarning)
        ds = load_dataset(d)
    assert [t.trial_id for t in ds.trials] == ["p03_t2"]
    assert [r.trial_id for r in ds.rejected] == ["p03_t1"]
    assert any("p03_t1.csv: skipped: the leg angle decreases" in str(x.message) for x in w)


def test_rest_angle_against_theta0():
    df = _native()
    assert check_orientation(df, theta0=0.246) is None
    msg = check_orientation(df, theta0=1.2)
    assert msg.startswith("the leg rests at 0.2") and "not near theta0 = 1.200 rad" in msg
    assert "mirrored" in check_orientation(df, theta0=-0.246)


def test_theta_column_mirrored():
    th = marker_theta(_native())
    ok = pd.DataFrame({"t_s": np.arange(th.size) / 6000, "theta_rad": th})
    assert check_orientation(ok) is None
    assert "decreases over the stroke" in check_orientation(ok.assign(theta_rad=-th))
