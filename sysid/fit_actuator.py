"""Command-line fit of an actuator bench record: mass, viscous and dry friction, force offset.

Usage::

    python -m sysid.fit_actuator (--csv FILE | --mat FILE) [--columns t_s,force_N,position_m]
        [--friction {coulomb,stribeck}] [--asymmetric] [--no-offset] [--validate FILE]
        [--filter {butterworth,savgol}] [--cutoff HZ] [--window S] [--decimation Q] [--trim N]
        [--hold {none,zoh}] [--refine {none,output_error}] [--cov {ols,hac}]
        --out RUN_DIR [--force]

The record is read by its extension, whichever of ``--csv`` / ``--mat`` names it: ``.mat``
(MATLAB; the EMPS benchmark's variables ``t, qm, qg, vir, gtau, kp, kv`` are recognised, force
``gtau * vir``) or CSV with the columns ``--columns TIME,FORCE,POSITION`` [s, N, m]. The model
``m xdd = u - c xd - F_f(xd) - offset`` is fitted by IDIM-LS (filter, central differences,
parallel decimation, least squares), optionally refined by closed-loop output error (DIDIM); see
:mod:`sysid.identify.actuator`, of which this module is a thin layer.

Writes, atomically, into a fresh ``RUN_DIR`` (an existing one only with ``--force``):

* ``report.json``: ``estimates`` (name -> ``{value, std, ci95}``; ``units`` beside), ``fit``
  (relative RMS errors on the fitted record: ``force_relative_error`` of the inverse model and,
  from re-simulating the record, ``simulation.position_relative_error`` and, in closed loop,
  ``simulation.force_relative_error``), ``cross_test`` (the same on ``--validate``, else
  ``null``), ``reference`` (the published EMPS values, errors and percent differences, when the
  record is EMPS; else ``null``), ``correlation``, ``method``, ``record``, ``converged``;
* ``fit.png``: measured against predicted force on the fitted record and the position against
  its re-simulation; the same for the cross-test record.

Bad input (a missing file or column, NaN, non-monotonic time, too short a record, an existing
``RUN_DIR`` without ``--force``, a bad option value) exits with status 2 and one line on stderr.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Optional, Sequence

from sysid._cli import ArgumentParser, AtomicOutputs, check_output_files, parse_float, run_cli
from sysid._errors import InputError
from sysid._defaults import FRICTION_LAWS

# the library (scipy, torch) is imported by the functions that use it, after the arguments parsed
if TYPE_CHECKING:
    from sysid.identify.actuator import ActuatorIdentifier, ActuatorRecord

__all__ = ["main", "build_parser", "build_report", "PROG"]

PROG = "python -m sysid.fit_actuator"


def build_parser() -> ArgumentParser:
    """The argument parser of ``python -m sysid.fit_actuator``."""
    ap = ArgumentParser(prog=PROG, description="Fit mass, viscous and dry friction and a force offset to an "
                                               "actuator record by IDIM-LS (and optionally DIDIM).")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--csv", metavar="FILE", help="the record: CSV, or a .mat file (read by its extension)")
    src.add_argument("--mat", metavar="FILE", help="the record as a MATLAB .mat file (EMPS layout or --columns)")
    ap.add_argument("--columns", default=None, metavar="T,F,X",
                    help="time [s], force [N] and position [m] column names (default t_s,force_N,position_m)")
    ap.add_argument("--friction", choices=FRICTION_LAWS, default="coulomb", help="friction law (default coulomb)")
    ap.add_argument("--asymmetric", action="store_true",
                    help="separate friction coefficients for positive and negative velocity (no offset)")
    ap.add_argument("--no-offset", action="store_true", help="fit no constant force offset")
    ap.add_argument("--validate", default=None, metavar="FILE", help="held-out record for the cross-test")
    ap.add_argument("--filter", choices=("butterworth", "savgol"), default="butterworth",
                    help="zero-phase position filter (default butterworth)")
    ap.add_argument("--cutoff", default=None, metavar="HZ", help="Butterworth cut-off [Hz] (default 100)")
    ap.add_argument("--order", default=None, metavar="N", help="Butterworth order (default 4)")
    ap.add_argument("--window", default=None, metavar="S", help="Savitzky-Golay window [s] (default 0.011)")
    ap.add_argument("--decimation", default=None, metavar="Q", help="parallel decimation factor (default 10; 1: none)")
    ap.add_argument("--trim", default=None, metavar="N", help="samples dropped at each end (default 50)")
    ap.add_argument("--hold", choices=("none", "zoh"), default="none",
                    help="'zoh': the force samples are a command held over each sample (default none)")
    ap.add_argument("--refine", choices=("none", "output_error"), default="none",
                    help="'output_error': DIDIM refinement by closed-loop simulation")
    ap.add_argument("--cov", choices=("ols", "hac"), default="ols",
                    help="standard errors: 'ols' sigma^2 (W^T W)^-1, or 'hac' Newey-West")
    ap.add_argument("--out", required=True, metavar="RUN_DIR", help="output folder (created)")
    ap.add_argument("--force", action="store_true", help="write into an existing RUN_DIR")
    return ap


def _int(text: Optional[str], what: str, default: int, lo: int) -> int:
    if text is None:
        return default
    try:
        value = int(text)
    except ValueError:
        raise InputError(f"{what} must be an integer, got {text!r}") from None
    if value < lo:
        raise InputError(f"{what} must be >= {lo}, got {text}")
    return value


def _out_dir(text: str, force: bool) -> Path:
    if not text.strip():
        raise InputError("--out: empty path")
    p = Path(text)
    if p.exists():
        if not p.is_dir():
            raise InputError(f"--out: {text!r} exists and is not a folder")
        if not force:
            raise InputError(f"--out: {text!r} already exists (use --force to write into it)")
    return p


def _load(path: str, columns: Optional[str]) -> ActuatorRecord:
    """:func:`load_record`, its advice on missing columns given as this command's flag."""
    from sysid.identify.actuator import ColumnsError, load_record

    try:
        return load_record(path, columns)
    except ColumnsError as exc:
        raise InputError(f"{exc.problem}; name the time, force and position {exc.what} with --columns "
                         "TIME,FORCE,POSITION") from None


