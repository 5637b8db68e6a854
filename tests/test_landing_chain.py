"""Landing targets through the whole chain: the landing map, the reachable set's landing form, a
landing-keyed table, its header, the firmware's ``L`` command in simavr and ``learned.play --land``.

The solves are small on purpose (three landing targets for the map, two for the export): the
physics checked is that a landing inside the set is hit, re-simulated and flown again, within
1 cm and 1 ms, that a landing beyond the fastest full stroke (~3.7 m at the defaults) is reported
unreachable, and that a request for a landing plays, bit for bit, the profile of the nearest
entry of the table.
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
import torch

from sysid import load_params, make_model
from sysid._cli import run_cli
from sysid.control.evaluation import evaluate_knots
from sysid.control.landing import launch_for_landing
from sysid.control.landing_map import landing_set
from sysid.control.reachable import ReachableSet
from sysid.shoot import main as shoot_main
from sysid.solver.flight import fly

from learned.deploy import board as bd
from learned.deploy.firmware_model import nearest_landing_index
from learned.deploy.table_format import ProfileTable, parse_header, quantized, render_header

import test_firmware
from test_firmware import check_playback, small_table

fw = test_firmware.fw   # the session's firmware builder (a fixture)

P = load_params()
THETA_K = float(P.extensor.theta_k)


def _run(main, argv, capsys):
    with pytest.raises(SystemExit) as e:
        run_cli(main, argv)
    out = capsys.readouterr()
    return e.value.code, out.out, out.err


def _flown(knots: np.ndarray, model_name: str = "rotor") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Knots ``(N, K)`` re-simulated (python -m sysid.simulate's settings) and flown: range, arrival, full stroke."""
    ev = evaluate_knots(make_model(model_name), P, torch.as_tensor(knots, dtype=torch.float64), 0.005)
    f = fly(ev.omega, ev.theta, ev.t, P)
    full = ev.launched.numpy() & (ev.theta.numpy() >= THETA_K - 1e-9)
    return f.range_m.numpy(), f.t_arrival_s.numpy(), full


# ============================================================ the landing map (sysid.shoot --land-grid)
@pytest.fixture(scope="module")
def land_map(tmp_path_factory):
    """``--land-grid 2.7 3.9 3 0.95 0.95 1``: 2.7 m and 3.3 m inside the set, 3.9 m beyond it."""
    out = tmp_path_factory.mktemp("landmap")
    with pytest.raises(SystemExit) as e:
        run_cli(shoot_main, ["--land-grid", "2.7", "3.9", "3", "0.95", "0.95", "1", "--out", str(out),
                             "--reachable", "off", "--restarts", "0", "--no-progress", "--json"])
    assert e.value.code == 0
    return out


def test_land_grid_hits_the_landings_inside_the_set_within_1_cm_and_1_ms(land_map):
    rows = list(csv.DictReader((land_map / "targets.csv").open()))
    assert [float(r["target_range_m"]) for r in rows] == [2.7, 3.3, 3.9]
    inside = rows[:2]
    assert all(r["converged"] == "true" and r["full_stroke"] == "true" for r in inside)
    knots = np.array([[float(r[k]) for k in r if k.startswith("knot_")] for r in inside])
    assert np.abs(knots).max() <= float(P.actuator.f_max) + 1e-12
    # re-simulated from the written knots and flown again: the landing is the target's
    rng, ta, full = _flown(knots)
    assert full.all()
    np.testing.assert_allclose(rng, [2.7, 3.3], atol=0.01)
    np.testing.assert_allclose(ta, [0.95, 0.95], atol=1e-3)
    np.testing.assert_allclose(rng, [float(r["range_m"]) for r in inside], atol=1e-9)
    summary = json.loads((land_map / "summary.json").read_text())
    assert summary["tolerance"]["range_m"] == 0.01 and summary["tolerance"]["t_arrival_s"] == 1e-3
    assert summary["n_targets"] == 3 and summary["n_converged"] == 2
    assert sorted(p.name for p in land_map.iterdir()) == ["summary.json", "targets.csv", "targets.png"]


