"""Where the fitted model stops explaining the data: per-profile errors and the failing regime.

The paper's Fig. 6 metric: per profile, the largest angle error over its trials' frames from the
window start to the launch and the largest rate error up to the rate guard (every frame, at the
fitted parameters and offsets). A profile fails when its angle error exceeds ``angle_tol`` [rad]
or its rate error ``omega_tol`` [rad/s]; :func:`regime` names the launch speed (and the peak rotor
speed) below which the model no longer explains the data.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence

import numpy as np

__all__ = ["profile_errors", "regime"]


def profile_errors(trials: Sequence, rows, offsets: np.ndarray, *, excluded: Collection[str] = (),
                   angle_tol: float, omega_tol: float) -> list[dict]:
    """Per-profile errors of the simulated rows against the trials' full-rate windows.

    Parameters
    ----------
    trials : sequence of PreparedTrial
        ``K`` scored trials (:class:`sysid.data.trials.PreparedTrial`); trial ``k`` is row ``k`` of ``rows``.
    rows : DenseRows
        Dense simulation at the fitted parameters.
    offsets : ndarray, shape (K,)
        Trigger offsets [s] (camera time of each command start).
    excluded : collection of str
        Trial ids left out of the fit (their profile is reported with ``fitted: False``).
    angle_tol, omega_tol : float
        Failure thresholds [rad], [rad/s].

    Returns
    -------
    list of dict
        Sorted by the median recorded launch rate of the profile's trials (``launch_omega_rad_s``;
        the median, so that one misread or odd trial does not move the profile): ``profile_id``, ``launch_omega_rad_s``,
        ``max_angle_error_rad``, ``max_omega_error_rad_s``, ``peak_rotor_speed_m_s`` (mean over the
        trials), ``n_trials``, ``fitted``, ``fails``.
    """
    by: dict[str, dict] = {}
    for k, td in enumerate(trials):
        th, _, _ = rows.eval(k, td.t_full - offsets[k])
        om = rows.eval_rate(k, td.t_full_w - offsets[k])
        e_th = float(np.max(np.abs(td.theta_full - th)))
        e_om = float(np.max(np.abs(td.omega_full_w - om))) if om.size else 0.0
        d = by.setdefault(td.kin.profile_id, {"profile_id": td.kin.profile_id, "omegas": [], "e_th": 0.0,
                                              "e_om": 0.0, "rotor": [], "n": 0,
                                              "fitted": td.kin.trial_id not in excluded})
        d["omegas"].append(td.kin.omega_launch_rad_s)
        d["e_th"], d["e_om"] = max(d["e_th"], e_th), max(d["e_om"], e_om)
        d["rotor"].append(rows.peak_rotor_speed(k))
        d["n"] += 1
    out = []
    for d in by.values():
        out.append({"profile_id": d["profile_id"], "launch_omega_rad_s": float(np.median(d["omegas"])),
                    "max_angle_error_rad": d["e_th"], "max_omega_error_rad_s": d["e_om"],
                    "peak_rotor_speed_m_s": float(np.mean(d["rotor"])), "n_trials": d["n"],
                    "fitted": d["fitted"],
                    "fails": bool(d["e_th"] > angle_tol or d["e_om"] > omega_tol)})
    return sorted(out, key=lambda p: p["launch_omega_rad_s"])


def regime(profiles: Sequence[dict], angle_tol: float, omega_tol: float) -> dict:
    """The failing regime of :func:`profile_errors`' profiles (a JSON-ready dict with a one-line ``summary``).

    ``model_fails_below_launch_omega_rad_s`` and ``..._rotor_speed_m_s`` are the largest launch rate
    and peak rotor speed of a failing profile (None when none fails); ``low_speed_regime`` is True
    when every failing profile is slower than some explained one.
    """
    fails = [p for p in profiles if p["fails"]]
    passes = [p for p in profiles if not p["fails"]]
    out = {"angle_tol_rad": angle_tol, "omega_tol_rad_s": omega_tol,
           "failing_profiles": [p["profile_id"] for p in fails]}
    if not fails:
        out.update(model_fails_below_launch_omega_rad_s=None, model_fails_below_rotor_speed_m_s=None,
                   summary=f"the fitted model explains every profile (angle error <= {angle_tol:g} rad, "
                           f"rate error <= {omega_tol:g} rad/s)")
        return out
    w_fail = max(p["launch_omega_rad_s"] for p in fails)
    v_fail = max(p["peak_rotor_speed_m_s"] for p in fails)
    above_ok = [p for p in passes if p["launch_omega_rad_s"] > w_fail]
    low = all(p["launch_omega_rad_s"] <= w_fail for p in fails) and bool(above_ok)
    out.update(model_fails_below_launch_omega_rad_s=float(w_fail), model_fails_below_rotor_speed_m_s=float(v_fail),
               low_speed_regime=bool(low and len(above_ok) >= 1),
               summary=(f"below about {w_fail:.1f} rad/s launch speed ({v_fail:.2f} m/s peak rotor speed) the "
                        f"fitted model no longer explains the data: {len(fails)} of {len(profiles)} profiles exceed "
                        f"{angle_tol:g} rad or {omega_tol:g} rad/s"
                        + ("" if above_ok else "; no profile above it is explained either")))
    return out
