"""The reproduction report's figures (:mod:`sysid.plotting.reproduction`) on tiny inputs: what they draw."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import sysid
from sysid.model.profiles import PolyDecay
from sysid.plotting import reproduction as rp
from sysid.solver.flight import fly
from sysid.solver.simulator import simulate


# ----------------------------------------------------------------------------- box coverage
@pytest.mark.parametrize("band, expected", [
    (([0.0, 0.2], [60.0, 60.0], [120.0, 120.0]), 1.0),        # covers the whole box
    (([0.1, 0.2], [80.0, 80.0], [100.0, 100.0]), 0.25),       # half the width, half the height
    (([0.0, 0.2], [120.0, 120.0], [130.0, 130.0]), 0.0),      # above the box
    (([0.3, 0.4], [80.0, 80.0], [100.0, 100.0]), 0.0),        # after the box
    (([0.0, 0.2], [70.0, 70.0], [70.0, 110.0]), 0.5),         # a triangle: upper edge rising over the box
])
def test_box_coverage_is_the_covered_fraction_of_the_box(band, expected):
    assert rp.box_coverage(*band, rp.PAPER_BOX) == pytest.approx(expected, abs=1e-3)


def test_box_coverage_rejects_a_malformed_band():
    with pytest.raises(sysid.InputError, match="same length"):
        rp.box_coverage([0.0, 0.1], [80.0], [90.0, 95.0])
    with pytest.raises(sysid.InputError, match="increasing"):
        rp.box_coverage([0.1, 0.0], [80.0, 80.0], [90.0, 90.0])
    with pytest.raises(sysid.InputError, match="empty box"):
        rp.box_coverage([0.0, 0.1], [80.0, 80.0], [90.0, 90.0], (110.0, 70.0, 0.0, 0.2))


def test_target_box_figure_fills_the_reachable_part_and_hatches_the_box():
    band = (np.array([0.05, 0.1, 0.25]), np.array([90.0, 80.0, 80.0]), np.array([90.0, 99.0, 99.0]))
    fizzle = (np.array([0.05, 0.1, 0.15]), np.array([3.0, np.nan, 4.0]), np.array([12.0, np.nan, 13.0]))
    fig = rp.target_box_figure(band, fizzle, families={"fam": (np.array([0.1, np.nan]), np.array([85.0, 90.0]))})
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    cov = 100 * rp.box_coverage(*band)
    assert any(f"({cov:.1f} %)" in t for t in labels)
    assert any("fizzle branch" in t and "3.0-13.0 rad/s" in t for t in labels)
    assert any(p.get_hatch() == "////" for p in ax.patches)
    fam = [ln for ln in ax.lines if ln.get_label() == "fam"][0]
    assert fam.get_xdata().tolist() == [0.1]          # the NaN launch is left out
    assert ax.get_xlim()[0] <= 0.0 and ax.get_xlim()[1] >= 0.25


# ----------------------------------------------------------------------------- profiles (Fig. 4 c/f)
def test_profiles_figure_overlays_the_runs_of_each_model(params):
    prof = PolyDecay(torch.tensor([5.0, 5.0]), torch.tensor([0.05, 0.15]), torch.tensor([2.0, 2.0]))
    with torch.no_grad():
        r = simulate(sysid.SimpleModel(), params, prof, dense=True, throw=False)
    runs = rp.runs_from_result(r, ["fast", "slow"])
    assert [ru.label for ru in runs] == ["fast", "slow"]
    for i, ru in enumerate(runs):
        assert ru.t_launch == pytest.approx(float(r.t_launch[i]))
        assert ru.t[-1] <= ru.t_launch + 1e-12            # nothing after the launch is drawn
        assert ru.theta.shape == ru.t.shape == ru.command.shape == ru.theta_dot.shape
    assert runs[1].t_launch > runs[0].t_launch            # the longer decay releases the leg later
    fig = rp.profiles_figure({"A": runs, "B": runs[:1]}, float(params.extensor.theta_k))
    axes = np.array(fig.axes).reshape(3, 2)
    assert len(axes[0, 0].lines) == 2 + 1                 # two commands and the zero line
    assert len(axes[0, 1].lines) == 1 + 1
    om_labels = [t.get_text() for t in axes[2, 0].get_legend().get_texts()]
    assert om_labels[1] == f"launch {runs[1].t_launch * 1e3:.1f} ms, {runs[1].omega_launch:.1f} rad/s"
    dots = [ln for ln in axes[2, 0].lines if ln.get_marker() == "o"]
    assert sorted(float(d.get_ydata()[0]) for d in dots) == pytest.approx(sorted(ru.omega_launch for ru in runs))
    with pytest.raises(sysid.InputError, match="labels"):
        rp.runs_from_result(r, ["only one"])
    with pytest.raises(sysid.InputError, match="no panels"):
        rp.profiles_figure({}, 2.0)


def test_families_figure_draws_every_launch_and_the_launch_time_histograms():
    fams = {"wide": (np.array([[0.04, 0.10], [0.16, np.nan]]), np.array([[110.0, 120.0], [130.0, np.nan]])),
            "clustered": (np.array([0.0350, 0.0355, 0.0360]), np.array([118.0, 124.0, 130.0]))}
    fig = rp.families_figure(fams)
    ax, axh = fig.axes
    pts = [ln for ln in ax.lines if ln.get_marker() == "o"]
    assert [len(ln.get_xdata()) for ln in pts] == [3, 3]
    assert "t 40.0-160.0 ms, omega 110.0-130.0 rad/s" in pts[0].get_label()
    heights = [sum(p.get_height() for p in c) for c in axh.containers]
    assert heights == [3, 3]                              # one count per launch, NaN left out
    tallest = [max(p.get_height() for p in c) for c in axh.containers]
    assert tallest == [1, 3]                              # the clustered family is one bar


# ----------------------------------------------------------------------------- flights (Fig. 7)
def test_flights_figure_ends_each_path_on_the_landing_plane(params):
    om = torch.tensor([80.0, 99.0, math.nan])
    th = torch.full((3,), float(params.extensor.theta_k))
    tl = torch.tensor([0.05, 0.15, 0.1])
    f = fly(om, th, tl, params, drag=False, trajectory=True)
    paths = rp.paths_from_flight(f, tl.tolist(), ["slow", "fast", "none"])
    assert [p.label for p in paths] == ["slow", "fast"]   # the row without a launch is left out
    for i, p in enumerate(paths):
        assert p.xy[-1, 0] == pytest.approx(float(f.range_m[i]), abs=1e-9)
        assert p.xy[-1, 1] == pytest.approx(float(params.launcher.landing_height), abs=1e-9)
        assert p.t[-1] == pytest.approx(float(f.flight_time_s[i]), abs=1e-12)
    assert paths[1].range_m > paths[0].range_m
    ref = rp.paths_from_flight(f, tl.tolist(), ["ref", "x", "y"], style="--")[:1]
    fig = rp.flights_figure(paths + ref, landing_height=0.0, pivot_height=0.1)
    ax, axt = fig.axes
    drawn = [ln for ln in ax.lines if ln.get_linestyle() in ("-", "--") and len(ln.get_xdata()) > 2]
    assert len(drawn) == 3
    assert drawn[2].get_color() == "0.45"                 # the reference path is grey
    assert f"fast: {paths[1].range_m:.2f} m at {paths[1].t_arrival_s:.3f} s" in [ln.get_label() for ln in drawn]
    in_time = [ln for ln in axt.lines if len(ln.get_xdata()) > 2]
    assert float(in_time[1].get_xdata()[0]) == pytest.approx(0.15)   # time from the command start
    assert float(in_time[1].get_xdata()[-1]) == pytest.approx(paths[1].t_arrival_s)
    with pytest.raises(sysid.InputError, match="trajectory"):
        rp.paths_from_flight(fly(om, th, tl, params, drag=False), tl.tolist(), ["a", "b", "c"])
    with pytest.raises(sysid.InputError, match="no flights"):
        rp.flights_figure([])