def test_a_landing_beyond_the_fastest_full_stroke_is_reported_unreachable(land_map):
    far = list(csv.DictReader((land_map / "targets.csv").open()))[2]
    assert far["converged"] == "false" and far["reason"].startswith("not reached: closest landing")
    # the launch target exists (a faster ball would get there) but no knots give it: the closest
    # landing is that of the fastest full stroke, short of 3.7 m
    assert float(far["launch_omega_rad_s"]) > 99.5
    assert 3.6 < float(far["range_m"]) < 3.7


@pytest.mark.parametrize("argv, message", [
    (["--land-grid", "0", "3", "2", "0.9", "1", "2", "--out", "X"], "--land-grid: R_LO must be > 0 m"),
    (["--land-grid", "3", "2", "2", "0.9", "1", "2", "--out", "X"], "--land-grid: R_HI must be >= R_LO"),
    (["--land-grid", "2", "3", "x", "0.9", "1", "2", "--out", "X"], "--land-grid: NR must be an integer"),
    (["--land-grid", "2", "3", "2", "0.9", "1", "2"], "--land-grid needs --out DIR"),
    (["--land-grid", "2", "3", "2", "0.9", "1", "2", "--out", "X", "--allow-fizzle"], "--land-grid needs a full-stroke"),
])
def test_land_grid_bad_input_is_one_line(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = _run(shoot_main, argv + ["--no-progress"], capsys)
    assert code == 2 and out == "" and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "X").exists()


# ============================================================ the reachable set in landing form
def _box_set(w_lo: float, w_hi: float, t0: float, t1: float, model: str) -> ReachableSet:
    """A reachable set whose full-stroke band is ``[w_lo, w_hi]`` from ``t0`` to ``t1`` (a box)."""
    t = np.linspace(t0 + 1e-3, t1 - 1e-3, 5)
    nan, zero = np.full(t.size, np.nan), np.zeros(t.size)
    return ReachableSet(t=t, omega_min=np.full(t.size, w_lo), omega_max=np.full(t.size, w_hi), t_at_min=t, t_at_max=t,
                        knots_min=np.zeros((t.size, 3)), knots_max=np.zeros((t.size, 3)), gain_min=zero, gain_max=zero,
                        active_min=zero, active_max=zero, tension_min_at_max=zero + 1.0, t_fastest=t0, omega_fastest=w_hi,
                        t_latest=t1, omega_latest=w_lo, fizzle_min=nan, fizzle_max=nan, knot_dt=0.005,
                        library={}, wall_time_s=0.0, n_simulations=0, info={"model": model})


