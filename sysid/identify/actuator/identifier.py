"""The IDIM-LS estimator of the actuator model, with the optional DIDIM refinement.

:class:`ActuatorIdentifier` follows the scikit-learn contract: hyperparameters in ``__init__``
(checked there), ``fit(records) -> self``, learned attributes ending in ``_``,
:class:`~sysid.NotFittedError` before ``fit``, ``score`` and ``simulate`` to check the fit. The
method (filter, trim, parallel decimation, least squares, covariance, output-error refinement)
is described in :mod:`sysid.identify.actuator`.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence, Union

import numpy as np
from scipy import optimize, stats

from sysid._errors import InputError, NotFittedError, finite_float
from sysid.identify.actuator.basis import Basis, Regression
from sysid.identify.actuator.filters import Butterworth, SavitzkyGolay, decimate, decimation_stages
from sysid.identify.actuator.plant import ActuatorSimulation, simulate_actuator
from sysid.identify.actuator.records import ActuatorRecord
from sysid.identify.actuator.reference import relative_error

__all__ = ["ActuatorIdentifier"]

_REFINE = ("none", "output_error")
_HOLD = ("none", "zoh")
_COV = ("ols", "hac")
Records = Union[ActuatorRecord, Sequence[ActuatorRecord]]


class ActuatorIdentifier:
    r"""IDIM-LS identification of ``m xdd = u - c xd - F_f(xd) - offset`` (module docstring).

    Parameters
    ----------
    friction : {"coulomb", "stribeck"}
        Dry-friction law: ``F_c sign(xd)``, or the Stribeck curve ``sign(xd) [F_c + (F_s - F_c)
        exp(-(xd / v_s)^2)]`` fitted by nonlinear least squares.
    asymmetric : bool
        Separate viscous, Coulomb (and static) coefficients for positive and negative velocity.
    offset : bool, optional
        Fit the constant force offset [N] (default: for symmetric friction; it cannot be told
        apart from asymmetric Coulomb friction).
    filter : Butterworth or SavitzkyGolay, optional
        Zero-phase position filter and differentiator (default ``Butterworth(100.0, 4)``: the EMPS
        benchmark's recipe).
    decimation : int
        Parallel-decimation factor of the regressor and force (1: none; default 10, the
        benchmark's). A product of factors up to 13.
    trim : int
        Samples dropped at each end of a record after the position filter [samples] (default 50).
    hold : {"none", "zoh"}
        How the recorded force sample ``u_k`` relates to the motion. ``"none"`` (the benchmark's
        recipe): ``u_k`` is the force at ``t_k``. ``"zoh"``: ``u_k`` is a command held over
        ``[t_k, t_{k+1})`` (a DAC, a digital drive), so the force that matches the centred
        derivatives at ``t_k`` is ``(u_{k-1} + u_k) / 2``; without this, the half-sample lead of
        the force biases the viscous coefficient by about ``-m omega^2 dt / 2`` (a few percent on a
        light, fast actuator). The output-error refinement always treats the force as held.
    refine : {"none", "output_error"}
        ``"output_error"``: DIDIM refinement by closed-loop simulation (records with a controller).
    cov_type : {"ols", "hac"}
        ``"ols"``: ``sigma^2 (W^T W)^-1``; ``"hac"``: Newey-West (Bartlett kernel, lag
        ``floor(4 (N/100)^(2/9))``), robust to the correlation of the residuals.
    max_iter : int
        Most DIDIM iterations (``refine="output_error"``).
    tol : float
        DIDIM stops when no parameter changes by more than ``tol`` times its standard error.

    Attributes
    ----------
    params_ : dict[str, float]
        Estimates by name (:func:`parameter_names`), SI units (:data:`PARAM_UNITS`).
    coef_ : ndarray, shape (p,)
        The same values in the order of ``param_names_``.
    param_names_ : tuple of str
    std_ : dict[str, float]
        Standard errors.
    ci95_ : dict[str, tuple[float, float]]
        95 % confidence intervals ``value -/+ t_{0.975, N-p} std``.
    cov_ : ndarray, shape (p, p)
        Covariance of ``coef_``.
    corr_ : ndarray, shape (p, p)
        Correlation matrix of ``coef_``.
    residuals_ : ndarray, shape (N,)
        Force residuals ``u - W theta`` of the decimated regression [N].
    sigma_ : float
        Residual standard deviation [N].
    relative_error_ : float
        ``|u - W theta| / |u|`` on the decimated regression (the benchmark's "relative error").
    condition_number_ : float
        Condition number of the (decimated, unscaled, SI-unit) regressor, as the benchmark reports it.
    residual_lag1_autocorr_ : float
        Lag-1 autocorrelation of ``residuals_`` (0 for white residuals).
    n_samples_ : int
        Rows of the decimated regression ``N``.
    ls_params_ : dict[str, float]
        The IDIM-LS estimates (equal to ``params_`` without refinement).
    refine_history_ : list of dict
        Per DIDIM iteration: ``params`` and ``simulation_force_relative_error``.
    converged_ : bool
        Whether the nonlinear fit / DIDIM iteration converged (always True for linear LS).
    dt_ : float
        Sampling step of the (first) fitted record [s].
    """

    def __init__(self, friction: str = "coulomb", asymmetric: bool = False, offset: Optional[bool] = None,
                 filter: Union[Butterworth, SavitzkyGolay, None] = None, decimation: int = 10, trim: int = 50,
                 hold: str = "none", refine: str = "none", cov_type: str = "ols", max_iter: int = 20,
                 tol: float = 0.01) -> None:
        Basis.check(friction, asymmetric, offset)
        if filter is None:
            filter = Butterworth()
        if not isinstance(filter, (Butterworth, SavitzkyGolay)):
            raise InputError(f"filter must be a Butterworth or SavitzkyGolay instance, got {filter!r}")
        for name, value, lo in (("decimation", decimation, 1), ("trim", trim, 0), ("max_iter", max_iter, 1)):
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < lo:
                raise InputError(f"{name} must be an integer >= {lo}, got {value!r}")
        decimation_stages(int(decimation))
        if hold not in _HOLD:
            raise InputError(f"hold must be one of {', '.join(_HOLD)}, got {hold!r}")
        if refine not in _REFINE:
            raise InputError(f"refine must be one of {', '.join(_REFINE)}, got {refine!r}")
        if cov_type not in _COV:
            raise InputError(f"cov_type must be one of {', '.join(_COV)}, got {cov_type!r}")
        tol = finite_float(tol, "tol")
        if tol <= 0:
            raise InputError(f"tol must be > 0, got {tol!r}")
        self.friction = friction
        self.asymmetric = bool(asymmetric)
        self.offset = offset
        self.filter = filter
        self.decimation = int(decimation)
        self.trim = int(trim)
        self.hold = hold
        self.refine = refine
        self.cov_type = cov_type
        self.max_iter = int(max_iter)
        self.tol = tol

    # ------------------------------------------------------------------ sklearn plumbing
    _HYPER = ("friction", "asymmetric", "offset", "filter", "decimation", "trim", "hold", "refine", "cov_type",
              "max_iter", "tol")

    def get_params(self, deep: bool = True) -> dict:
        """The constructor's arguments (as in scikit-learn)."""
        return {k: getattr(self, k) for k in self._HYPER}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={getattr(self, k)!r}" for k in self._HYPER)
        return f"ActuatorIdentifier({args})"

    @property
    def _basis(self) -> Basis:
        return Basis(self.friction, self.asymmetric, self.offset)

    def _check_fitted(self) -> None:
        if not hasattr(self, "params_"):
            raise NotFittedError("this ActuatorIdentifier is not fitted yet; call fit(record) first")

    def describe(self) -> dict:
        """Method settings as a JSON-ready dict (filter, decimation, trim, covariance, refinement)."""
        return {"filter": self.filter.describe(), "decimation": self.decimation, "trim_samples": self.trim,
                "hold": self.hold,
                "decimation_filter": "scipy.signal.decimate: order-8 Chebyshev I, zero phase, cut-off 0.8 fs/(2 q)"
                                     if self.decimation > 1 else None,
                "estimator": "ordinary least squares (IDIM-LS)" if self.friction == "coulomb"
                             else "nonlinear least squares (scipy.optimize.least_squares), seeded by LS on a v_s grid",
                "cov_type": self.cov_type, "refine": self.refine}

    # ------------------------------------------------------------------ regression
    @staticmethod
    def _records(records: Records) -> list[ActuatorRecord]:
        if isinstance(records, ActuatorRecord):
            return [records]
        try:
            out = list(records)
        except TypeError:
            raise TypeError(f"expected an ActuatorRecord or a sequence of them, got {type(records).__name__}") from None
        if not out or not all(isinstance(r, ActuatorRecord) for r in out):
            raise TypeError("expected an ActuatorRecord or a non-empty sequence of them")
        return out

    def _slice(self, rec: ActuatorRecord) -> slice:
        n_keep = rec.n - 2 * self.trim
        need = self.decimation * max(30, 10 * len(self._basis.names))
        if n_keep < need:
            raise InputError(f"{rec.name}: record too short: {rec.n} samples leave {max(n_keep, 0)} after trimming "
                             f"{self.trim} at each end; decimation {self.decimation} needs at least {need}")
        return slice(self.trim, rec.n - self.trim)

    def _measured_regression(self, records: list[ActuatorRecord]) -> Regression:
        parts = []
        for rec in records:
            sl = self._slice(rec)
            _, qd, qdd = self.filter.differentiate(rec.position, rec.dt)
            y = rec.force
            if self.hold == "zoh":
                y = np.concatenate([y[:1], 0.5 * (y[1:] + y[:-1])])   # force centred on t_k
            parts.append((qd, qdd, y, sl))
        return self._regression(parts)

    def _simulated_regression(self, records: list[ActuatorRecord], params: dict) -> tuple[Regression, list]:
        parts, sims = [], []
        for rec in records:
            sim = simulate_actuator(params, rec, closed_loop=True)
            dt = rec.dt
            # interval means over [t_k, t_k+1): exact for the force u_k held there
            qd = np.append(np.diff(sim.position) / dt, sim.velocity[-1])
            qdd = np.append(np.diff(sim.velocity) / dt, 0.0)
            parts.append((qd, qdd, rec.force, self._slice(rec)))
            sims.append(sim)
        return self._regression(parts), sims

    def _regression(self, parts: list) -> Regression:
        y = np.concatenate([decimate(y_full[sl], self.decimation) for _, _, y_full, sl in parts])
        return Regression(y=y, parts=parts, decimation=self.decimation)

    def _solve(self, reg: Regression, seed: Optional[dict] = None) -> tuple[dict, bool]:
        """Least-squares estimates on one regression, and whether the solver converged.

        Linear models: ``numpy.linalg.lstsq``. Stribeck: the linear parameters by LS on a grid of
        ``v_s`` (or at ``seed["stribeck_velocity"]``), then :func:`scipy.optimize.least_squares`
        (Levenberg-Marquardt, analytic Jacobian) in ``(theta_lin, log v_s)``.
        """
        basis = self._basis
        if not basis.nonlinear:
            A = reg.design(basis, None)
            _check_rank(A, basis.linear)
            lin, *_ = np.linalg.lstsq(A, reg.y, rcond=None)
            return basis.to_dict(lin, None), True
        qd_all = np.concatenate([qd[sl] for qd, _, _, sl in reg.parts])
        v_scale = float(np.percentile(np.abs(qd_all), 95)) or 1.0
        candidates = [float(seed["stribeck_velocity"])] if seed is not None else list(v_scale * np.logspace(-3, 0, 31))
        best = None
        for vs in candidates:
            A = reg.design(basis, vs)
            lin, *_ = np.linalg.lstsq(A, reg.y, rcond=None)
            sse = float(np.sum((reg.y - A @ lin) ** 2))
            if best is None or sse < best[0]:
                best = (sse, lin, vs)
        _, lin0, vs0 = best
        lin_scale = np.maximum(np.abs(lin0), 1e-6 * max(float(np.max(np.abs(lin0))), 1e-12))

        def unpack(z):
            return z[:-1] * lin_scale, math.exp(z[-1])

        def fun(z):
            lin, vs = unpack(z)
            return reg.design(basis, vs) @ lin - reg.y

        def jac(z):
            lin, vs = unpack(z)
            A = reg.design(basis, vs)
            return np.column_stack([A * lin_scale, (reg.ddesign(basis, vs) @ lin) * vs])

        z0 = np.append(lin0 / lin_scale, math.log(vs0))
        sol = optimize.least_squares(fun, z0, jac=jac, method="lm", xtol=1e-10, ftol=1e-12, max_nfev=500)
        lin, vs = unpack(sol.x)
        return basis.to_dict(lin, vs), bool(sol.success)

    def _linearise(self, reg: Regression, params: dict) -> tuple[np.ndarray, np.ndarray]:
        """Jacobian ``d(W theta)/d theta``, shape (N, p) in ``param_names_`` order, and residuals (N,)."""
        basis = self._basis
        lin, vs = basis.to_vector(params)
        A = reg.design(basis, vs)
        r = reg.y - A @ lin
        if not basis.nonlinear:
            return A, r
        J = np.column_stack([A, reg.ddesign(basis, vs) @ lin])[:, basis.order()]
        _check_rank(J, basis.names)
        return J, r

    def _store(self, params: dict, reg: Regression, records: list[ActuatorRecord]) -> None:
        names = self._basis.names
        J, r = self._linearise(reg, params)
        n, p = J.shape
        dof = max(n - p, 1)
        sigma2 = float(r @ r) / dof
        scale = np.linalg.norm(J, axis=0)            # column scaling keeps the inverse accurate
        scale[scale == 0] = 1.0
        Js = J / scale
        inv = np.linalg.inv(Js.T @ Js)
        if self.cov_type == "ols":
            cov_s = sigma2 * inv                     # sigma^2 (W^T W)^-1
        else:
            cov_s = inv @ _newey_west(Js, r) @ inv * (n / dof)
        cov = cov_s / np.outer(scale, scale)
        std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        tq = float(stats.t.ppf(0.975, dof))
        coef = np.array([params[k] for k in names])
        self.param_names_ = names
        self.coef_ = coef
        self.params_ = {k: float(params[k]) for k in names}
        self.std_ = {k: float(s) for k, s in zip(names, std)}
        self.ci95_ = {k: (float(v - tq * s), float(v + tq * s)) for k, v, s in zip(names, coef, std)}
        self.cov_ = cov
        d = np.where(std > 0, std, 1.0)
        self.corr_ = cov / np.outer(d, d)
        self.residuals_ = r
        self.sigma_ = math.sqrt(sigma2)
        self.relative_error_ = relative_error(reg.y, reg.y - r)
        self.condition_number_ = float(np.linalg.cond(J))
        self.residual_lag1_autocorr_ = float(r[1:] @ r[:-1] / (r @ r)) if r @ r > 0 else 0.0
        self.n_samples_ = int(n)
        self.dt_ = records[0].dt

    def fit(self, records: Records) -> "ActuatorIdentifier":
        """Estimate the parameters from one record or several (their regressions are stacked).

        Parameters
        ----------
        records : ActuatorRecord or sequence of ActuatorRecord
            Force [N] and position [m] records (:func:`load_record`).

        Returns
        -------
        self

        Raises
        ------
        InputError
            A record too short for the filter, trim and decimation; a regressor without full rank
            (the motion does not excite a parameter, e.g. one direction only for asymmetric
            friction); ``refine="output_error"`` on a record without a controller.
        """
        recs = self._records(records)
        if self.refine == "output_error":
            for rec in recs:
                if not rec.closed_loop:
                    raise InputError(f"{rec.name}: refine='output_error' needs a closed-loop record with its "
                                     "controller and reference (EMPS .mat with qg, kp, kv)")
        reg = self._measured_regression(recs)
        params, converged = self._solve(reg)
        self._store(params, reg, recs)
        self.ls_params_ = dict(self.params_)
        self.refine_history_ = []
        self.converged_ = converged
        if self.refine == "output_error":
            self._didim(recs)
        return self

    def _didim(self, recs: list[ActuatorRecord]) -> None:
        """DIDIM: regress the measured force on the regressor of the simulated closed loop, repeatedly."""
        params, std = dict(self.params_), dict(self.std_)
        measured = np.concatenate([r.force for r in recs])
        best = None                                  # (simulated force error, params, regression)
        converged = False
        for it in range(self.max_iter):
            try:
                reg, sims = self._simulated_regression(recs, params)
            except InputError:
                break                                # e.g. mass <= 0: keep the best so far
            err = relative_error(measured, np.concatenate([s.force for s in sims]))
            self.refine_history_.append({"iteration": it, "params": dict(params),
                                         "simulation_force_relative_error": err})
            if best is None or err < best[0]:
                best = (err, params, reg)
            elif err > 1.5 * best[0]:
                break                                # diverging
            new, _ = self._solve(reg, seed=params if self._basis.nonlinear else None)
            change = max(abs(new[k] - params[k]) / max(std[k], 1e-9 * max(abs(params[k]), 1.0)) for k in new)
            if change < self.tol:
                converged = True
                best = (err, new, reg)               # the fixed point, on the motion it simulates
                break
            params = new
        _, params, reg = best
        self._store(params, reg, recs)
        self.converged_ = converged

    # ------------------------------------------------------------------ checking the fit
    def predict_force(self, record: ActuatorRecord) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The inverse model on a record, filtered and decimated as in :meth:`fit`.

        Parameters
        ----------
        record : ActuatorRecord

        Returns
        -------
        t : ndarray, shape (N,)
            Times of the decimated samples [s].
        measured : ndarray, shape (N,)
            Measured force, decimated [N].
        predicted : ndarray, shape (N,)
            ``W theta`` [N].
        """
        self._check_fitted()
        if not isinstance(record, ActuatorRecord):
            raise TypeError(f"expected an ActuatorRecord, got {type(record).__name__}")
        reg = self._measured_regression([record])
        basis = self._basis
        lin, vs = basis.to_vector(self.params_)
        pred = reg.design(basis, vs) @ lin
        sl = reg.parts[0][3]
        t = record.t[sl][:: self.decimation][: reg.y.size]
        return t, reg.y, pred

    def score(self, record: ActuatorRecord) -> float:
        """Coefficient of determination R^2 of the inverse-model force on ``record`` (1 is perfect).

        Parameters
        ----------
        record : ActuatorRecord
        """
        _, y, pred = self.predict_force(record)
        sst = float(np.sum((y - y.mean()) ** 2))
        return 1.0 - float(np.sum((y - pred) ** 2)) / sst if sst > 0 else float("nan")

    def simulate(self, record: ActuatorRecord, closed_loop: Optional[bool] = None) -> ActuatorSimulation:
        """Simulate the fitted model on a record (:func:`simulate_actuator`).

        Parameters
        ----------
        record : ActuatorRecord
        closed_loop : bool, optional
            Default: closed loop when the record has a controller, else driven by its force. The
            open-loop simulation starts at the filtered position and velocity of the record.
        """
        self._check_fitted()
        if not isinstance(record, ActuatorRecord):
            raise TypeError(f"expected an ActuatorRecord, got {type(record).__name__}")
        closed = record.closed_loop if closed_loop is None else closed_loop
        if closed:
            return simulate_actuator(self.params_, record, closed_loop=True)
        q, qd, _ = self.filter.differentiate(record.position, record.dt)
        return simulate_actuator(self.params_, record, closed_loop=False, x0=float(q[0]), v0=float(qd[0]))

    def errors(self, record: ActuatorRecord) -> dict:
        """Relative RMS errors of the fitted model on a record (fractions).

        Parameters
        ----------
        record : ActuatorRecord

        Returns
        -------
        dict
            ``force_relative_error``: ``|u - W theta| / |u|`` of the inverse model (filtered and
            decimated, the benchmark's "relative error"); ``simulation``: ``{closed_loop,
            force_relative_error, position_relative_error}`` of :meth:`simulate` against the
            record at full rate (closed loop: the simulated controller output against the recorded
            force; open loop: position only, the force is the input).
        """
        _, y, pred = self.predict_force(record)
        sim = self.simulate(record)
        out = {"force_relative_error": relative_error(y, pred),
               "simulation": {"closed_loop": sim.closed_loop,
                              "position_relative_error": relative_error(record.position, sim.position),
                              "force_relative_error": relative_error(record.force, sim.force)
                              if sim.closed_loop else None}}
        return out


def _check_rank(A: np.ndarray, names: Sequence[str]) -> None:
    scale = np.linalg.norm(A, axis=0)
    dead = [n for n, s in zip(names, scale) if s == 0]
    if dead:
        raise InputError(f"the record does not excite {', '.join(dead)} (its regressor column is zero; "
                         "does the actuator move, in both directions?)")
    sv = np.linalg.svd(A / scale, compute_uv=False)
    if sv[-1] < 1e-10 * sv[0]:
        raise InputError(f"the regressor is rank-deficient (condition number {sv[0] / max(sv[-1], 1e-300):.3g}): "
                         "the record does not excite all of " + ", ".join(names))


def _newey_west(J: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Newey-West estimate of ``sum_t sum_s E[g_t g_s^T]``, ``g_t = J_t r_t``, Bartlett weights."""
    n = r.size
    g = J * r[:, None]
    lag = int(math.floor(4.0 * (n / 100.0) ** (2.0 / 9.0)))
    S = g.T @ g
    for j in range(1, lag + 1):
        w = 1.0 - j / (lag + 1.0)
        G = g[j:].T @ g[:-j]
        S += w * (G + G.T)
    return S
