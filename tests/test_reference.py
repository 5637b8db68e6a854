"""The scipy reference (:mod:`sysid.solver.reference`) and its agreement with the batched simulator.

(a) The reference reproduces docs/physics.md's "Reference values" (0.05 rad/s, 0.1 ms).
(b) :func:`sysid.solver.simulator.simulate` at its default settings agrees with the reference on random
    profiles (seeded), one batched call per model and profile kind: same ``launched`` flag and
    public mode sequence, ``|d omega| < 0.05 rad/s``, ``|d t_launch| < 1e-4 s`` (and mode entry
    times, launch angle, rotor peak tension to 0.02 N).

With ``configs/catapult.yaml`` the line never goes slack (the taut tension stays positive for
every reachable state: rotor friction plus damping exceed the 3 N push), so the slack, stick-slip
and re-tension branches are exercised on a "slack-prone" variant (light, weakly damped rotor,
``f_max`` = 6 N), at a finer simulator step.
Edge cases that once disagreed (slack at release, arming within a step, clip kinks) are kept as tests.
(c) The reference's trajectory (``t_eval``, :func:`~sysid.solver.reference.reference_trajectory`) agrees
    with the simulator's dense output (1e-5 rad, 1e-3 rad/s); bad ``t_eval``: one-line InputError.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sysid.model import mechanics
from sysid.model.profiles import Constant, Knots, PolyDecay
from sysid._errors import InputError
from sysid.solver.reference import RefCommand, reference_trajectory, simulate_reference
from sysid.model.rotor import RotorModel
from sysid.model.simple import SimpleModel
from sysid.solver.simulator import simulate

TOL_OMEGA = 0.05    # rad/s
TOL_T = 1e-4        # s
TOL_THETA = 1e-3    # rad
N_KNOTS = 41
SLACK_PRONE = {"actuator.mass": 0.003, "actuator.damping": 0.5, "actuator.f_max": 6.0}
MODELS = {"simple": SimpleModel, "rotor": RotorModel}


# ----------------------------------------------------------------------------- helpers
def _reference_rows(model: str, p, profile) -> list[dict]:
    return [simulate_reference(model, p, RefCommand.from_profile(profile, i)) for i in range(profile.batch)]


def _disagreements(model: str, p, profile, labels=None, tol_peak=None, **sim_kw) -> tuple[list[str], list[dict], dict]:
    """Compare one batched :func:`simulate` call with the reference, row by row.

    Returns the list of disagreements (empty when all agree), the reference rows and the worst
    ``|d omega|``, ``|d t_launch|``. ``tol_peak`` [N] also compares the peak line tension.
    """
    res = simulate(MODELS[model](), p, profile, **sim_kw)
    refs = _reference_rows(model, p, profile)
    bad, worst = [], {"omega": 0.0, "t": 0.0}
    for i, ref in enumerate(refs):
        sim = res.summary(i)
        tag = f"row {i}" + (f" ({labels[i]})" if labels else "")
        names_sim, names_ref = [m for m, _ in sim["modes"]], [m for m, _ in ref["modes"]]
        if sim["launched"] != ref["launched"] or names_sim != names_ref:
            bad.append(f"{tag}: launched {sim['launched']} vs {ref['launched']}, modes {names_sim} vs {names_ref}")
            continue
        dt_modes = max((abs(a[1] - b[1]) for a, b in zip(sim["modes"], ref["modes"])), default=0.0)
        if dt_modes >= TOL_T:
            bad.append(f"{tag}: mode entry times differ by {dt_modes:.3g} s")
        if not ref["launched"]:
            continue
        d_om = abs(sim["omega_launch_rad_s"] - ref["omega_launch_rad_s"])
        d_t = abs(sim["t_launch_s"] - ref["t_launch_s"])
        d_th = abs(sim["theta_launch_rad"] - ref["theta_launch_rad"])
        worst["omega"], worst["t"] = max(worst["omega"], d_om), max(worst["t"], d_t)
        if tol_peak is not None and not abs(sim["peak_tension_N"] - ref["peak_tension_N"]) < tol_peak:
            bad.append(f"{tag}: peak tension {sim['peak_tension_N']:.4f} vs {ref['peak_tension_N']:.4f} N")
        if not (d_om < TOL_OMEGA and d_t < TOL_T and d_th < TOL_THETA):
            bad.append(f"{tag}: d_omega={d_om:.3g} rad/s, d_t={d_t:.3g} s, d_theta={d_th:.3g} rad "
                       f"(ref omega={ref['omega_launch_rad_s']:.4f}, t={ref['t_launch_s']:.6f})")
    return bad, refs, worst


def _knots_full(v: float) -> np.ndarray:
    return np.full(N_KNOTS, float(v))


def _rotor_knot_rows(rng: np.random.Generator, n_each: int, f_max: float = 3.0, first_above: bool = False):
    """Random 41-knot commands within ``+-f_max``, five kinds (``n_each`` of each).

    uniform: i.i.d. knots; slack: ``+f_max`` for a few knots, then ``-f_max`` (sometimes a random
    tail); hover: release, then values near +-static; stickslip: ``-f_max`` for 1-2 knots (the
    rotor runs ahead), then values near +-static (the rotor stops, sticks, breaks free); brake:
    release, then back up to ``+f_max`` (decelerates the leg mid-stroke: an early launch).
    """
    rows, labels = [], []
    for kind in ("uniform", "slack", "hover", "stickslip", "brake"):
        for _ in range(n_each):
            k = int(rng.integers(1, 10))
            v = _knots_full(f_max)
            if kind == "uniform":
                v = rng.uniform(-f_max, f_max, N_KNOTS)
                if first_above:
                    v[0] = f_max
            elif kind == "slack":
                v[k:] = -f_max
                if rng.random() < 0.5:
                    j = k + int(rng.integers(1, 5))
                    v[j:] = rng.uniform(-f_max, f_max, N_KNOTS - j)
            elif kind in ("hover", "stickslip"):
                if kind == "hover":
                    v[k] = rng.uniform(-f_max, 2.5)
                    k += 1
                else:
                    m = int(rng.integers(1, 3))
                    v[k:k + m] = -f_max
                    k += m
                sign = rng.choice([-1.0, 1.0], N_KNOTS - k)
                v[k:] = np.clip(sign * (2.85 + rng.uniform(-0.3, 0.3, N_KNOTS - k)), -f_max, f_max)
            else:
                v[k] = rng.uniform(-f_max, 2.5)
                j = int(rng.integers(0, 4))
                v[k + 1:k + 1 + j] = rng.uniform(-f_max, f_max, j)
            rows.append(v)
            labels.append(kind)
    return np.stack(rows), labels


# ----------------------------------------------------------------------------- (a) reference values
REFERENCE_VALUES = [  # model, profile factory (p -> profile), t_launch [s], omega_launch [rad/s]
    ("simple", lambda p: PolyDecay(float(mechanics.balance_force(p)), 0.1, 2.0), 0.07273, 116.125),
    ("simple", lambda p: PolyDecay(float(mechanics.balance_force(p)), 0.2, 8.0), 0.17027, 111.211),
    ("rotor", lambda p: PolyDecay(3.0, 0.1, 2.0), 0.10635, 88.290),
    ("rotor", lambda p: PolyDecay(3.0, 0.2, 1.0), 0.10027, 84.090),
    ("rotor", lambda p: Knots([3.0] * 8 + [-3.0] * 33), 0.07946, 98.975),
]


@pytest.mark.parametrize("model, make, t_ref, om_ref", REFERENCE_VALUES,
                         ids=["simple-2-0.1", "simple-8-0.2", "rotor-2-0.1", "rotor-1-0.2", "rotor-knots"])
def test_reference_values(params, model, make, t_ref, om_ref):
    out = simulate_reference(model, params, RefCommand.from_profile(make(params)))
    assert out["launched"]
    assert abs(out["omega_launch_rad_s"] - om_ref) < TOL_OMEGA
    assert abs(out["t_launch_s"] - t_ref) < TOL_T
    assert out["theta_launch_rad"] == pytest.approx(params.extensor.theta_k, abs=1e-9)  # full stroke
    via = "free" if model == "simple" else "nospring_taut"
    assert [m for m, _ in out["modes"]][-2:] == [via, "post"]
    assert out["n_rhs"] > 0 and out["peak_tension_N"] > 0


def test_ref_command_matches_profiles():
    rng = np.random.default_rng(1)
    t = np.concatenate([rng.uniform(0.0, 0.3, 200), np.arange(0, 0.25, 0.005), [0.1, 0.2 - 1e-12, 0.2]])
    profiles = [PolyDecay([3.0, 5.4], [0.1, 0.2], [0.5, 8.0]), Knots(rng.uniform(-3, 3, (2, N_KNOTS))),
                Constant([-1.5, 2.0])]
    for prof in profiles:
        for row in range(prof.batch):
            cmd = RefCommand.from_profile(prof, row)
            want = prof.index(torch.full((t.size,), row)).value(torch.as_tensor(t)).numpy()
            np.testing.assert_allclose([cmd.fn(float(s)) for s in t], want, rtol=0, atol=1e-12)
    assert RefCommand.from_profile(profiles[0], 1).breakpoints == (0.2,)
    assert len(RefCommand.from_profile(profiles[1], 0).breakpoints) == N_KNOTS - 1


def test_reference_is_converged(params):
    """Tolerances tight enough: RK45 at 1e-10 and DOP853 at 1e-12 agree far below the test tolerance."""
    cmds = [RefCommand.from_profile(PolyDecay(3.0, 0.1, 2.0)),
            RefCommand.from_profile(Knots([3.0] * 8 + [-3.0] * 33))]
    for cmd in cmds:
        a = simulate_reference("rotor", params, cmd)
        b = simulate_reference("rotor", params, cmd, method="DOP853", rtol=1e-12, atol=1e-14)
        assert abs(a["omega_launch_rad_s"] - b["omega_launch_rad_s"]) < 1e-6
        assert abs(a["t_launch_s"] - b["t_launch_s"]) < 1e-9


def test_reference_rejects_unknown_model(params):
    with pytest.raises(ValueError, match="unknown model"):
        simulate_reference("nope", params, RefCommand(lambda t: 0.0))


# ----------------------------------------------------------------------------- (b) agreement
def test_simple_agrees_with_reference(params):
    rng = np.random.default_rng(20240601)
    n = 50
    prof = PolyDecay(float(mechanics.balance_force(params)), rng.uniform(0.01, 0.2, n), rng.uniform(0.5, 8.0, n))
    bad, refs, _ = _disagreements("simple", params, prof)
    assert not bad, "\n".join(bad)
    assert all(r["launched"] for r in refs)


def test_rotor_agrees_with_reference(params):
    rng = np.random.default_rng(20240602)
    n_poly, n_f0 = 14, 6
    f0 = np.concatenate([np.full(n_poly, 3.0), rng.uniform(2.7, 3.0, n_f0)])
    poly = PolyDecay(f0, rng.uniform(0.01, 0.2, n_poly + n_f0), rng.uniform(0.5, 8.0, n_poly + n_f0))
    values, labels = _rotor_knot_rows(rng, 6)
    bad_p, refs_p, _ = _disagreements("rotor", params, poly, tol_peak=0.02)
    bad_k, refs_k, _ = _disagreements("rotor", params, Knots(values), labels, tol_peak=0.02)
    assert not (bad_p + bad_k), "\n".join(["poly: " + b for b in bad_p] + ["knots: " + b for b in bad_k])
    assert len(refs_p) + len(refs_k) == 50
    # both launch branches are covered: full strokes and mid-stroke decelerations
    thetas = [r["theta_launch_rad"] for r in refs_p + refs_k if r["launched"]]
    assert sum(th < params.extensor.theta_k - 1e-6 for th in thetas) >= 5
    assert sum(abs(th - params.extensor.theta_k) < 1e-9 for th in thetas) >= 25


@pytest.mark.parametrize("law", ["coulomb", "stribeck"])
def test_rotor_slack_branches_agree(params, law):
    """Slack, stick-slip and re-tension on the slack-prone variant (the hybrid logic).

    Its light rotor is fast (``m / c`` = 6 ms; with Stribeck friction ``m v_s / (static -
    coulomb)`` = 0.2 ms), so the simulator runs at a finer step than its default here; at the
    default 1 ms the errors reach ~0.03 (Coulomb) and ~0.05 rad/s (Stribeck), converging to
    the reference as the step shrinks.
    """
    p = params.with_overrides({**SLACK_PRONE, "friction.law": law})
    rng = np.random.default_rng(20240603)
    values, labels = _rotor_knot_rows(rng, 5, f_max=6.0, first_above=True)
    bad, refs, _ = _disagreements("rotor", p, Knots(values), labels, dt=2.5e-4)
    assert not bad, "\n".join(bad)
    fired = {name for r in refs for name, _, _ in r["transitions"]}
    entered = {mode for r in refs for _, mode, _ in r["transitions"]}
    assert {"slack", "retension", "rotor_stop", "decelerating", "spring_end"} <= fired
    assert fired & {"unstick_fwd", "unstick_back"}
    assert {"slack_fwd", "slack_back", "slack_stuck"} <= entered


def test_simple_back_at_stop_agrees(params):
    """Release just before a knot, then the command rises: the leg returns to the stop, then goes."""
    fb = float(mechanics.balance_force(params))
    rows = []
    for eps in (1e-3, 1e-2):
        v = _knots_full(8.0)
        v[0], v[1], v[12:] = 6.0, fb - eps, 0.0
        rows.append(v)
    bad, refs, _ = _disagreements("simple", params, Knots(np.stack(rows)))
    assert not bad, "\n".join(bad)
    assert all([m for m, _ in r["modes"]][:4] == ["pre", "spring", "pre", "spring"] for r in refs)


# ----------------------------------------------------------------------------- edge cases
# Once disagreements (slack at release, arming inside a step, clip kinks inside a step), fixed in
# the simulator; the reference side of each is also checked on its own.
def _fizzle_knots(fb: float) -> np.ndarray:
    """Simple model: release 0.05 N below F_bal 0.4 ms before a knot, then up to 8 N."""
    v = _knots_full(8.0)
    v[0], v[1], v[12:] = 6.0, fb - 0.05, 0.0
    return v


def test_reference_slack_at_release_slides_forward(params):
    """Released at t = 0 into a slack line (-2.5 N, |f| < static): the rotor, broken free, keeps sliding
    toward the lump (sticking would hold the line taut, which static friction cannot), until the leg
    catches up: a re-tension launch."""
    out = simulate_reference("rotor", params.with_overrides(SLACK_PRONE), RefCommand(lambda t: -2.5))
    assert [tr[:2] for tr in out["transitions"]] == [["slack", "slack_fwd"], ["retension", "post"]]
    assert out["launched"] and out["t_release_s"] == 0.0


def test_reference_armed_fizzle(params):
    """The leg arms (theta_dot >= 1e-3 rad/s) and then decelerates: by the launch rule, a launch."""
    out = simulate_reference("simple", params, RefCommand.from_profile(Knots(_fizzle_knots(
        float(mechanics.balance_force(params))))))
    assert [name for name, _, _ in out["transitions"]] == ["arm", "decelerating"]
    assert out["launched"] and 1e-3 < out["omega_launch_rad_s"] < 0.01


def test_slack_at_release(params):
    bad, _, _ = _disagreements("rotor", params.with_overrides(SLACK_PRONE), Constant(-2.5))
    assert not bad, "\n".join(bad)


def test_armed_deceleration_within_one_step(params):
    bad, _, _ = _disagreements("simple", params, Knots(_fizzle_knots(float(mechanics.balance_force(params)))))
    assert not bad, "\n".join(bad)


def test_clipped_commands(params):
    rng = np.random.default_rng(5)
    values = rng.uniform(-4.5, 4.5, (16, N_KNOTS))
    values[:, 0] = 4.5
    bad, _, _ = _disagreements("rotor", params, Knots(values))
    assert not bad, "\n".join(bad)


# ----------------------------------------------------------------------------- trajectories
@pytest.mark.parametrize("model, law", [("rotor", "coulomb"), ("rotor", "stribeck"), ("simple", "coulomb")])
def test_reference_trajectory_agrees_with_dense_simulator(params, model, law):
    """``theta(t), theta_dot(t)`` of the reference (``t_eval``) at the simulator's dense output points.

    Two poly decays and two knot commands (a fast and a slow release each); the simulator's RK4 at
    its default 1 ms step is within 1e-5 rad and 1e-3 rad/s of the reference everywhere up to launch.
    Outside the simulated span the conventions of the trial fit hold: at rest before the command
    start, extrapolated at the launch rate after the launch.
    """
    p = params.replace(**{"friction.law": law})
    fb = float(mechanics.balance_force(p))
    if model == "simple":
        profiles = [PolyDecay([fb, fb], [0.1, 0.2], [2.0, 8.0]), Knots(np.stack([
            np.r_[[fb + 1.0] * 6, np.linspace(fb, 0.0, 10), [0.0] * 25], np.r_[[fb] * 4, [fb * 0.6] * 37]]))]
    else:
        profiles = [PolyDecay([3.0, 3.0], [0.1, 0.2], [2.0, 1.0]), Knots(np.stack([
            np.r_[[3.0] * 8, [-3.0] * 33], np.r_[[3.0] * 3, np.linspace(2.5, 0.0, 20), [0.0] * 18]]))]
    for prof in profiles:
        res = simulate(MODELS[model](), p, prof, dense=True)
        for i in range(prof.batch):
            row = res.trajectory.row(i)
            cmd = RefCommand.from_profile(prof, i)
            th, om = reference_trajectory(model, p, cmd, row["t"])
            assert bool(res.launched[i]) and row["t"].size > 20
            np.testing.assert_allclose(th, row["theta"], rtol=0, atol=1e-5)
            np.testing.assert_allclose(om, row["theta_dot"], rtol=0, atol=1e-3)
            sample = simulate_reference(model, p, cmd, dense=True)["sample"]     # one run, any time set
            for a, b in zip(sample(row["t"]), (th, om)):
                np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
            out = simulate_reference(model, p, cmd, t_eval=[-0.01, 0.0, out_t := row["t"][-1] + 0.01])
            assert out["theta_rad"][:2] == pytest.approx([p.leg.theta0] * 2, abs=1e-12)
            assert out["theta_dot_rad_s"][:2] == pytest.approx([0.0, 0.0], abs=1e-12)
            w, t_l = out["omega_launch_rad_s"], out["t_launch_s"]
            assert out["theta_dot_rad_s"][2] == pytest.approx(w, rel=1e-12)
            assert out["theta_rad"][2] == pytest.approx(out["theta_launch_rad"] + w * (out_t - t_l), rel=1e-12)


def test_reference_trajectory_rejects_bad_t_eval(params):
    cmd = RefCommand.from_profile(PolyDecay(3.0, 0.1, 2.0))
    for bad, what in (([0.0, 0.02, 0.01], "non-decreasing"), ([0.0, np.nan], "non-finite"),
                      (np.zeros((2, 2)), "1-D"), (["a", "b"], "array of times")):
        with pytest.raises(InputError, match=what) as exc:
            simulate_reference("rotor", params, cmd, t_eval=bad)
        assert "\n" not in str(exc.value)
    th, om = reference_trajectory("rotor", params, cmd, [])       # empty: empty arrays
    assert th.shape == om.shape == (0,)