def test_landing_form_is_the_flown_image_of_the_launch_set():
    # the rotordynamics model's band at the defaults (79.8-99.0 rad/s) and the simple model's (118.5-130.2 rad/s)
    rotor = _box_set(79.8, 99.0, 0.042, 0.287, "rotor").landing_form(P)
    simple = landing_set(_box_set(118.5, 130.2, 0.032, 0.040, "simple"), P)
    ends = fly(torch.tensor([79.8, 99.0, 118.5, 130.2]), torch.full((4,), THETA_K, dtype=torch.float64),
               torch.zeros(4, dtype=torch.float64), P)
    s = rotor.summary()
    assert s["range_min_m"] == pytest.approx(float(ends.range_m[0]), abs=1e-9)
    assert s["range_max_m"] == pytest.approx(float(ends.range_m[1]), abs=1e-9)
    assert 3.6 < s["range_max_m"] < 3.7       # the fastest full stroke: ~3.7 m
    # the earliest arrival: the slowest ball of the earliest launch time on the omega_min side
    assert s["t_arrival_min_s"] == pytest.approx(0.043 + float(ends.flight_time_s[0]), abs=1e-9)
    assert simple.summary()["range_max_m"] == pytest.approx(float(ends.range_m[3]), abs=1e-9)
    # the table inversion agrees with the Newton solve of launch_for_landing; the far side is omega_max's
    probe_r, probe_t = np.array([2.5, 3.0, 3.6]), np.array([0.9, 0.95, 1.0])
    lt = launch_for_landing(probe_r, probe_t, P)
    om, tl = rotor.launch_of(probe_r, probe_t)
    np.testing.assert_allclose(om, lt.omega_rad_s, atol=1e-5)
    np.testing.assert_allclose(tl, lt.t_launch_s, atol=1e-7)
    assert rotor.range_m[rotor.side > 0].max() == s["range_max_m"] and rotor.range_m[rotor.side < 0].min() == s["range_min_m"]
    # membership: inside, beyond the fastest full stroke, too early to arrive, shorter than the slowest
    got = rotor.contains([3.0, 3.8, 3.0, 2.0], [0.95, 1.0, 0.80, 0.95])
    assert got.tolist() == [True, False, False, False]
    r_max, t_mid = float(ends.range_m[1]), 0.15 + float(ends.flight_time_s[1])
    assert rotor.contains([r_max - 1e-4, r_max + 1e-4], [t_mid, t_mid]).tolist() == [True, False]
    ta_simple = 0.036 + float(launch_for_landing([5.5], [5.0], P).flight_time_s[0])   # launched at 36 ms
    assert simple.contains(5.5, ta_simple).item() and not rotor.contains(5.5, ta_simple).item()
    assert not simple.contains(5.5, ta_simple + 0.01).item()                        # launched at 46 ms: too late
    assert rotor.area() > 0 and rotor.csv_text().splitlines()[0] == "side,t_launch_s,omega_rad_s,t_arrival_s,range_m"
    from sysid.plotting.landing import landing_set_figure

    fig = landing_set_figure({"rotor model": rotor, "simple model": simple})
    assert len(fig.axes) == 1 and len(fig.axes[0].patches) == 2


def test_landing_map_writes_the_landing_form(tmp_path):
    """A LandingMap with its landing set writes the files of --grid (the solve itself is tested above)."""
    from sysid.control.landing import LandingResult, LaunchTargets
    from sysid.control.landing_map import LandingMap

    rs = _box_set(79.8, 99.0, 0.042, 0.287, "rotor")
    land = rs.landing_form(P)
    tg = np.array([[3.0, 0.95], [3.9, 0.95]])
    nan2 = np.full(2, np.nan)
    res = LandingResult(landing_targets=tg, launch=LaunchTargets(nan2, nan2, nan2, ("x", "y")), shooting=None,
                        rows=np.zeros(0, dtype=int), knots=np.full((2, 41), np.nan), range_m=nan2, t_arrival_s=nan2,
                        converged=np.zeros(2, dtype=bool), reasons=("x", "y"),
                        tolerances={"range_m": 0.01, "t_arrival_s": 1e-3, "omega_rad_s": 0.06, "t_launch_s": 5e-4},
                        wall_time_s=0.0)
    lm = LandingMap(model=make_model("rotor"), params=P, result=res, grid={"range_m": [3.0, 3.9, 2]},
                    reachable_set=rs, landing=land, reachable=land.contains(tg[:, 0], tg[:, 1]),
                    families={"rotor model": (np.array([0.9]), np.array([3.0]))})
    summary = lm.summary()
    assert lm.reachable.tolist() == [True, False] and summary["n_reachable"] == 1
    assert summary["landing_set"]["range_max_m"] == pytest.approx(land.summary()["range_max_m"])
    names = lm.write(tmp_path, summary)
    assert sorted(names) == sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["targets.csv", "targets.png", "reachable.csv", "reachable.png", "summary.json"])
    assert json.loads((tmp_path / "summary.json").read_text())["n_targets"] == 2


