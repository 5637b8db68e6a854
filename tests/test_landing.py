"""Landing targets: (range, arrival time) as the full-stroke launch that lands there, solved and flown again."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from sysid import load_params
from sysid._cli import run_cli
from sysid.control.landing import launch_for_landing
from sysid.shoot import main as shoot_main
from sysid.solver.flight import fly

P = load_params()


def test_round_trip_launch_to_landing_to_launch():
    om = np.array([79.8, 88.0, 95.0, 99.0])
    tl = np.array([0.06, 0.1, 0.15, 0.2])
    f = fly(torch.tensor(om), torch.full((4,), 2.0, dtype=torch.float64), torch.tensor(tl), P)
    lt = launch_for_landing(f.range_m.numpy(), f.t_arrival_s.numpy(), P)
    assert lt.ok.all()
    np.testing.assert_allclose(lt.omega_rad_s, om, rtol=1e-8)
    np.testing.assert_allclose(lt.t_launch_s, tl, atol=1e-9)
    # without drag the same holds against the closed form
    g = fly(torch.tensor(om), torch.full((4,), 2.0, dtype=torch.float64), torch.tensor(tl), P, drag=False)
    lt = launch_for_landing(g.range_m.numpy(), g.t_arrival_s.numpy(), P, drag=False)
    np.testing.assert_allclose(lt.omega_rad_s, om, rtol=1e-8)


def test_unreachable_landings_say_why():
    lt = launch_for_landing([0.01, 100.0, 3.0], [1.0, 5.0, 0.3], P)
    assert not lt.ok.any() and np.isnan(lt.omega_rad_s).all()
    assert "within the drop of the release point" in lt.reasons[0]
    assert "needs more than 400 rad/s" in lt.reasons[1]
    assert "the flight alone takes 0.78" in lt.reasons[2]


def _shoot(argv, capsys):
    with pytest.raises(SystemExit) as e:
        run_cli(shoot_main, argv)
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


def test_cli_land_solves_and_flies_the_achieved_launch(capsys):
    code, out, err = _shoot(["--land", "3.0", "0.9", "--json", "--no-progress"], capsys)
    assert code == 0, err
    row = json.loads(out)
    assert row["converged"] and row["full_stroke"]
    assert row["landing_target"] == {"range_m": 3.0, "t_arrival_s": 0.9}
    assert abs(row["landing_error"]["range_m"]) < 5e-3 and abs(row["landing_error"]["t_arrival_s"]) < 1e-3
    # the flight is that of the achieved launch
    a = row["achieved"]
    f = fly(torch.tensor([a["omega_launch_rad_s"]]), torch.tensor([a["theta_launch_rad"]]),
            torch.tensor([a["t_launch_s"]]), P)
    assert row["flight"]["range_m"] == pytest.approx(float(f.range_m[0]), abs=1e-12)
    assert max(abs(k) for k in row["knots_N"]) <= 3.0 + 1e-9


def test_cli_unreachable_landing_is_reported_not_an_error(capsys):
    code, out, err = _shoot(["--land", "3.0", "0.3", "--json", "--no-progress"], capsys)
    assert code == 0 and err == ""
    row = json.loads(out)
    assert row["converged"] is False and "the flight alone takes" in row["reason"]


@pytest.mark.parametrize("argv, message", [
    (["--land", "-1", "0.9"], "--land: RANGE_M must be > 0 m"),
    (["--land", "3", "nan"], "--land: T_ARRIVAL_S must be"),
    (["--land", "3", "0.9", "--allow-fizzle"], "--land needs a full-stroke launch"),
])
def test_cli_bad_landing_input(argv, message, capsys):
    code, out, err = _shoot(argv + ["--no-progress"], capsys)
    assert code == 2 and out == "" and message in err and len(err.strip().splitlines()) == 1
