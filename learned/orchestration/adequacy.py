"""Does the fitted physics explain the data, and where do its fitted parameters absorb model error?

A least-squares fit always returns parameters; when the physics lacks an effect the rig has (the
stick-slip of the low-speed friction, a film that delays every launch), the fit bends the
parameters it has (a Coulomb level, a damping) to soak up what it can. Those values are then
effective, not the rig's, and a table solved on the physics alone inherits the rest of the error.

:func:`model_adequacy` reads it from the fit's own per-profile check (``report.json``'s
``profiles``: a profile "fails" when its largest angle or rate error over its trials exceeds the
regime tolerances, :mod:`sysid.identify.regimes`):

* **absorbs**: some of the profiles the fit was fitted *to* fail: the optimum is a compromise over
  data the physics cannot explain, so the parameters carry model error;
* **explains, except**: only profiles left out of the fit (``fit.exclude_below``) fail: the
  parameters come from where the physics holds, and the model error is confined to the others;
* with a round's correction (``export/correction.json``) and recordings: the hybrid model's
  remaining error on the recorded table against the rig's repeatability.

The residual network and the recordings carry what the physics does not: the tables are solved on
the hybrid model and each round re-aims its targets from what the rig did.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Optional

__all__ = ["model_adequacy"]


def _fmt_params(estimates: Mapping[str, Any]) -> str:
    return ", ".join(f"{k} {float(v['value']):.4g}" for k, v in (estimates or {}).items()
                     if isinstance(v, Mapping) and v.get("value") is not None)


def model_adequacy(fit: Optional[Mapping[str, Any]], correction: Optional[Mapping[str, Any]] = None,
                   repeatability: Optional[Mapping[str, Any]] = None) -> Optional[dict]:
    """``{"absorbs": bool, "n_profiles", "n_fitted", "n_fitted_failing", "n_failing", "summary": str,
    "recorded": {...} or None}`` from a fit's ``report.json`` content (module notes); None without one.

    ``correction``: the hybrid table's ``correction.json`` (``moved_*_median``: the median
    ``|recorded - model|`` over the recorded profiles); ``repeatability``: the recordings'
    (:func:`learned.orchestration.rounds.repeatability`).
    """
    if not fit or not fit.get("profiles"):
        return None
    profiles = list(fit["profiles"])
    fitted = [p for p in profiles if p.get("fitted")]
    failing = [p for p in profiles if p.get("fails")]
    fitted_failing = [p for p in fitted if p.get("fails")]
    regime = fit.get("regime") or {}
    tol = f"{regime.get('angle_tol_rad', 0.1):g} rad or {regime.get('omega_tol_rad_s', 10.0):g} rad/s"
    absorbs = bool(fitted_failing)
    if absorbs:
        summary = (f"The fitted physics does not explain {len(fitted_failing)} of the {len(fitted)} profiles it was "
                   f"fitted to (errors beyond {tol}): the rig has an effect the physics lacks, and the fitted "
                   f"parameters ({_fmt_params(fit.get('estimates'))}) are effective values that absorb part of "
                   "it, not the rig's own. The residual network and the recordings carry the rest: the tables "
                   "are solved on the hybrid model, and each round re-aims its targets from what the rig did.")
        below = regime.get("model_fails_below_launch_omega_rad_s")
        above = [p for p in profiles if below is not None and (p.get("launch_omega_rad_s") or 0.0) >= float(below)]
        if above and not any(p.get("fails") for p in above):
            summary += (f" To keep the parameters physical, fit only where the physics holds "
                        f"(fit.exclude_below {float(below):.1f} rad/s: {len(above)} profiles).")
        else:
            summary += " No range of launch speeds is explained by the physics alone."
    elif failing:
        summary = (f"The fitted physics explains the {len(fitted)} profiles it was fitted to; {len(failing)} "
                   f"profiles left out of the fit (below fit.exclude_below) exceed {tol}: the residual network "
                   "and the recordings carry the model error there.")
    else:
        summary = f"The fitted physics explains every profile within {tol}."
    recorded = None
    if correction and correction.get("moved_omega_median_rad_s") is not None:
        ew, et = float(correction["moved_omega_median_rad_s"]), correction.get("moved_t_median_s")
        sw = (repeatability or {}).get("omega_sd_median_rad_s")
        st = (repeatability or {}).get("t_sd_median_s")
        recorded = {"median_abs_error_omega_rad_s": ew, "median_abs_error_t_s": et,
                    "repeatability_omega_rad_s": sw, "repeatability_t_s": st}
        part = f" On the recorded table the model misses the rig by a median {ew:.2f} rad/s"
        if et is not None:
            part += f" and {float(et) * 1e3:.2f} ms"
        if sw:
            part += f" ({ew / float(sw):.1f}x the rig's repeatability of {float(sw):.2f} rad/s"
            part += f", {float(et) / float(st):.1f}x its {float(st) * 1e3:.2f} ms)" if (et is not None and st) else ")"
        summary += part + "; the correction re-aims each target by its own."
    return {"absorbs": absorbs, "n_profiles": len(profiles), "n_fitted": len(fitted),
            "n_fitted_failing": len(fitted_failing), "n_failing": len(failing), "summary": summary,
            "recorded": recorded}