# ============================================================ landing-keyed tables
def landing_table(**kw) -> ProfileTable:
    """The firmware tests' small table keyed by three landing targets."""
    args = dict(key="landing", target_range_m=np.array([2.8, 3.2, 3.0]), target_t_arrival_s=np.array([0.9, 0.9, 1.05]),
                grid_range_m=np.array([2.8, 3.0, 3.2]), grid_t_arrival_s=np.array([0.9, 1.05]))
    args.update(kw)
    return small_table(**args)


def test_landing_table_header_round_trip_and_checks():
    t = landing_table()
    text = render_header(t)
    assert "#define PROFILES_KEY 1" in text and "PROFILES_TARGET_T_ARRIVAL_10US" in text
    back = parse_header(text)
    assert back == quantized(t) and back.key == "landing"
    np.testing.assert_array_equal(back.target_t_arrival_s, [0.9, 0.9, 1.05])
    # a launch-keyed header says so; one from before the key reads as launch
    plain = render_header(small_table())
    assert "#define PROFILES_KEY 0" in plain
    old = "\n".join(line for line in plain.splitlines() if not line.startswith("#define PROFILES_KEY")) + "\n"
    assert parse_header(old).key == "launch"
    for kw, message in [({"target_range_m": None}, "target_range_m: required by a landing-keyed table"),
                        ({"target_t_arrival_s": np.array([0.9, 0.9, 10.5])}, "arrival time must be in 0..9.99999 s"),
                        ({"target_range_m": np.array([2.8, 70.0, 3.0])}, "range must be in 0..65.535 m"),
                        ({"key": "apex"}, "key: must be one of launch, landing")]:
        with pytest.raises(Exception, match=message):
            landing_table(**kw)
    with pytest.raises(Exception, match="grid_range_m: not allowed in a launch-keyed table"):
        small_table(grid_range_m=np.array([1.0]))


def test_firmware_plays_the_nearest_landing_entry_bit_exact(fw):
    t = landing_table()
    b = fw.build("landing", render_header(t))
    flash, ram = fw.sizes["landing"]
    assert flash <= 32256 - 2048 and ram <= 512
    # (range mm, arrival 10 us): 1 cm weighs as 1 ms
    asks = [(3000, 90000), (3190, 101000), (2700, 0), (3000, 104000)]
    want = [nearest_landing_index(t, r, a) for r, a in asks]
    assert want == [0, 2, 0, 2]   # 3000 mm at 0.9 s: 2.8 m and 3.2 m are 20 cm off: the lower index wins
    trace = fw.run(b.elf, 250, [(8, "?"), (10, f"L {asks[1][0]} {asks[1][1]}")])
    assert trace.lines()[1].endswith(" key=landing")
    assert trace.lines()[2:] == ["play 2", "done 2"]
    check_playback(trace, t, 2)
    for (r, a), i in zip(asks[2:], want[2:]):
        assert fw.run(b.elf, 14, [(8, f"L {r} {a}")]).lines()[1] == f"play {i}"
    bad = fw.run(b.elf, 30, [(8, "L 1"), (11, "L -1 5"), (14, "L 70000 5"), (17, "L 10 1234567")])
    assert all(line.startswith("err L") for line in bad.lines()[1:3]) and len(bad.lines()) == 5
    assert np.all(bad.writes[:, 1] == 0)
    # 256 landing-keyed int16 profiles (21 KB of counts, 1.5 KB of landing targets) still fit the Uno
    big = test_firmware.big_table(186)
    big = ProfileTable(**{**{f: getattr(big, f) for f in ("counts", "knot_dt_s", "pwm_hz", "pwm_top", "count_max",
                                                          "newtons_per_count", "model_hash", "target_omega_rad_s",
                                                          "target_t_launch_s", "grid_omega_rad_s", "grid_t_launch_s")},
                          "key": "landing", "target_range_m": np.linspace(2.4, 3.6, 256),
                          "target_t_arrival_s": np.linspace(0.75, 1.1, 256), "grid_range_m": np.linspace(2.4, 3.6, 16),
                          "grid_t_arrival_s": np.linspace(0.75, 1.1, 16)})
    fw.build("big_landing", render_header(big))
    flash_big, ram_big = fw.sizes["big_landing"]
    assert flash_big <= 32256 - 2048 and ram_big <= 512, (flash_big, ram_big)
    # a launch-keyed table refuses the landing request
    plain = fw.build("plain_for_L", render_header(small_table()))
    tr = fw.run(plain.elf, 30, [(8, "L 3000 90000")])
    assert tr.lines()[1] == "err L: the table is keyed by launch targets (use n)"