def _estimator(args) -> ActuatorIdentifier:
    from sysid.identify.actuator import ActuatorIdentifier, Butterworth, SavitzkyGolay

    if args.filter == "butterworth":
        if args.window is not None:
            raise InputError("--window applies to --filter savgol only")
        cutoff = 100.0 if args.cutoff is None else parse_float(args.cutoff, "--cutoff")
        filt = Butterworth(cutoff, _int(args.order, "--order", 4, 1))
    else:
        if args.cutoff is not None or args.order is not None:
            raise InputError("--cutoff and --order apply to --filter butterworth only")
        filt = SavitzkyGolay(0.011 if args.window is None else parse_float(args.window, "--window"))
    return ActuatorIdentifier(friction=args.friction, asymmetric=args.asymmetric,
                              offset=False if args.no_offset else None, filter=filt,
                              decimation=_int(args.decimation, "--decimation", 10, 1),
                              trim=_int(args.trim, "--trim", 50, 0), hold=args.hold, refine=args.refine,
                              cov_type=args.cov)


# ----------------------------------------------------------------------------- report
def _record_info(rec: ActuatorRecord, path: str) -> dict:
    return {"path": path, "name": rec.name, "layout": rec.layout, "n_samples": rec.n, "dt_s": rec.dt,
            "duration_s": float(rec.t[-1] - rec.t[0]), "closed_loop": rec.closed_loop}


def _reference(est: ActuatorIdentifier, fit_errors: dict, cross: Optional[dict]) -> dict:
    from sysid.identify.actuator import EMPS_REFERENCE

    key = "asymmetric" if est.asymmetric else "symmetric"
    ref = EMPS_REFERENCE[key]
    common = [k for k in est.param_names_ if k in ref["estimates"]]
    out = {
        "source": EMPS_REFERENCE["source"],
        "model": f"{key} Coulomb + viscous friction" + ("" if est.asymmetric else " + offset")
                 + ", IDIM-LS fitted on DATA_EMPS.mat",
        "estimates": ref["estimates"],
        "percent_difference": {k: 100.0 * (est.params_[k] / ref["estimates"][k]["value"] - 1.0) for k in common},
        "fit_force_relative_error": {"published": ref["fit_force_relative_error"],
                                     "this_fit": fit_errors["force_relative_error"]},
    }
    if est.friction != "coulomb":
        out["note"] = ("the reference model has Coulomb friction: the Stribeck fit's coulomb level is the "
                       "high-speed one and is not the same quantity")
    if "cross_test_force_relative_error" in ref:
        out["cross_test_force_relative_error"] = {
            "published": ref["cross_test_force_relative_error"],
            "this_fit": None if cross is None else cross["force_relative_error"]}
        sim = ref["simulation_force_relative_error"]
        out["simulation_force_relative_error"] = {
            "published": sim,
            "this_fit": {"estimation": fit_errors["simulation"]["force_relative_error"],
                         "cross_test": None if cross is None else cross["simulation"]["force_relative_error"]}}
    return out


