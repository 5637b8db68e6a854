"""Actuator bench identification (:mod:`sysid.identify.actuator`, ``python -m sysid.fit_actuator``).

* On the real EMPS benchmark (``datasets/emps/``, a copy of the shared data): the published
  reference values, read from the dataset's README, are reproduced within 2 %; the cross-test
  error on the held-out pulses record is reported next to the published one.
* Known answers: synthetic records made by this file's own simulator (semi-implicit Euler with a
  stick-slip rule at 20 kHz, independent of the library's exact integrator), with a random-ish
  multi-sine force held over each sample, force noise and position quantisation; Coulomb and
  Stribeck friction; a closed loop under the EMPS controller for the output-error refinement.
* The library's simulator against scipy's ``solve_ivp``; the controller law against the data.
* Bad input: one-line errors (``pytest.raises(match=...)``) and the CLI contract (exit 2, one
  stderr line, nothing written), the sklearn contract of the estimator.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
import os
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.io import savemat

from sysid import InputError
from sysid import fit_actuator
from sysid._cli import run_cli
from sysid.identify.actuator import (EMPS_REFERENCE, MIN_SAMPLES, ActuatorIdentifier, ActuatorRecord, Butterworth,
                                     ColumnsError, NotFittedError, SavitzkyGolay, load_record, parameter_names,
                                     simulate_actuator)

REPO = Path(__file__).resolve().parents[1]
EMPS_DIR = REPO / "datasets" / "emps"
EMPS = EMPS_DIR / "DATA_EMPS.mat"
PULSES = EMPS_DIR / "DATA_EMPS_PULSES.mat"
TOL = 0.02  # relative tolerance against the published values: 2 %


# =============================================================================================
# the published reference values, read from the dataset's README
# =============================================================================================
def _readme_reference() -> dict:
    text = (EMPS_DIR / "README.md").read_text()
    table = {m.group(1): (float(m.group(2)), float(m.group(3)))
             for m in re.finditer(r"^\| (M|Fv|Fc|offset) \| (-?[\d.]+) \| ([\d.]+) \|", text, re.M)}
    sym = {"mass": table["M"], "viscous": table["Fv"], "coulomb": table["Fc"], "offset": table["offset"]}
    m = re.search(r"relative error ([\d.]+) % on the estimation data and\s+([\d.]+) % in cross-test", text)
    asym_line = re.search(r"M = ([\d.]+) kg, Fv\+ = ([\d.]+) N s/m, Fc\+ = ([\d.]+) N, Fv- = ([\d.]+) N s/m, "
                          r"Fc- = ([\d.]+) N", text)
    asym = dict(zip(("mass", "viscous_pos", "coulomb_pos", "viscous_neg", "coulomb_neg"),
                    map(float, asym_line.groups())))
    return {"symmetric": sym, "fit_error": float(m.group(1)) / 100, "cross_error": float(m.group(2)) / 100,
            "asymmetric": asym}


README_REF = _readme_reference()


@pytest.fixture(scope="module")
def emps():
    return load_record(EMPS)


@pytest.fixture(scope="module")
def pulses():
    return load_record(PULSES)


@pytest.fixture(scope="module")
def emps_fit(emps):
    return ActuatorIdentifier().fit(emps)


def test_library_reference_constant_matches_the_readme():
    lib = EMPS_REFERENCE["symmetric"]
    for name, (value, std) in README_REF["symmetric"].items():
        assert lib["estimates"][name] == {"value": value, "std": std}
    assert lib["fit_force_relative_error"] == pytest.approx(README_REF["fit_error"])
    assert lib["cross_test_force_relative_error"] == pytest.approx(README_REF["cross_error"])
    for name, value in README_REF["asymmetric"].items():
        assert EMPS_REFERENCE["asymmetric"]["estimates"][name]["value"] == value


def test_emps_loads_as_a_closed_loop_record(emps, pulses):
    assert emps.layout == "emps" and emps.closed_loop and emps.n == 24841
    assert emps.dt == pytest.approx(1e-3, rel=1e-4)
    assert emps.controller.gain == pytest.approx(35.1507, rel=1e-5)
    assert (emps.controller.kp, emps.controller.kv) == pytest.approx((160.18, 243.45))
    assert emps.pulses is None and pulses.pulses is not None and set(np.unique(pulses.pulses)) == {0.0, 5.0}
    # force = gtau * vir, in N: about +-150 N (vir about +-4.3 V)
    assert 100 < np.max(np.abs(emps.force)) < 200


def test_emps_symmetric_estimates_within_2_percent(emps_fit, record_property):
    for name, (value, std) in README_REF["symmetric"].items():
        est = emps_fit.params_[name]
        record_property(f"{name}_percent_difference", 100 * (est / value - 1))
        if name == "offset":        # not one of the 2 % parameters: within two published std
            assert abs(est - value) < 2 * std
        else:
            assert est == pytest.approx(value, rel=TOL), name
        # same recipe, same convention (OLS): the standard errors agree with the published ones
        assert emps_fit.std_[name] == pytest.approx(std, rel=0.1), name
        lo, hi = emps_fit.ci95_[name]
        assert lo < est < hi and hi - lo == pytest.approx(2 * 1.96 * emps_fit.std_[name], rel=1e-3)
    assert emps_fit.relative_error_ == pytest.approx(README_REF["fit_error"], rel=0.1)
    assert emps_fit.condition_number_ == pytest.approx(EMPS_REFERENCE["symmetric"]["condition_number"], rel=0.05)
    assert emps_fit.converged_


def test_emps_cross_test_on_pulses(emps_fit, emps, pulses, record_property, capsys):
    cross = emps_fit.errors(pulses)
    fit = emps_fit.errors(emps)
    published = README_REF["cross_error"]
    record_property("cross_test_force_relative_error", cross["force_relative_error"])
    record_property("cross_test_published", published)
    with capsys.disabled():
        print(f"\nEMPS cross-test relative error {100 * cross['force_relative_error']:.2f} % "
              f"(published {100 * published:.2f} %); fit {100 * fit['force_relative_error']:.2f} % "
              f"(published {100 * README_REF['fit_error']:.2f} %); closed-loop re-simulation force "
              f"{100 * fit['simulation']['force_relative_error']:.2f} % / "
              f"{100 * cross['simulation']['force_relative_error']:.2f} % (published 5.85 % / 8.94 %)")
    assert 0.8 * published < cross["force_relative_error"] < 1.25 * published
    assert fit["force_relative_error"] == pytest.approx(emps_fit.relative_error_)
    # the re-simulated loop: same order as the published re-simulation errors, tracking almost exact
    assert fit["simulation"]["closed_loop"] and cross["simulation"]["closed_loop"]
    assert fit["simulation"]["force_relative_error"] < 0.0585 * 1.25
    assert cross["simulation"]["force_relative_error"] < 0.0894 * 1.25
    assert cross["simulation"]["position_relative_error"] < 1e-4


def test_emps_asymmetric_estimates_within_2_percent(emps):
    est = ActuatorIdentifier(asymmetric=True).fit(emps)
    assert est.param_names_ == ("mass", "viscous_pos", "viscous_neg", "coulomb_pos", "coulomb_neg")
    for name, value in README_REF["asymmetric"].items():
        assert est.params_[name] == pytest.approx(value, rel=TOL), name
    assert est.relative_error_ < ActuatorIdentifier().fit(emps).relative_error_


def test_emps_savitzky_golay_filter_and_no_decimation_also_within_2_percent(emps):
    for est in (ActuatorIdentifier(filter=SavitzkyGolay()), ActuatorIdentifier(decimation=1)):
        est.fit(emps)
        for name in ("mass", "viscous", "coulomb"):
            assert est.params_[name] == pytest.approx(README_REF["symmetric"][name][0], rel=TOL), (est, name)


def test_emps_hac_standard_errors_exceed_ols(emps, emps_fit):
    # the decimated residuals are strongly correlated: the OLS standard errors are optimistic
    assert emps_fit.residual_lag1_autocorr_ > 0.3
    hac = ActuatorIdentifier(cov_type="hac").fit(emps)
    assert hac.params_ == emps_fit.params_
    for name in hac.param_names_:
        assert hac.std_[name] > 1.5 * emps_fit.std_[name]


def test_emps_controller_law_reproduces_the_recorded_command(emps, pulses):
    ctl = emps.controller
    vir = emps.force / ctl.gain
    # (the first two samples lack the controller's history from before the record)
    rms = np.sqrt(np.mean((ctl.command(emps.reference, emps.position, emps.dt) - vir)[2:] ** 2))
    assert rms < 0.005  # V (vir spans +-4.3 V)
    vir_p = pulses.force / ctl.gain   # pulses_N is already in vir: added once, in the same sample
    rms_p = np.sqrt(np.mean((ctl.command(pulses.reference, pulses.position, pulses.dt, pulses.pulses)
                             - vir_p)[2:] ** 2))
    assert rms_p < 0.1
    rms_twice = np.sqrt(np.mean((ctl.command(pulses.reference, pulses.position, pulses.dt, 2 * pulses.pulses)
                                 - vir_p)[2:] ** 2))
    assert rms_twice > 10 * rms_p


def test_emps_output_error_refinement(emps, emps_fit):
    est = ActuatorIdentifier(refine="output_error").fit(emps)
    hist = [h["simulation_force_relative_error"] for h in est.refine_history_]
    assert est.converged_ and 2 <= len(hist) <= est.max_iter
    assert hist[-1] <= hist[0]
    assert est.ls_params_ == emps_fit.params_
    for name in ("mass", "viscous", "coulomb"):   # DIDIM moves the estimates by 2 % at most
        assert est.params_[name] == pytest.approx(emps_fit.params_[name], rel=0.025)
    assert est.errors(emps)["simulation"]["force_relative_error"] <= \
        emps_fit.errors(emps)["simulation"]["force_relative_error"]


# =============================================================================================
# synthetic known answers
# =============================================================================================
RATE = 1000.0  # Hz


def _multisine(rng, t, amp, n=12, fmin=0.2, fmax=6.0):
    f = rng.uniform(fmin, fmax, n)
    ph = rng.uniform(0, 2 * np.pi, n)
    a = rng.uniform(0.5, 1.0, n)
    return amp * np.sum(a[:, None] * np.sin(2 * np.pi * f[:, None] * t[None] + ph[:, None]), 0) / np.sqrt(
        np.sum(a ** 2) / 2)


def _euler_plant(truth, sub):
    """Independent reference: semi-implicit Euler with a stick-slip rule, step ``1 / (RATE sub)``."""
    m, c, fc, off = truth["mass"], truth["viscous"], truth["coulomb"], truth["offset"]
    fs = truth.get("static", fc)
    vs = truth.get("stribeck_velocity")
    h = 1.0 / RATE / sub

    def advance(x, v, u):
        a = u - off
        for _ in range(sub):
            if v == 0.0:
                if abs(a) <= fs:
                    continue                                        # sticks
                fd = math.copysign(fs, a)
            else:
                dry = fc if vs is None else fc + (fs - fc) * math.exp(-(v / vs) ** 2)
                fd = math.copysign(dry, v)
            vn = v + h * (a - c * v - fd) / m
            if v != 0.0 and vn * v < 0.0:
                vn = 0.0                                            # stops at v = 0
            x, v = x + h * vn, vn
        return x, v
    return advance


def _open_loop_record(truth, seed=1, duration=10.0, amp=12.0, quantum=1e-6, force_noise=0.05, sub=20):
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration * RATE) + 1) / RATE
    u = _multisine(rng, t, amp)
    advance = _euler_plant(truth, sub)
    x = v = 0.0
    xs = np.empty_like(t)
    for k in range(t.size):
        xs[k] = x
        x, v = advance(x, v, u[k])                                  # u_k held over [t_k, t_k+1)
    return ActuatorRecord(t=t, force=u + force_noise * rng.standard_normal(t.size),
                          position=np.round(xs / quantum) * quantum, name="synthetic")


COULOMB = {"mass": 2.0, "viscous": 15.0, "coulomb": 1.5, "offset": 0.8}   # a voice coil: kg, N s/m, N, N
STRIBECK = dict(COULOMB, static=2.5, stribeck_velocity=0.05)              # N, m/s


@pytest.fixture(scope="module")
def coulomb_record():
    return _open_loop_record(COULOMB)


def test_synthetic_coulomb_known_answer(coulomb_record):
    est = ActuatorIdentifier(hold="zoh").fit(coulomb_record)
    for name, value in COULOMB.items():
        assert est.params_[name] == pytest.approx(value, rel=TOL), name
        assert abs(est.params_[name] - value) < 5 * est.std_[name], name
    assert est.score(coulomb_record) > 0.99
    # the benchmark recipe (no hold correction) still gets the mass and Coulomb level, with the
    # half-sample bias on the viscous coefficient that the docstring of `hold` predicts (-m w^2 dt/2)
    plain = ActuatorIdentifier().fit(coulomb_record)
    assert plain.params_["mass"] == pytest.approx(COULOMB["mass"], rel=TOL)
    assert plain.params_["viscous"] < est.params_["viscous"]
    # the open-loop re-simulation follows the record
    sim = est.simulate(coulomb_record)
    assert not sim.closed_loop and np.array_equal(sim.force, coulomb_record.force)
    assert est.errors(coulomb_record)["simulation"]["position_relative_error"] < 0.05


def test_synthetic_stribeck_known_answer():
    rec = _open_loop_record(STRIBECK, amp=8.0)
    est = ActuatorIdentifier(friction="stribeck", hold="zoh").fit(rec)
    assert est.param_names_ == ("mass", "viscous", "coulomb", "static", "stribeck_velocity", "offset")
    assert est.converged_
    for name in ("mass", "viscous", "coulomb", "static"):
        assert est.params_[name] == pytest.approx(STRIBECK[name], rel=TOL), name
    assert est.params_["stribeck_velocity"] == pytest.approx(STRIBECK["stribeck_velocity"], rel=0.1)
    for name, value in STRIBECK.items():
        assert abs(est.params_[name] - value) < 3 * est.std_[name], name
    coulomb_only = ActuatorIdentifier(hold="zoh").fit(rec)
    assert est.relative_error_ < 0.9 * coulomb_only.relative_error_


def test_synthetic_closed_loop_and_output_error_refinement(emps):
    # EMPS-like drive under the EMPS controller, following the first 12.5 s of the EMPS reference
    truth = {"mass": 95.0, "viscous": 200.0, "coulomb": 20.0, "offset": -3.0}
    n = 12501
    ctl = emps.controller
    ref, t = emps.reference[:n], np.arange(n) / RATE
    advance = _euler_plant(truth, sub=10)
    rng = np.random.default_rng(2)
    x, v = float(ref[0]), 0.0
    qs, us = np.empty(n), np.empty(n)
    q1 = q2 = x
    for k in range(n):
        qm = round(x / 5e-8) * 5e-8                                  # encoder quantum
        qs[k] = qm
        cmd = ctl.kv * (ctl.kp * (ref[k] - qm) - (qm - q2) / 2e-3)
        cmd = min(max(cmd, -ctl.limit), ctl.limit)
        us[k] = ctl.gain * cmd
        q2, q1 = q1, qm
        x, v = advance(x, v, us[k])
    rec = ActuatorRecord(t=t, force=us + 0.2 * rng.standard_normal(n), position=qs, reference=ref,
                         controller=ctl, name="synthetic-loop", layout="mat")
    idim = ActuatorIdentifier(hold="zoh").fit(rec)
    didim = ActuatorIdentifier(refine="output_error").fit(rec)
    for name, value in truth.items():
        assert idim.params_[name] == pytest.approx(value, rel=TOL), name
        assert didim.params_[name] == pytest.approx(value, rel=TOL), name
    assert didim.converged_
    hist = [h["simulation_force_relative_error"] for h in didim.refine_history_]
    assert hist[-1] <= hist[0]
    # the simulated loop follows the synthetic record closely (the same loop, an exact integrator)
    assert didim.errors(rec)["simulation"]["force_relative_error"] < 0.05


def test_simulator_against_solve_ivp():
    p = {"mass": 2.0, "viscous": 15.0, "coulomb": 1.5, "offset": 0.3}
    t = np.arange(501) / RATE
    u = 20.0 + 5.0 * np.sin(2 * np.pi * 3 * t)                       # keeps sliding forward
    rec = ActuatorRecord(t=t, force=u, position=np.zeros_like(t))
    sim = simulate_actuator(p, rec, x0=0.0, v0=0.2)

    def f(tt, y):
        k = min(int(tt * RATE + 1e-9), t.size - 1)
        return [y[1], (u[k] - p["viscous"] * y[1] - p["coulomb"] * np.sign(y[1]) - p["offset"]) / p["mass"]]
    ref = solve_ivp(f, (0, t[-1]), [0.0, 0.2], t_eval=t, max_step=1e-4, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(sim.position, ref.y[0], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(sim.velocity, ref.y[1], rtol=1e-6, atol=1e-8)


def test_simulator_stick_slip():
    p = {"mass": 2.0, "viscous": 15.0, "coulomb": 1.5, "static": 2.0, "stribeck_velocity": 0.01, "offset": 0.0}
    t = np.arange(200) / RATE
    below = ActuatorRecord(t=t, force=np.full(t.size, 1.9), position=np.zeros_like(t))
    assert np.all(simulate_actuator(p, below, x0=0.0).position == 0.0)          # held by static friction
    above = dataclasses.replace(below, force=np.full(t.size, 2.1))
    assert simulate_actuator(p, above, x0=0.0).position[-1] > 0.0                # breaks away
    # a sliding mass under zero force stops at v = 0 and stays there
    stop = dataclasses.replace(below, force=np.zeros(t.size))
    sim = simulate_actuator(p, stop, x0=0.0, v0=0.05)
    assert sim.velocity[-1] == 0.0 and np.all(np.diff(sim.position) >= 0)


def test_closed_loop_simulation_is_the_controller_on_the_simulated_motion(emps, emps_fit):
    sim = emps_fit.simulate(emps)
    cmd = emps.controller.command(emps.reference, sim.position, emps.dt)
    np.testing.assert_allclose(sim.force, emps.controller.gain * cmd, rtol=1e-12, atol=1e-9)


# =============================================================================================
# the estimator's contract
# =============================================================================================
def test_not_fitted_and_learned_attributes(coulomb_record):
    est = ActuatorIdentifier()
    before = set(vars(est))
    for call in (est.score, est.simulate, est.predict_force, est.errors):
        with pytest.raises(NotFittedError, match="not fitted yet"):
            call(coulomb_record)
    assert est.fit(coulomb_record) is est
    learned = set(vars(est)) - before
    assert learned and all(a.endswith("_") and not a.startswith("_") for a in learned)
    assert {"params_", "std_", "ci95_", "cov_", "corr_", "residuals_", "coef_"} <= learned
    assert list(est.params_) == list(est.param_names_) == list(parameter_names())
    assert est.cov_.shape == est.corr_.shape == (4, 4)
    np.testing.assert_allclose(np.diag(est.corr_), 1.0)
    assert est.residuals_.shape == (est.n_samples_,)
    assert ActuatorIdentifier(**est.get_params()).get_params() == est.get_params()


def test_hyperparameters_checked_in_init():
    with pytest.raises(InputError, match="friction must be 'coulomb' or 'stribeck'"):
        ActuatorIdentifier(friction="dahl")
    with pytest.raises(InputError, match="offset cannot be identified with asymmetric"):
        ActuatorIdentifier(asymmetric=True, offset=True)
    with pytest.raises(InputError, match="decimation must be an integer >= 1"):
        ActuatorIdentifier(decimation=0)
    with pytest.raises(InputError, match="prime factor above 13"):
        ActuatorIdentifier(decimation=17)
    with pytest.raises(InputError, match="refine must be one of none, output_error"):
        ActuatorIdentifier(refine="yes")
    with pytest.raises(InputError, match="cutoff_hz must be > 0"):
        Butterworth(cutoff_hz=-1)
    with pytest.raises(InputError, match="filter must be a Butterworth or SavitzkyGolay"):
        ActuatorIdentifier(filter="butter")
    with pytest.raises(TypeError):
        ActuatorIdentifier(frction="coulomb")                        # unknown keyword


def test_parameters_are_documented():
    doc = ActuatorIdentifier.__doc__
    for name in inspect.signature(ActuatorIdentifier.__init__).parameters:
        if name != "self":
            assert re.search(rf"^\s+{name} :", doc, re.M), name


def test_fit_errors(coulomb_record, emps):
    one_way = dataclasses.replace(coulomb_record, position=np.linspace(0, 1, coulomb_record.n))
    with pytest.raises(InputError, match="does not excite viscous_neg, coulomb_neg"):
        ActuatorIdentifier(asymmetric=True).fit(one_way)
    with pytest.raises(InputError, match="needs a closed-loop record"):
        ActuatorIdentifier(refine="output_error").fit(coulomb_record)
    short = ActuatorRecord(t=coulomb_record.t[:400], force=coulomb_record.force[:400],
                           position=coulomb_record.position[:400], name="short")
    with pytest.raises(InputError, match="short: record too short: 400 samples"):
        ActuatorIdentifier().fit(short)
    slow = dataclasses.replace(coulomb_record, t=coulomb_record.t * 10)            # 100 Hz sampling
    with pytest.raises(InputError, match="not below the Nyquist frequency 50 Hz"):
        ActuatorIdentifier().fit(slow)
    with pytest.raises(TypeError, match="expected an ActuatorRecord"):
        ActuatorIdentifier().fit("datasets/emps/DATA_EMPS.mat")


# =============================================================================================
# loading records: CSV and .mat, and their errors
# =============================================================================================
def _write_csv(path: Path, header: str, rows) -> Path:
    path.write_text(header + "\n" + "".join(",".join(str(v) for v in r) + "\n" for r in rows))
    return path


def _rows(n=MIN_SAMPLES + 5):
    return [[k / 1000, 0.5 * k, 1e-4 * k] for k in range(n)]


def test_csv_round_trip(tmp_path, coulomb_record):
    rec = coulomb_record
    path = _write_csv(tmp_path / "bench.csv", "time,u,x", zip(rec.t, rec.force, rec.position))
    back = load_record(path, columns="time,u,x")
    assert back.layout == "csv" and back.name == "bench.csv" and not back.closed_loop
    np.testing.assert_array_equal(back.force, rec.force)
    np.testing.assert_array_equal(back.position, rec.position)


@pytest.mark.parametrize("header, rows, columns, match", [
    ("t_s,force_N,pos", _rows(), None,
     r"bad\.csv: no column 'position_m' \(the file has: t_s, force_N, pos\); name the time, force and position"),
    ("a,b,c", _rows(), "time,force,position", r"bad\.csv: no column 'time' \(the file has: a, b, c\)"),
    ("t_s,force_N,position_m", _rows()[:4] + [[0.004, "nan", 0.0]] + _rows()[5:], None,
     r"bad\.csv: column 'force_N' is 'nan' at line 6"),
    ("t_s,force_N,position_m", _rows()[:3] + [[0.003, "", 0.0]] + _rows()[4:], None,
     r"bad\.csv: column 'force_N' is empty at line 5"),
    ("t_s,force_N,position_m", _rows()[:3] + [[0.003, 1.0, "1mm"]] + _rows()[4:], None,
     r"bad\.csv: column 'position_m' is not a number \('1mm'\) at line 5"),
    ("t_s,force_N,position_m", _rows()[:6] + [[0.004, 1.0, 0.0]] + _rows()[7:], None,
     r"bad\.csv: time is not strictly increasing at line 8 \(t = 0\.004 s after 0\.005 s\)"),
    ("t_s,force_N,position_m", _rows()[:6] + [[0.0065, 1.0, 0.0]] + _rows()[7:], None,
     r"bad\.csv: time is not uniformly sampled at line 8"),
    ("t_s,force_N,position_m", _rows(5), None, r"bad\.csv: too short: 5 rows, need at least 10"),
    ("t_s,force_N,position_m", _rows(), "t_s,force_N", r"columns: expected three names TIME,FORCE,POSITION"),
    ("t_s,force_N,position_m", _rows(), "t_s,t_s,force_N", r"columns: the three names must differ"),
])
def test_csv_errors(tmp_path, header, rows, columns, match):
    path = _write_csv(tmp_path / "bad.csv", header, rows)
    with pytest.raises(InputError, match=match):
        load_record(path, columns=columns)


def test_file_errors(tmp_path):
    with pytest.raises(InputError, match=r"nothere\.csv: no such file"):
        load_record(tmp_path / "nothere.csv")
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(InputError, match=r"empty\.csv: empty file"):
        load_record(tmp_path / "empty.csv")
    (tmp_path / "junk.mat").write_bytes(b"not a mat file at all" * 10)
    with pytest.raises(InputError, match=r"junk\.mat: cannot read as a MATLAB \.mat file"):
        load_record(tmp_path / "junk.mat")
    savemat(tmp_path / "other.mat", {"time": np.arange(20) / 1000, "f": np.ones(20), "x": np.arange(20.0)})
    with pytest.raises(InputError, match=r"other\.mat: neither the EMPS variables .* \(the file has: f, time, x\)"):
        load_record(tmp_path / "other.mat")
    rec = load_record(tmp_path / "other.mat", columns="time,f,x")
    assert rec.layout == "mat" and rec.n == 20
    with pytest.raises(InputError, match=r"other\.mat: no variable 'y'"):
        load_record(tmp_path / "other.mat", columns="time,f,y")


def test_missing_columns_advise_the_argument_not_a_flag(tmp_path):
    """The library's message names load_record's ``columns`` argument; the command turns it into ``--columns``."""
    path = _write_csv(tmp_path / "bad.csv", "t_s,force_N,pos", _rows())
    with pytest.raises(ColumnsError) as exc:
        load_record(path)
    assert str(exc.value) == ("bad.csv: no column 'position_m' (the file has: t_s, force_N, pos); name the time, "
                              "force and position columns with the columns argument (TIME,FORCE,POSITION)")
    assert exc.value.problem == "bad.csv: no column 'position_m' (the file has: t_s, force_N, pos)"
    assert "--" not in str(exc.value)

def test_record_checks():
    t = np.arange(20) / 1000
    with pytest.raises(InputError, match="r: position is not finite .* at sample 3"):
        ActuatorRecord(t=t, force=np.ones(20), position=np.where(np.arange(20) == 3, np.nan, 0.0), name="r")
    with pytest.raises(InputError, match="r: force has 19 samples, t has 20"):
        ActuatorRecord(t=t, force=np.ones(19), position=np.zeros(20), name="r")
    with pytest.raises(InputError, match="r: time is not strictly increasing at sample 10"):
        ActuatorRecord(t=np.where(np.arange(20) == 10, 0.0, t), force=np.ones(20), position=np.zeros(20), name="r")
    rec = ActuatorRecord(t=t, force=np.ones(20), position=np.zeros(20))
    with pytest.raises(ValueError):
        rec.force[0] = 2.0                                          # read-only


# =============================================================================================
# the command line
# =============================================================================================
def test_cli_emps_report_and_plot(tmp_path, capsys):
    out = tmp_path / "run"
    assert fit_actuator.main(["--csv", str(EMPS), "--validate", str(PULSES), "--out", str(out)]) == 0
    report = json.loads((out / "report.json").read_text())
    assert (out / "fit.png").stat().st_size > 10_000
    assert set(report["estimates"]) == {"mass", "viscous", "coulomb", "offset"}
    for entry in report["estimates"].values():
        assert set(entry) == {"value", "std", "ci95"} and entry["ci95"][0] < entry["value"] < entry["ci95"][1]
    ref = report["reference"]
    for name in ("mass", "viscous", "coulomb"):
        assert abs(ref["percent_difference"][name]) < 100 * TOL
    assert ref["cross_test_force_relative_error"]["published"] == pytest.approx(README_REF["cross_error"])
    assert ref["cross_test_force_relative_error"]["this_fit"] == report["cross_test"]["force_relative_error"]
    assert report["fit"]["simulation"]["position_relative_error"] < 1e-4
    assert report["converged"] is True and report["units"]["viscous"] == "N s/m"
    assert "cross-test force relative error" in capsys.readouterr().out
    # a second run refuses to overwrite, and --force writes into the folder
    with pytest.raises(InputError, match="already exists .*--force"):
        fit_actuator.main(["--csv", str(EMPS), "--out", str(out)])
    assert fit_actuator.main(["--mat", str(EMPS), "--asymmetric", "--out", str(out), "--force"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert "coulomb_neg" in report["estimates"] and report["cross_test"] is None
    assert abs(report["reference"]["percent_difference"]["viscous_neg"]) < 100 * TOL


def test_cli_csv_record(tmp_path, coulomb_record):
    rec = coulomb_record
    csv_path = _write_csv(tmp_path / "bench.csv", "t_s,force_N,position_m", zip(rec.t, rec.force, rec.position))
    out = tmp_path / "run"
    assert fit_actuator.main(["--csv", str(csv_path), "--hold", "zoh", "--friction", "stribeck", "--out",
                              str(out)]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["reference"] is None and report["fit"]["simulation"]["closed_loop"] is False
    assert set(report["estimates"]) == set(parameter_names("stribeck"))
    assert report["estimates"]["mass"]["value"] == pytest.approx(COULOMB["mass"], rel=TOL)


def _run(args, cwd):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "sysid.fit_actuator", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def test_cli_subprocess_contract(tmp_path):
    """The documented command on the EMPS .mat (exit 0), and one bad input (exit 2, one line, no files)."""
    bad = _write_csv(tmp_path / "bad.csv", "t_s,force_N,pos", _rows())
    cases = {"ok": ["--csv", str(EMPS), "--out", "run"], "missing_column": ["--csv", str(bad), "--out", "run"]}
    dirs = {k: tmp_path / k for k in cases}
    for d in dirs.values():
        d.mkdir()
    with ThreadPoolExecutor(len(cases)) as pool:
        ok, bad_run = pool.map(lambda k: _run(cases[k], dirs[k]), cases)
    assert ok.returncode == 0, ok.stderr
    assert (dirs["ok"] / "run" / "report.json").is_file() and (dirs["ok"] / "run" / "fit.png").is_file()
    assert bad_run.returncode == 2 and bad_run.stdout == ""
    assert bad_run.stderr.splitlines() == [
        "error: bad.csv: no column 'position_m' (the file has: t_s, force_N, pos); name the time, force and "
        "position columns with --columns TIME,FORCE,POSITION"]
    assert list(dirs["missing_column"].iterdir()) == []


@pytest.mark.parametrize("args, message", [
    (["--csv", "{bad}", "--out", "run"], "error: bad.csv: no column 'position_m'"),
    (["--csv", "{emps}", "--cutoff", "fast", "--out", "run"], "error: --cutoff must be a number, got 'fast'"),
    (["--csv", "{emps}", "--cutoff", "600", "--out", "run"], "error: filter cutoff 600 Hz is not below the Nyquist"),
    (["--csv", "{emps}", "--decimation", "0", "--out", "run"], "error: --decimation must be >= 1, got 0"),
    (["--csv", "{emps}", "--friction", "dahl", "--out", "run"], "error: argument --friction: invalid choice: 'dahl'"),
    (["--csv", "{emps}", "--asymmetric", "--columns", "a,b", "--out", "run"], "error: columns: expected three names"),
    (["--csv", "{emps}", "--window", "0.01", "--out", "run"], "error: --window applies to --filter savgol only"),
    (["--csv", "{bad}", "--columns", "t_s,force_N,pos", "--out", "run"],
     "error: bad.csv: record too short: 15 samples leave 0 after trimming 50 at each end"),
    (["--csv", "{bad}", "--refine", "output_error", "--columns", "t_s,force_N,pos", "--out", "run"],
     "error: bad.csv: refine='output_error' needs a closed-loop record"),
    (["--csv", "{emps}", "--validate", "missing.csv", "--out", "run"], "error: missing.csv: no such file"),
    (["--csv", "{emps}", "--mat", "{emps}", "--out", "run"], "error: argument --mat: not allowed with argument --csv"),
    (["--csv", "{emps}"], "error: the following arguments are required: --out"),
    (["--csv", "{emps}", "--out", "{file}"], "is not a folder"),
])
def test_cli_errors_in_process(tmp_path, monkeypatch, capsys, args, message):
    bad = _write_csv(tmp_path / "bad.csv", "t_s,force_N,pos", _rows())
    (tmp_path / "afile").write_text("x")
    monkeypatch.chdir(tmp_path)
    argv = [a.format(bad=bad, emps=EMPS, file=tmp_path / "afile") for a in args]
    with pytest.raises(SystemExit) as exc:
        run_cli(fit_actuator.main, argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and message in err, err
    assert not (tmp_path / "run").exists()