# ============================================================ learned.export --land-grid -> firmware -> play
@pytest.fixture(scope="module")
def landing_export(tmp_path_factory):
    from learned.export import main as export_main

    out = tmp_path_factory.mktemp("landexport") / "export"
    with pytest.raises(SystemExit) as e:
        run_cli(export_main, ["--shoot-grid", "--land-grid", "2.9", "3.1", "2", "0.95", "0.95", "1", "--no-progress",
                              "--out", str(out)])
    assert e.value.code == 0
    return out


def test_export_keys_the_table_by_landing_targets_within_the_hardware_limits(landing_export):
    ex = bd.ExportedTable.load(landing_export)
    t, doc = ex.table, json.loads((landing_export / "profiles.json").read_text())
    assert t.key == "landing" and doc["key"] == "landing" and t.n_profiles == 2 and doc["left_out"] == []
    assert t.target_range_m.tolist() == [2.9, 3.1] and t.target_t_arrival_s.tolist() == [0.95, 0.95]
    assert np.abs(t.counts).max() <= t.count_max <= t.pwm_top
    assert float(np.abs(t.counts).max()) * t.newtons_per_count <= float(P.actuator.f_max) + 1e-12
    # the quantised knots the board plays, re-simulated and flown, land within the export's tolerances
    rng, ta, full = _flown(t.counts * t.newtons_per_count)
    assert full.all()
    np.testing.assert_allclose(rng, [2.9, 3.1], atol=0.01)
    np.testing.assert_allclose(ta, [0.95, 0.95], atol=1e-3)
    assert [p["predicted_landing"]["range_m"] for p in doc["profiles"]] == pytest.approx(rng.tolist(), abs=1e-9)
    assert "grid (landing targets)" in (landing_export / "report.txt").read_text()


def test_exported_landing_table_round_trips_through_the_firmware(fw, landing_export):
    ex = bd.ExportedTable.load(landing_export)
    b = fw.build("exported_landing", (landing_export / "profiles.h").read_text())
    r, a = bd.landing_units(3.04, 0.951)            # nearer the 3.1 m entry
    assert bd.expected_landing_index(ex, 3.04, 0.951) == 1
    trace = fw.run(b.elf, 250, [(8, "?"), (10, f"L {r} {a}")])
    info = bd.BoardInfo.parse(trace.lines()[1])
    assert info.key == "landing" and info.table_crc == ex.crc16
    assert trace.lines()[2:] == ["play 1", "done 1"]
    check_playback(trace, ex.table, 1)


class _Port:
    """A scripted serial port: replies per command line."""

    def __init__(self, replies):
        self.replies, self.sent, self.buf = replies, [], b""

    def write(self, data):
        line = data.decode().strip()
        self.sent.append(line)
        self.buf += b"".join(self.replies.get(line, []))

    def readline(self, size=-1):
        if not self.buf:
            return b""
        i = self.buf.find(b"\n")
        out, self.buf = (self.buf, b"") if i < 0 else (self.buf[:i + 1], self.buf[i + 1:])
        return out

    def reset_input_buffer(self):
        self.buf = b""


