"""Fit time of ``sysid.identify.trial_fit.TrialFitter`` on the bundled dataset (20 profiles x 5 trials), with a baseline.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_fit.py [--dataset datasets/virtual-rig-v1]
        [--starts 1] [--baseline-max-nfev N | --full] [--ref-rtol 1e-10]

Ours: :class:`sysid.identify.trial_fit.TrialFitter` (batched torch simulator, one call per residual evaluation,
offset columns of the Jacobian in closed form).

Baseline, run for real on the same data, from the same start: :func:`scipy.optimize.least_squares`
(``method="trf"``, ``jac="2-point"`` with ``diff_step`` = our ``fd_step``, the same loss, ``f_scale``,
``x_scale``, bounds, fitted names, scaled-log parameters and per-trial offsets in ms as free
parameters, and the same static >= coulomb penalty row) whose residual function simulates every
trial with the solve_ivp reference (:func:`sysid.solver.reference.simulate_reference`, one trial at a
time) and samples its dense trajectory at the trial's residual times shifted by its offset, exactly
the samples of :meth:`TrialFitter._residuals`. The reference simulations of one parameter set are
kept (a few sets), so that the finite-difference columns of the offsets (which only shift the
sample times) cost no simulation, and a trial whose parameters and offset are unchanged is not
re-sampled: one Jacobian costs ``n_params`` x ``n_trials`` simulations.

The data, the start offsets (after our fitter's offset-only alignment at the start parameters)
and the count of our Jacobians are read from the fitter's own run by wrapping its private
methods, so that both optimisers start from the identical point; the fitter itself is unchanged.

``--baseline-max-nfev N`` (default 8) stops the baseline after N residual evaluations (scipy's
``max_nfev``, which for "trf" does not count the finite-difference calls); the table then gives its
measured time per residual evaluation and per Jacobian and projects the time to do as many
evaluations and Jacobians as our fit did. ``--full`` (or ``--baseline-max-nfev 0``) runs it with
our fitter's budget (``max_nfev`` = 60) to convergence. Printed last: one JSON line.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from collections import OrderedDict

import numpy as np
import torch

from sysid.data.dataset import load_dataset
from sysid.identify.trial_fit import TrialFitter
from sysid.model.params import load_params
from sysid.solver.reference import RefCommand, simulate_reference

MS = 1e-3


class _Recorder:
    """Wraps a fitter's private steps to read its data, start offsets, and simulation timings."""

    def __init__(self, fitter: TrialFitter):
        self.data = None
        self.off_init = None
        self.sim_calls: list[tuple[int, float]] = []     # (parameter sets, seconds)
        prepare, offsets_only, simulate = fitter._prepare, fitter._fit_offsets_only, fitter._simulate

        def _prepare(dataset):
            out = prepare(dataset)
            self.data = out[0]
            return out

        def _fit_offsets_only(data, rows, base, off0):
            out = offsets_only(data, rows, base, off0)
            if self.off_init is None:          # the first call: the start offsets of the fit
                self.off_init = out.copy()
            return out

        def _simulate(specs, values):
            t0 = time.perf_counter()
            out = simulate(specs, values)
            self.sim_calls.append((int(np.atleast_2d(values).shape[0]), time.perf_counter() - t0))
            return out

        fitter._prepare, fitter._fit_offsets_only, fitter._simulate = _prepare, _fit_offsets_only, _simulate