def build_report(est: ActuatorIdentifier, record: ActuatorRecord, record_path: str,
                 validate: Optional[ActuatorRecord] = None, validate_path: Optional[str] = None) -> dict:
    """The ``report.json`` content of a fitted estimator (see the module docstring).

    Parameters
    ----------
    est : ActuatorIdentifier
        Fitted on ``record``.
    record : ActuatorRecord
        The estimation record.
    record_path : str
        Its path, as given.
    validate : ActuatorRecord, optional
        The held-out record of the cross-test.
    validate_path : str, optional
        Its path, as given.
    """
    names = est.param_names_
    fit_errors = est.errors(record)
    cross = None
    if validate is not None:
        cross = dict(est.errors(validate), record=_record_info(validate, validate_path))
    method = est.describe()
    method.update(regression_rows=est.n_samples_, condition_number=est.condition_number_,
                  residual_std_N=est.sigma_, residual_lag1_autocorr=est.residual_lag1_autocorr_,
                  note="std and ci95 assume uncorrelated residuals (cov 'ols'); the residuals are correlated "
                       "(residual_lag1_autocorr), so they are optimistic; '--cov hac' gives Newey-West ones")
    if est.refine != "none":
        method["ls_estimates"] = est.ls_params_
        method["refine_history"] = est.refine_history_
    from sysid.identify.actuator import PARAM_UNITS

    report = {
        "tool": PROG,
        "record": _record_info(record, record_path),
        "model": {"equation": "m*xdd = u - c*xd - F_f(xd) - offset", "friction": est.friction,
                  "asymmetric": est.asymmetric, "parameters": list(names)},
        "converged": bool(est.converged_),
        "estimates": {k: {"value": est.params_[k], "std": est.std_[k], "ci95": list(est.ci95_[k])} for k in names},
        "units": {k: PARAM_UNITS[k] for k in names},
        "correlation": {"names": list(names), "matrix": est.corr_.tolist()},
        "fit": fit_errors,
        "cross_test": cross,
        "method": method,
        "reference": _reference(est, fit_errors, cross) if record.layout == "emps" else None,
    }
    return report


# ----------------------------------------------------------------------------- main
def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``python -m sysid.fit_actuator`` (see the module docstring)."""
    args = build_parser().parse_args(argv)
    from sysid.identify.actuator import PARAM_UNITS
    from sysid.plotting.actuator import fit_figure

    out_dir = _out_dir(args.out, args.force)
    est = _estimator(args)
    path = args.csv if args.csv is not None else args.mat
    inputs = {"--csv" if args.csv is not None else "--mat": path, "--validate": args.validate}
    check_output_files(out_dir, ("report.json", "fit.png"), "--out", inputs)
    record = _load(path, args.columns)
    validate = _load(args.validate, args.columns) if args.validate is not None else None

    est.fit(record)
    report = build_report(est, record, path, validate, args.validate)
    text = json.dumps(report, indent=2, allow_nan=False) + "\n"
    fig = fit_figure(est, record, validate)
    with AtomicOutputs(inputs=inputs) as out:
        out.stage(out_dir / "report.json", lambda tmp: tmp.write_text(text), what="--out")
        out.stage(out_dir / "fit.png", lambda tmp: fig.savefig(tmp, format="png", dpi=110), what="--out")

    lines = [f"{record.name}: {est.friction}{' asymmetric' if est.asymmetric else ''} friction, "
             f"{est.n_samples_} regression rows" + ("" if est.converged_ else " (NOT converged)")]
    for k in est.param_names_:
        lines.append(f"  {k:18s} {est.params_[k]:12.6g} +- {est.std_[k]:.3g} {PARAM_UNITS[k]}")
    lines.append(f"  fit force relative error {100 * report['fit']['force_relative_error']:.2f} %")
    if report["cross_test"] is not None:
        lines.append(f"  cross-test force relative error {100 * report['cross_test']['force_relative_error']:.2f} %"
                     f" ({validate.name})")
    lines.append(f"wrote {out_dir / 'report.json'}, {out_dir / 'fit.png'}")
    sys.stdout.write("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    run_cli(main)