def test_play_sends_the_landing_request(landing_export, capsys):
    from learned.play import main as play_main

    ex = bd.ExportedTable.load(landing_export)
    t = ex.table
    info = f"profiles v=1 n={t.n_profiles} k={t.n_knots} hash={t.model_hash} crc=ok table={ex.crc16:04x}"
    port = _Port({"?": [f"{info} key=landing\r\n".encode()], "L 2900 95000": [b"play 0\r\n", b"done 0\r\n"]})
    board = bd.Board(port, "fake", timeout=0.3)
    assert board.check(ex).key == "landing"
    assert board.play_landing(2.9, 0.95).index == 0 and port.sent == ["?", "L 2900 95000"]
    assert bd.expected_landing_index(ex, 2.9, 0.95) == 0
    with pytest.raises(bd.BoardError, match="keyed by launch targets, expected landing"):
        bd.Board(_Port({"?": [f"{info} key=launch\r\n".encode()]}), "fake", timeout=0.3).check(ex)
    code, out, err = _run(play_main, ["--port", "none", "--table", str(landing_export), "--land", "2.95", "0.951",
                                      "--dry-run"], capsys)
    assert code == 0, err
    assert "send 'L 2950 95100'" in out and "landing target 2.900 m at 0.9500 s" in out
    # a launch-keyed table has no landing targets to choose from
    launch_dir = landing_export.parent / "launch"
    launch_dir.mkdir()
    (launch_dir / "profiles.h").write_text(render_header(small_table()))
    code, out, err = _run(play_main, ["--port", "none", "--table", str(launch_dir), "--land", "3", "0.9", "--dry-run"],
                          capsys)
    assert code == 2 and "--land: the table" in err and "keyed by launch targets" in err
    assert math.isfinite(bd.landing_units(65.535, 9.99999)[1])
    with pytest.raises(Exception, match="outside the firmware's range"):
        bd.landing_units(3.0, 10.0)


def test_export_names_the_landings_without_a_launch():
    """A landing no launch can give never reaches the knot source, and is named with its reason."""
    from learned.deploy.export import export_table

    seen = []

    def source(targets):
        seen.append(np.array(targets))
        return np.zeros((len(targets), 41)), np.zeros(len(targets), dtype=bool), {"reasons": ["fake: unreachable"] * len(targets)}

    with pytest.raises(Exception, match="none of the 2 targets was kept .first: the flight alone takes"):
        export_table("shooting", source, make_model("rotor"), P, None, None, landing_grid=([3.0], [0.3, 0.95]))
    assert len(seen) == 1 and seen[0].shape == (1, 2)              # only (3.0 m, 0.95 s) has a launch target
    assert seen[0][0, 0] == pytest.approx(float(launch_for_landing([3.0], [0.95], P).omega_rad_s[0]))
    with pytest.raises(Exception, match="landing tolerances must be > 0"):
        export_table("shooting", source, make_model("rotor"), P, None, None, landing_grid=([3.0], [0.95]),
                     landing_tolerances=(0.0, 1e-3))
    with pytest.raises(Exception, match="a launch grid or a landing grid, not both"):
        export_table("shooting", source, make_model("rotor"), P, [90.0], [0.1], landing_grid=([3.0], [0.95]))


@pytest.mark.parametrize("argv, message", [
    (["--land-grid", "0", "3", "2", "0.9", "1", "2"], "--land-grid: R_LO must be > 0 m"),
    (["--tol-range", "0.01"], "--tol-range applies to --land-grid only"),
    (["--land-grid", "2", "3", "2", "0.9", "1", "2", "--tol-omega", "1"], "--tol-omega applies to launch grids only"),
    (["--land-grid", "2", "3", "2", "0.9", "1", "2", "--tol-range", "-1"], "--tol-range must be > 0"),
])
def test_export_land_grid_bad_input_is_one_line(argv, message, capsys, tmp_path):
    from learned.export import main as export_main

    code, out, err = _run(export_main, ["--shoot-grid", "--no-progress", "--out", str(tmp_path / "x"), *argv], capsys)
    assert code == 2 and out == "" and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()