class Baseline:
    """Residuals of the fit with the reference model: ``fun(z)``, ``z = [log(p / p0), offsets - off_init [ms]]``."""

    def __init__(self, fitter: TrialFitter, data, off_init: np.ndarray, rtol: float, atol: float):
        self.f, self.data, self.off_init = fitter, data, np.asarray(off_init, float)
        self.names, self.start = fitter.fit_names, fitter._start
        self.n_p, self.n_t = len(self.names), len(data)
        self.cmds = [RefCommand.from_profile(td.spec.to_profile()) for td in data]
        self.t_end = fitter._t_end
        self.rtol, self.atol = rtol, atol
        self.cache: OrderedDict = OrderedDict()        # physical values -> per-trial samplers
        self.n_sets = 0                                # parameter sets simulated (n_trials each)
        self.t_sim = 0.0
        self.fd_calls, self.t_fd, self.fev_calls, self.t_fev = 0, 0.0, 0, 0.0
        self._base = None
        self._blocks = None          # (values key, offsets, per-trial residual blocks) of the last base point
        p = fitter.params
        self.c0, self.s0 = float(p.friction.coulomb), float(p.friction.static)
        self.fr = [self.names.index(n) if n in self.names else -1 for n in ("friction.coulomb", "friction.static")]

    def _samplers(self, vals: np.ndarray):
        key = vals.tobytes()
        if key in self.cache:
            self.cache.move_to_end(key)
            return self.cache[key]
        t0 = time.perf_counter()
        p = self.f.params.replace(**{n: float(v) for n, v in zip(self.names, vals)})
        out = [simulate_reference("rotor", p, c, t_end=self.t_end, rtol=self.rtol, atol=self.atol, dense=True)["sample"]
               for c in self.cmds]                                          # one trial at a time
        self.t_sim += time.perf_counter() - t0
        self.n_sets += 1
        self.cache[key] = out
        while len(self.cache) > self.n_p + 2:
            self.cache.popitem(last=False)
        return out

    def _penalty(self, vals):
        c = vals[self.fr[0]] if self.fr[0] >= 0 else self.c0
        s = vals[self.fr[1]] if self.fr[1] >= 0 else self.s0
        return 1e3 * max(0.0, (c - s) / max(s, 1e-9))

    def residuals(self, z: np.ndarray, keep: bool = True) -> np.ndarray:
        """Stacked residuals at ``z``; a trial whose values and offset equal the last kept point's is reused."""
        vals = self.start * np.exp(z[:self.n_p])
        off = self.off_init + z[self.n_p:] * MS
        samplers = self._samplers(vals)
        key = vals.tobytes()
        old = self._blocks if (self._blocks is not None and self._blocks[0] == key) else None
        blocks = []
        for k, (td, sample, o) in enumerate(zip(self.data, samplers, off)):   # as TrialFitter._residuals
            if old is not None and old[1][k] == o:
                blocks.append(old[2][k])
                continue
            th, _ = sample(td.t - o)
            _, om = sample(td.t_w - o)
            blocks.append(np.concatenate([(td.theta - th) / self.f.angle_scale, (td.omega_w - om) / self.f.rate_scale]))
        if keep:
            self._blocks = (key, off.copy(), blocks)
        return np.concatenate(blocks + [[self._penalty(vals)]])

    def fun(self, z: np.ndarray) -> np.ndarray:
        """Residuals, timed apart for finite-difference calls (x differs from the last base point in one entry)."""
        t0 = time.perf_counter()
        is_fd = self._base is not None and int(np.count_nonzero(z != self._base)) == 1
        out = self.residuals(z, keep=not is_fd)
        dt = time.perf_counter() - t0
        if is_fd:
            self.fd_calls, self.t_fd = self.fd_calls + 1, self.t_fd + dt
        else:
            self._base = z.copy()
            self.fev_calls, self.t_fev = self.fev_calls + 1, self.t_fev + dt
        return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dataset", default="datasets/virtual-rig-v1")
    ap.add_argument("--starts", type=int, default=1)
    ap.add_argument("--baseline-max-nfev", type=int, default=8, metavar="N",
                    help="baseline residual evaluations (0: to convergence, with our max_nfev)")
    ap.add_argument("--full", action="store_true", help="same as --baseline-max-nfev 0")
    ap.add_argument("--ref-rtol", type=float, default=1e-10, help="solve_ivp rtol of the reference (atol = rtol/100)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    from scipy.optimize import least_squares

    params = load_params().replace(**{"friction.law": "stribeck"})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = load_dataset(args.dataset)

    # ------------------------------------------------------------------ ours
    f = TrialFitter(params, n_starts=args.starts)
    rec = _Recorder(f)
    t0 = time.perf_counter()
    f.fit(ds)
    t_fit = time.perf_counter() - t0
    n_p = len(f.fit_names)
    n_t = f.report_["n_trials_fitted"]
    jac_calls = [s for k, s in rec.sim_calls if k == n_p + 1]
    fev_calls = [s for k, s in rec.sim_calls if k == 1]
    ours = {"fit_s": t_fit, "nfev": f.nfev_, "njev": len(jac_calls), "cost": f.cost_, "converged": f.converged_,
            "per_fev_s": float(np.mean(fev_calls)), "per_jac_s": float(np.mean(jac_calls)),
            "estimates": f.estimates_}

    # ------------------------------------------------------------------ baseline
    full = args.full or args.baseline_max_nfev <= 0
    max_nfev = f.max_nfev if full else args.baseline_max_nfev
    base = Baseline(f, rec.data, rec.off_init, args.ref_rtol, args.ref_rtol / 100)
    lo_p, hi_p = f._zbounds()
    lo = np.concatenate([lo_p, np.full(n_t, -f.offset_range_s / MS)])
    hi = np.concatenate([hi_p, np.full(n_t, f.offset_range_s / MS)])
    t0 = time.perf_counter()
    res = least_squares(base.fun, np.zeros(n_p + n_t), jac="2-point", diff_step=f.fd_step, bounds=(lo, hi),
                        loss=f.loss, f_scale=1.0, x_scale=1.0, max_nfev=max_nfev, method="trf")
    t_base = time.perf_counter() - t0
    per_fev = base.t_fev / max(base.fev_calls, 1)
    per_jac = base.t_fd / max(res.njev, 1)
    proj = ours["nfev"] * per_fev + ours["njev"] * per_jac
    est_b = {n: float(v) for n, v in zip(f.fit_names, f._start * np.exp(res.x[:n_p]))}
    bl = {"time_s": t_base, "nfev": int(res.nfev), "njev": int(res.njev), "status": int(res.status),
          "cost": float(res.cost), "per_fev_s": per_fev, "per_jac_s": per_jac, "projected_s": proj,
          "reference_sims": base.n_sets * n_t, "full": full, "estimates": est_b, "ref_rtol": args.ref_rtol}

    # ------------------------------------------------------------------ table
    def row(label, a, b, ratio=True):
        r = f"{b / a:>9.1f}x" if ratio and isinstance(a, float) and a > 0 else ""
        fa = f"{a:>20.4g}" if isinstance(a, float) else f"{str(a):>20s}"
        fb = f"{b:>24.4g}" if isinstance(b, float) else f"{str(b):>24s}"
        print(f"{label:34s}{fa}{fb}{r}")

    print(f"dataset {args.dataset}: {n_t} trials fitted, {n_p} parameters + {n_t} offsets; "
          f"torch threads {torch.get_num_threads()}")
    print(f"{'':34s}{'ours (batched torch)':>20s}{'baseline (solve_ivp+FD)':>24s}{'base/ours':>10s}")
    row("residual evaluations (nfev)", ours["nfev"], bl["nfev"], False)
    row("Jacobians (njev)", ours["njev"], bl["njev"], False)
    row("one residual evaluation [s]", ours["per_fev_s"], per_fev)
    row("one Jacobian [s]", ours["per_jac_s"], per_jac)
    row("time run [s]", t_fit, t_base, False)
    row("fit to ours' nfev + njev [s]", t_fit, proj)
    row("final cost", ours["cost"], bl["cost"], False)
    for n in f.fit_names:
        row(f"  {n}", ours["estimates"][n], est_b[n], False)
    how = "to convergence" if full else f"stopped at max_nfev={max_nfev}"
    print(f"baseline {how} (status {res.status}: {res.message}); {bl['reference_sims']} reference simulations "
          f"(rtol {args.ref_rtol:g}); projected = ours' nfev x baseline per-evaluation + ours' njev x baseline "
          f"per-Jacobian; ours converged {f.converged_}; regime: {f.regime_['summary']}")
    print(json.dumps({"bench": "fit", "ours": ours, "baseline": bl, "ratio_projected": proj / t_fit,
                      "ratio_per_jacobian": per_jac / ours["per_jac_s"]}))


if __name__ == "__main__":
    main()
