r"""Identification of a one-axis actuator on the bench: mass, viscous and dry friction, force offset.

The model (the rigid actuator of a voice coil or of a prismatic drive, on one axis):

.. math::

    m \ddot x = u - c \dot x - F_f(\dot x) - f_0 ,

with ``u`` the force on the load [N], ``x`` its position [m], ``m`` the moving mass [kg],
``c`` the viscous coefficient [N s/m], ``F_f`` the dry friction [N] and ``f_0`` a constant force
offset [N]. Written as the inverse dynamic model (IDIM) it is linear in the parameters:

.. math::

    u = \ddot x\, m + \dot x\, c + \operatorname{sign}(\dot x)\, F_c + 1 \cdot f_0
      = W(\dot x, \ddot x)\, \theta .

Friction laws (:class:`ActuatorIdentifier` ``friction=``, ``asymmetric=``):

* ``coulomb``: :math:`F_f = F_c \operatorname{sign}(\dot x)`; parameters ``mass, viscous,
  coulomb, offset``;
* ``stribeck``: :math:`F_f = \operatorname{sign}(\dot x)\,[F_c + (F_s - F_c)
  e^{-(\dot x / v_s)^2}]` (the project's Stribeck law, :mod:`sysid.model.friction`); parameters ``mass,
  viscous, coulomb, static, stribeck_velocity, offset``. It is linear in all but ``v_s``, and is
  fitted by nonlinear least squares (:func:`scipy.optimize.least_squares`) seeded by a grid over
  ``v_s`` on which the other parameters are the linear least-squares solution;
* ``asymmetric=True``: separate coefficients for ``xdot > 0`` and ``xdot < 0``
  (``viscous_pos, viscous_neg, coulomb_pos, coulomb_neg`` [, ``static_pos, static_neg``]). The
  friction at negative speed is ``viscous_neg * xdot - coulomb_neg``, so both Coulomb levels are
  positive numbers. There is no offset then: a constant is the difference of the two Coulomb
  columns and cannot be told apart from them (the benchmark's asymmetric model has none either).

The estimation, IDIM-LS (Gautier & Khalil 1990; Gautier 1997; Janot, Vandanjon & Gautier 2014):

1. the position is low-pass filtered without phase shift (:class:`Butterworth`: ``butter`` +
   ``sosfiltfilt``, 4th order, 100 Hz by default; or :class:`SavitzkyGolay`), and velocity and
   acceleration are central differences of the filtered position (``numpy.gradient``, twice);
2. ``trim`` samples are dropped at both ends (the transients of the zero-phase filter);
3. *parallel filtering and decimation*: every column of the regressor ``W`` and the force ``u``
   go through the same low-pass filter and are down-sampled by ``decimation``
   (:func:`scipy.signal.decimate`: order-8 Chebyshev I, zero phase, cut-off ``0.8 fs / (2 q)``).
   The filter is linear, so ``u = W theta`` still holds after it, but the force ripple and the
   un-modelled fast dynamics (structural modes, drive ripple) above the cut-off leave both sides;
4. ordinary least squares ``theta = argmin |u - W theta|^2`` (``numpy.linalg.lstsq``) with the
   standard errors of ``sigma^2 (W^T W)^-1``, ``sigma^2 = |r|^2 / (n - p)``.

The standard errors assume uncorrelated residuals. After the decimation the residuals of a real
record stay correlated (``residual_lag1_autocorr_`` is typically 0.5-0.9), so these standard
errors are optimistic: they are the benchmark's convention and comparable to its published
ones. ``cov_type="hac"`` gives heteroscedasticity- and autocorrelation-consistent (Newey-West)
standard errors instead, which are larger and more honest.

Choosing the filter and the decimation: the defaults are the EMPS benchmark's recipe
(Butterworth, 4th order, 100 Hz, i.e. five times the 20 Hz position-loop bandwidth; 50 samples
trimmed; decimation by 10 at 1 kHz, a 40 Hz parallel low-pass). The position filter must pass
the motion and stop the quantisation noise that double differentiation amplifies by
``omega^2``; the parallel decimation then removes from *both* sides what the rigid model cannot
explain (drive ripple, the flexible modes that the pulses excite), which the position filter
alone does not: on EMPS, dropping the decimation leaves the estimates within 1 % but triples
the cross-test error (datasets/emps/README.md). Keep the cut-off several times above the
loop bandwidth and below the Nyquist frequency of the record, and the decimated Nyquist
frequency above the bandwidth of the motion.

The recorded force sample ``u_k`` is, on a digital drive, a command held over
``[t_k, t_{k+1})`` while the centred derivatives describe the motion at ``t_k``: the force
leads by half a sample. ``hold="zoh"`` compares ``(u_{k-1} + u_k) / 2`` instead. The benchmark's
recipe does not (``hold="none"``, the default, which reproduces the published values); on EMPS
``hold="zoh"`` moves the viscous coefficient by +2 % and lowers the cross-test error from 6.0 %
to 4.5 %, in line with the output-error refinement, which treats the force as held.

Optional refinement for closed-loop records (``refine="output_error"``), the DIDIM method
(Gautier, Janot & Vandanjon 2013): the loop is simulated from its reference with the record's
controller (:class:`EMPSController`) and the current parameters, the regressor is rebuilt from
the *simulated*, noise-free motion (its mean velocity and acceleration over each sample
interval, the interval over which the command is held), and the measured force is regressed on
it again, with the same parallel decimation; repeated
until the parameters stop changing. At the fixed point the simulated controller output matches
the measured force in the least-squares sense, with no differentiation of measured positions.

References
----------
* M. Gautier, W. Khalil, "Direct calculation of minimum set of inertial parameters of serial
  robots", IEEE Trans. Robotics and Automation 6(3), 1990.
* M. Gautier, "Dynamic identification of robots with power model", Proc. IEEE ICRA 1997
  (filtering and parallel decimation of the IDIM).
* M. Gautier, A. Janot, P.-O. Vandanjon, "A new closed-loop output error method for parameter
  identification of robot dynamics", IEEE Trans. Control Systems Technology 21(2), 2013 (DIDIM).
* A. Janot, P.-O. Vandanjon, M. Gautier, "A generic instrumental variable approach for
  industrial robot identification", IEEE Trans. Control Systems Technology 22(1), 2014.
* A. Janot, M. Gautier, M. Brunot, "Data set and reference models of EMPS", Workshop on
  Nonlinear System Identification Benchmarks, Eindhoven, 2019 (``datasets/emps/README.md``).
* R. W. Schafer, "What is a Savitzky-Golay filter?", IEEE Signal Processing Magazine 28(4), 2011.
* W. K. Newey, K. D. West, "A simple, positive semi-definite, heteroskedasticity and
  autocorrelation consistent covariance matrix", Econometrica 55(3), 1987.

Example
-------
>>> rec = load_record("datasets/emps/DATA_EMPS.mat")                    # doctest: +SKIP
>>> est = ActuatorIdentifier(friction="coulomb").fit(rec)               # doctest: +SKIP
>>> est.params_["mass"], est.std_["mass"]                               # doctest: +SKIP
(95.12..., 0.107...)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence, Union

import numpy as np
from scipy import io as sio
from scipy import optimize, signal, stats

from sysid._errors import InputError, NotFittedError, SimulationError, finite_float

__all__ = [
    "ActuatorRecord", "EMPSController", "ActuatorIdentifier", "ActuatorSimulation", "Butterworth",
    "SavitzkyGolay", "NotFittedError", "load_record", "simulate_actuator", "relative_error",
    "parameter_names", "PARAM_UNITS", "EMPS_REFERENCE", "DEFAULT_COLUMNS", "MIN_SAMPLES",
]

DEFAULT_COLUMNS = ("t_s", "force_N", "position_m")  # CSV columns: time [s], force [N], position [m]
MIN_SAMPLES = 10                                    # a record has at least this many samples
UNIFORM_TOL = 0.01                                  # sampling steps may differ from the median by 1 %

PARAM_UNITS = {
    "mass": "kg", "viscous": "N s/m", "viscous_pos": "N s/m", "viscous_neg": "N s/m",
    "coulomb": "N", "coulomb_pos": "N", "coulomb_neg": "N", "static": "N", "static_pos": "N",
    "static_neg": "N", "stribeck_velocity": "m/s", "offset": "N",
}

# Published reference values of the EMPS benchmark (datasets/emps/README.md; Janot, Gautier &
# Brunot 2019, EMPS_Description.pdf sections 3.4 and 4.2), in this module's parameter names.
# Relative errors are fractions: |u - W theta| / |u| after the benchmark's filtering.
EMPS_REFERENCE = {
    "source": "Janot, Gautier, Brunot (2019), Data Set and Reference Models of EMPS, "
              "EMPS_Description.pdf sections 3.4 and 4.2 (datasets/emps/README.md)",
    "symmetric": {
        "estimates": {"mass": {"value": 95.1089, "std": 0.1085}, "viscous": {"value": 203.5034, "std": 1.1460},
                      "coulomb": {"value": 20.3935, "std": 0.1012}, "offset": {"value": -3.1648, "std": 0.0444}},
        "condition_number": 25.99,
        "fit_force_relative_error": 0.0408,
        "cross_test_force_relative_error": 0.0598,
        "simulation_force_relative_error": {"estimation": 0.0585, "cross_test": 0.0894},
    },
    "asymmetric": {
        "estimates": {"mass": {"value": 95.1540}, "viscous_pos": {"value": 166.7061},
                      "coulomb_pos": {"value": 20.1440}, "viscous_neg": {"value": 240.4236},
                      "coulomb_neg": {"value": 20.6277}},
        "fit_force_relative_error": 0.0311,
    },
}


# =============================================================================================
# records
# =============================================================================================
@dataclass(frozen=True)
class EMPSController:
    """The EMPS benchmark's cascade P/PD position controller (datasets/emps/README.md).

    .. math::

        v_k = \\operatorname{sat}_{\\pm v_{max}}\\big(k_v (k_p (q_{g,k} - q_k) - \\dot q_k)\\big)
              + p_k, \\qquad \\dot q_k = (q_k - q_{k-2}) / (2 T_s), \\qquad u_k = g_\\tau v_k

    (``qdot`` is the difference of a 2-tap average of ``q``; ``p_k`` is the record's added pulse
    signal, :attr:`ActuatorRecord.pulses`). The command ``v_k``, computed from the sample ``q_k``,
    is held over ``[t_k, t_{k+1})``. On ``DATA_EMPS.mat`` this law reproduces the recorded ``vir``
    from the recorded ``qm`` and ``qg`` to 4e-3 V rms.

    Parameters
    ----------
    kp : float
        Outer position-loop gain [1/s] (EMPS: 160.18).
    kv : float
        Inner velocity-loop gain [V/(m/s)] (EMPS: 243.45).
    gain : float
        Drive gain ``gtau`` from command to force [N/V] (EMPS: 35.1507).
    limit : float
        Saturation of the PD output [V] (EMPS: 10).
    """

    kp: float
    kv: float
    gain: float
    limit: float = 10.0

    def command(self, reference: np.ndarray, position: np.ndarray, dt: float,
                pulses: Optional[np.ndarray] = None) -> np.ndarray:
        """The controller output ``v_k`` [V] for sampled signals, shape (n,).

        Parameters
        ----------
        reference : ndarray, shape (n,)
            Reference position ``q_g`` [m].
        position : ndarray, shape (n,)
            Measured position ``q`` [m]. Before the start ``q`` is taken as ``q_0``, so the first two
            commands differ from those of a controller that ran before the record began.
        dt : float
            Sampling step ``T_s`` [s].
        pulses : ndarray, shape (n,), optional
            Signal added after the saturation [V].
        """
        q = np.asarray(position, dtype=float)
        q2 = np.concatenate([q[:1], q[:1], q[:-2]])[: q.size]   # q_{k-2}
        v = np.clip(self.kv * (self.kp * (np.asarray(reference, float) - q) - (q - q2) / (2.0 * dt)),
                    -self.limit, self.limit)
        return v if pulses is None else v + np.asarray(pulses, float)

    def __post_init__(self) -> None:
        for name in ("kp", "kv", "gain", "limit"):
            v = finite_float(getattr(self, name), f"EMPSController.{name}")
            if v <= 0:
                raise InputError(f"EMPSController.{name} must be > 0, got {v!r}")
            object.__setattr__(self, name, v)


@dataclass(frozen=True, eq=False)
class ActuatorRecord:
    """One recorded experiment: force on the load and its position, sampled uniformly.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Sample times [s], strictly increasing and uniform to within 1 %.
    force : ndarray, shape (n,)
        Force on the load [N] (EMPS: ``gtau * vir``; it already contains the pulses).
    position : ndarray, shape (n,)
        Measured position [m] (EMPS: ``qm``).
    reference : ndarray, shape (n,), optional
        Reference position of the closed loop [m] (EMPS: ``qg``); with ``controller`` it makes the
        record closed-loop, which :func:`simulate_actuator` then re-simulates.
    controller : EMPSController, optional
        The loop's controller.
    pulses : ndarray, shape (n,), optional
        Signal added to the saturated controller output, in controller units [V] (EMPS:
        ``pulses_N``), used only to re-simulate the loop.
    name : str
        A label for messages and reports (the file name when loaded).
    layout : str
        ``"emps"`` for a record with the EMPS benchmark's variables, else ``"csv"`` / ``"mat"``.

    Notes
    -----
    The arrays are copied, made read-only and checked on construction: equal lengths, at least
    :data:`MIN_SAMPLES` samples, finite values, strictly increasing and uniform time.
    """

    t: np.ndarray
    force: np.ndarray
    position: np.ndarray
    reference: Optional[np.ndarray] = None
    controller: Optional[EMPSController] = None
    pulses: Optional[np.ndarray] = None
    name: str = "record"
    layout: str = "csv"

    def __post_init__(self) -> None:
        where = self.name
        arrays = {"t": self.t, "force": self.force, "position": self.position, "reference": self.reference,
                  "pulses": self.pulses}
        n = None
        for key, value in arrays.items():
            if value is None:
                continue
            try:
                a = np.array(value, dtype=np.float64).reshape(-1)
            except (TypeError, ValueError):
                raise InputError(f"{where}: {key} must be an array of numbers") from None
            if n is None:
                n = a.size
            elif a.size != n:
                raise InputError(f"{where}: {key} has {a.size} samples, t has {n}")
            bad = np.flatnonzero(~np.isfinite(a))
            if bad.size:
                i = int(bad[0])
                raise InputError(f"{where}: {key} is not finite (NaN or inf) at sample {i} "
                                 f"({bad.size} such samples)")
            a.setflags(write=False)
            object.__setattr__(self, key, a)
        if n < MIN_SAMPLES:
            raise InputError(f"{where}: too short: {n} samples, need at least {MIN_SAMPLES}")
        _check_time(self.t, where, "sample")
        if self.controller is not None and self.reference is None:
            raise InputError(f"{where}: a closed-loop record needs its reference position")
        if self.controller is not None and not isinstance(self.controller, EMPSController):
            raise InputError(f"{where}: controller must be an EMPSController")

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.size)

    @property
    def dt(self) -> float:
        """Sampling step [s]: the mean step ``(t[-1] - t[0]) / (n - 1)``."""
        return float((self.t[-1] - self.t[0]) / (self.t.size - 1))

    @property
    def closed_loop(self) -> bool:
        """Whether the record carries its controller and reference (can be re-simulated in loop)."""
        return self.controller is not None


def _check_time(t: np.ndarray, where: str, unit: str, offset: int = 0) -> None:
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise InputError(f"{where}: time is not strictly increasing at {unit} {i + offset} "
                         f"(t = {float(t[i])!r} s after {float(t[i - 1])!r} s)")
    med = float(np.median(dt))
    dev = np.abs(dt - med) > UNIFORM_TOL * med
    if dev.any():
        i = int(np.flatnonzero(dev)[0]) + 1
        raise InputError(f"{where}: time is not uniformly sampled at {unit} {i + offset} (step {float(dt[i - 1]):.6g} s, "
                         f"median {med:.6g} s); resample the record to a uniform grid")


def _parse_columns(columns: Union[None, str, Sequence[str]]) -> tuple[str, str, str]:
    if columns is None:
        return DEFAULT_COLUMNS
    items = [c.strip() for c in columns.split(",")] if isinstance(columns, str) else [str(c).strip() for c in columns]
    if len(items) != 3 or not all(items):
        raise InputError(f"columns: expected three names TIME,FORCE,POSITION (e.g. {','.join(DEFAULT_COLUMNS)}), "
                         f"got {columns if isinstance(columns, str) else ','.join(map(str, columns))!r}")
    if len(set(items)) != 3:
        raise InputError(f"columns: the three names must differ, got {','.join(items)!r}")
    return tuple(items)  # type: ignore[return-value]


def load_record(path: Union[str, Path], columns: Union[None, str, Sequence[str]] = None) -> ActuatorRecord:
    """Read a record from a ``.csv`` or a MATLAB ``.mat`` file.

    Parameters
    ----------
    path : str or Path
        The file. ``.mat`` (MATLAB v5-v7.2, :func:`scipy.io.loadmat`) or anything else as CSV.
    columns : str or sequence of 3 str, optional
        Names of the time [s], force [N] and position [m] columns (CSV) or variables (``.mat``),
        as a sequence or one comma-separated string; default ``t_s,force_N,position_m``. For a
        ``.mat`` file with the EMPS variables (``t, qm, vir, gtau`` and optionally ``qg, kp, kv,
        pulses_N``) and no ``columns``, the EMPS layout is read: force ``gtau * vir`` [N],
        position ``qm`` [m], and, when ``qg, kp, kv`` are there, the closed loop
        (:class:`EMPSController`).

    Returns
    -------
    ActuatorRecord

    Raises
    ------
    InputError
        Unreadable file, missing column or variable, non-numeric or non-finite value (with its
        line), time not strictly increasing or not uniform, fewer than :data:`MIN_SAMPLES` rows.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{path}: no such file" if not p.exists() else f"{path}: not a file")
    if p.suffix.lower() == ".mat":
        return _load_mat(p, columns)
    return _load_csv(p, _parse_columns(columns))


def _load_csv(p: Path, cols: tuple[str, str, str]) -> ActuatorRecord:
    import pandas as pd

    where = p.name
    try:
        df = pd.read_csv(p, dtype=str, keep_default_na=False, skipinitialspace=True)
    except pd.errors.EmptyDataError:
        raise InputError(f"{where}: empty file (expected a header line with {','.join(cols)})") from None
    except (OSError, UnicodeDecodeError, pd.errors.ParserError) as exc:
        raise InputError(f"{where}: cannot read as CSV ({_first_line(exc)})") from None
    df.columns = [str(c).strip() for c in df.columns]
    missing = [c for c in cols if c not in df.columns]
    if missing:
        have = ", ".join(df.columns) if len(df.columns) else "none"
        raise InputError(f"{where}: no column {missing[0]!r} (the file has: {have}); name the time, force and "
                         f"position columns with --columns TIME,FORCE,POSITION")
    data = {}
    for c in cols:
        raw = df[c].str.strip()
        num = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=np.float64)
        bad = np.flatnonzero(~np.isfinite(num))
        if bad.size:
            i = int(bad[0])
            cell = raw.iloc[i]
            what = "is empty" if cell == "" else (f"is {cell!r}" if cell.lower() in ("nan", "inf", "-inf", "+inf")
                                                  else f"is not a number ({cell!r})")
            raise InputError(f"{where}: column {c!r} {what} at line {i + 2}")
        data[c] = num
    if len(df) < MIN_SAMPLES:
        raise InputError(f"{where}: too short: {len(df)} rows, need at least {MIN_SAMPLES}")
    _check_time(data[cols[0]], where, "line", offset=2)   # line 1 is the header
    return ActuatorRecord(t=data[cols[0]], force=data[cols[1]], position=data[cols[2]], name=where, layout="csv")


def _first_line(exc: BaseException) -> str:
    return (str(exc).strip().splitlines() or [type(exc).__name__])[0]


_EMPS_REQUIRED = ("t", "qm", "vir", "gtau")


def _load_mat(p: Path, columns) -> ActuatorRecord:
    where = p.name
    try:
        raw = sio.loadmat(p)
    except NotImplementedError:
        raise InputError(f"{where}: MATLAB v7.3 (HDF5) files are not supported; save with -v7") from None
    except Exception as exc:  # scipy raises ValueError, TypeError, OSError ... on a bad file
        raise InputError(f"{where}: cannot read as a MATLAB .mat file ({_first_line(exc)})") from None
    names = sorted(k for k in raw if not k.startswith("__"))

    def get(key: str, scalar: bool = False) -> np.ndarray:
        try:
            a = np.asarray(raw[key], dtype=np.float64).reshape(-1)
        except KeyError:
            raise InputError(f"{where}: no variable {key!r} (the file has: {', '.join(names) or 'none'})") from None
        except (TypeError, ValueError):
            raise InputError(f"{where}: variable {key!r} is not numeric") from None
        if scalar:
            if a.size != 1:
                raise InputError(f"{where}: variable {key!r} must be a scalar, has {a.size} values")
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise InputError(f"{where}: variable {key!r} is not finite (NaN or inf) at sample {int(bad[0])}")
        return a

    if columns is None and all(k in raw for k in _EMPS_REQUIRED):
        t = get("t")
        gtau = float(get("gtau", scalar=True)[0])
        force = gtau * get("vir")
        controller = reference = pulses = None
        if all(k in raw for k in ("qg", "kp", "kv")):
            reference = get("qg")
            controller = EMPSController(kp=float(get("kp", True)[0]), kv=float(get("kv", True)[0]), gain=gtau)
            if "pulses_N" in raw:
                pulses = get("pulses_N")
        return ActuatorRecord(t=t, force=force, position=get("qm"), reference=reference, controller=controller,
                              pulses=pulses, name=where, layout="emps")
    cols = _parse_columns(columns)
    if columns is None and not all(k in raw for k in cols):
        raise InputError(f"{where}: neither the EMPS variables (t, qm, vir, gtau) nor {', '.join(cols)} "
                         f"(the file has: {', '.join(names) or 'none'}); name the time, force and position "
                         f"variables with --columns TIME,FORCE,POSITION")
    return ActuatorRecord(t=get(cols[0]), force=get(cols[1]), position=get(cols[2]), name=where, layout="mat")


# =============================================================================================
# filters (strategy objects): position -> (q, qd, qdd)
# =============================================================================================
@dataclass(frozen=True)
class Butterworth:
    """Zero-phase Butterworth low-pass of the position, then central differences.

    ``q = sosfiltfilt(butter(order, cutoff_hz), x)``, ``qd = gradient(q) / dt``, ``qdd =
    gradient(qd) / dt`` (second-order central differences). The forward-backward pass doubles
    the order (the magnitude response is squared) and has no phase shift.

    Parameters
    ----------
    cutoff_hz : float
        Cut-off frequency [Hz] of the designed filter (-3 dB for one pass). The EMPS recipe uses
        100 Hz, five times the 20 Hz bandwidth of the position loop: well above the motion, well
        below the quantisation noise of the double derivative. Must be below the Nyquist frequency.
    order : int
        Filter order (1 to 10); 4 in the benchmark.
    """

    cutoff_hz: float = 100.0
    order: int = 4

    def __post_init__(self) -> None:
        c = finite_float(self.cutoff_hz, "filter cutoff_hz")
        if c <= 0:
            raise InputError(f"filter cutoff_hz must be > 0 Hz, got {self.cutoff_hz!r}")
        object.__setattr__(self, "cutoff_hz", c)
        if not isinstance(self.order, (int, np.integer)) or isinstance(self.order, bool) or not 1 <= self.order <= 10:
            raise InputError(f"filter order must be an integer from 1 to 10, got {self.order!r}")

    def describe(self) -> dict:
        """The filter as a JSON-ready dict."""
        return {"kind": "butterworth", "cutoff_hz": self.cutoff_hz, "order": int(self.order), "zero_phase": True,
                "derivatives": "central differences (numpy.gradient) of the filtered position"}

    def differentiate(self, x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Filtered position [m], velocity [m/s] and acceleration [m/s^2], each shape (n,).

        Parameters
        ----------
        x : ndarray, shape (n,)
            Position [m] sampled every ``dt``.
        dt : float
            Sampling step [s].
        """
        nyquist = 0.5 / dt
        if self.cutoff_hz >= nyquist:
            raise InputError(f"filter cutoff {self.cutoff_hz:g} Hz is not below the Nyquist frequency "
                             f"{nyquist:g} Hz of the record (choose a lower --cutoff)")
        sos = signal.butter(int(self.order), self.cutoff_hz / nyquist, output="sos")
        padlen = 3 * (2 * len(sos) + 1)
        if x.size <= padlen:
            raise InputError(f"record too short for the filter: {x.size} samples, need more than {padlen}")
        q = signal.sosfiltfilt(sos, x)
        qd = np.gradient(q, dt)                 # central differences
        qdd = np.gradient(qd, dt)
        return q, qd, qdd


@dataclass(frozen=True)
class SavitzkyGolay:
    """Savitzky-Golay smoothing and differentiation of the position (Savitzky & Golay 1964).

    A polynomial of degree ``polyorder`` is fitted by least squares over a centred window of
    ``window_s`` and evaluated, with its first and second derivatives, at the centre
    (:func:`scipy.signal.savgol_filter`): zero phase, like :class:`Butterworth`.

    Parameters
    ----------
    window_s : float
        Window length [s], rounded to an odd number of samples (at least ``polyorder + 2``).
        The default 0.011 s is 11 samples at 1 kHz; a cubic over ``2M + 1`` samples has its -3 dB
        point near ``(polyorder + 1) / (3.2 M - 4.6)`` times the Nyquist frequency (Schafer 2011),
        about 170 Hz here, and the second derivative is smoothed more than that. On EMPS a 21 ms
        window already biases the mass by +1.5 %.
    polyorder : int
        Degree of the local polynomial, 2 to 6.
    """

    window_s: float = 0.011
    polyorder: int = 3

    def __post_init__(self) -> None:
        w = finite_float(self.window_s, "filter window_s")
        if w <= 0:
            raise InputError(f"filter window_s must be > 0 s, got {self.window_s!r}")
        object.__setattr__(self, "window_s", w)
        if not isinstance(self.polyorder, (int, np.integer)) or isinstance(self.polyorder, bool) \
                or not 2 <= self.polyorder <= 6:
            raise InputError(f"filter polyorder must be an integer from 2 to 6, got {self.polyorder!r}")

    def window(self, dt: float) -> int:
        """The window in samples (odd) for the sampling step ``dt`` [s]."""
        w = int(round(self.window_s / dt))
        w += 1 - w % 2
        return max(w, self.polyorder + 2 + (self.polyorder % 2))

    def describe(self) -> dict:
        """The filter as a JSON-ready dict."""
        return {"kind": "savitzky_golay", "window_s": self.window_s, "polyorder": int(self.polyorder),
                "zero_phase": True, "derivatives": "analytic derivatives of the local polynomial"}

    def differentiate(self, x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Smoothed position [m], velocity [m/s] and acceleration [m/s^2], each shape (n,).

        Parameters
        ----------
        x : ndarray, shape (n,)
            Position [m] sampled every ``dt``.
        dt : float
            Sampling step [s].
        """
        w = self.window(dt)
        if x.size < w:
            raise InputError(f"record too short for the Savitzky-Golay window: {x.size} samples, need {w}")
        p = int(self.polyorder)
        return (signal.savgol_filter(x, w, p), signal.savgol_filter(x, w, p, deriv=1, delta=dt),
                signal.savgol_filter(x, w, p, deriv=2, delta=dt))


def _decimation_stages(q: int) -> list[int]:
    """Factor ``q`` into stages of at most 13 (scipy's advice for one IIR decimation step)."""
    stages, rest = [], q
    for f in (13, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2):
        while rest % f == 0 and rest > 1:
            stages.append(f)
            rest //= f
    if rest != 1:
        raise InputError(f"decimation {q} has a prime factor above 13; choose a product of factors up to 13")
    return stages


def _decimate(a: np.ndarray, q: int) -> np.ndarray:
    """Parallel low-pass and down-sampling of ``a`` (shape (n,) or (n, p)) along axis 0."""
    if q == 1:
        return a
    for f in _decimation_stages(q):
        a = signal.decimate(a, f, ftype="iir", axis=0, zero_phase=True)
    return a


# =============================================================================================
# the model: regressor columns and named parameters
# =============================================================================================
def parameter_names(friction: str = "coulomb", asymmetric: bool = False, offset: Optional[bool] = None) -> tuple:
    """Names of the model's parameters, in the order of ``coef_`` (see the module docstring).

    Parameters
    ----------
    friction : {"coulomb", "stribeck"}
    asymmetric : bool
    offset : bool, optional
        Whether the constant force offset is a parameter (default: when symmetric).
    """
    _Basis.check(friction, asymmetric, offset)
    return _Basis(friction, asymmetric, offset).names


class _Basis:
    """Regressor columns ``W(qd, qdd; v_s)`` of ``u = W theta_lin`` and their ``v_s`` derivative."""

    def __init__(self, friction: str, asymmetric: bool, offset: Optional[bool]) -> None:
        self.friction, self.asymmetric = friction, asymmetric
        self.offset = (not asymmetric) if offset is None else bool(offset)
        if asymmetric:
            lin = ["mass", "viscous_pos", "viscous_neg", "coulomb_pos", "coulomb_neg"]
            if friction == "stribeck":
                lin += ["static_pos", "static_neg"]
        else:
            lin = ["mass", "viscous", "coulomb"] + (["static"] if friction == "stribeck" else [])
        if self.offset:
            lin.append("offset")
        self.linear = tuple(lin)
        self.nonlinear = ("stribeck_velocity",) if friction == "stribeck" else ()
        # published order: stribeck_velocity after the static level(s), offset last
        self.names = tuple([n for n in lin if n != "offset"] + list(self.nonlinear) + (["offset"] if self.offset else []))

    @staticmethod
    def check(friction: str, asymmetric: bool, offset: Optional[bool]) -> None:
        if friction not in ("coulomb", "stribeck"):
            raise InputError(f"friction must be 'coulomb' or 'stribeck', got {friction!r}")
        if not isinstance(asymmetric, (bool, np.bool_)):
            raise InputError(f"asymmetric must be True or False, got {asymmetric!r}")
        if offset is not None and not isinstance(offset, (bool, np.bool_)):
            raise InputError(f"offset must be True, False or None, got {offset!r}")
        if asymmetric and offset:
            raise InputError("offset cannot be identified with asymmetric friction (it is the difference of the "
                             "two Coulomb levels); use offset=None or False")

    def columns(self, qd: np.ndarray, qdd: np.ndarray, vs: Optional[float]) -> np.ndarray:
        """Full-rate regressor, shape (n, len(self.linear)); ``vs`` [m/s] for Stribeck."""
        s = np.sign(qd)
        g = np.exp(-np.square(qd / vs)) if vs is not None else None
        cols = [qdd]                                            # m * qdd
        if self.asymmetric:
            pos, neg = (qd > 0).astype(float), (qd < 0).astype(float)
            cols += [qd * pos, qd * neg]                         # c+ qd, c- qd
            if g is None:
                cols += [pos, -neg]                              # Fc+ [qd>0] - Fc- [qd<0]
            else:
                cols += [pos * (1 - g), -neg * (1 - g), pos * g, -neg * g]
        else:
            cols.append(qd)                                      # c qd
            if g is None:
                cols.append(s)                                   # Fc sign(qd)
            else:
                cols += [s * (1 - g), s * g]                     # sign(qd) [Fc + (Fs - Fc) g]
        if self.offset:
            cols.append(np.ones_like(qd))                        # offset
        return np.column_stack(cols)

    def dcolumns(self, qd: np.ndarray, vs: float) -> np.ndarray:
        """d(columns)/d(v_s), shape (n, len(self.linear)) [per m/s]."""
        g = np.exp(-np.square(qd / vs))
        dg = g * 2.0 * np.square(qd) / vs ** 3                   # d/dvs exp(-(qd/vs)^2)
        z = np.zeros_like(qd)
        cols = [z]
        if self.asymmetric:
            pos, neg = (qd > 0).astype(float), (qd < 0).astype(float)
            cols += [z, z, -pos * dg, neg * dg, pos * dg, -neg * dg]
        else:
            s = np.sign(qd)
            cols += [z, -s * dg, s * dg]
        if self.offset:
            cols.append(z)
        return np.column_stack(cols)

    def to_vector(self, params: dict) -> tuple[np.ndarray, Optional[float]]:
        lin = np.array([params[n] for n in self.linear], dtype=float)
        return lin, (float(params["stribeck_velocity"]) if self.nonlinear else None)

    def to_dict(self, lin: np.ndarray, vs: Optional[float]) -> dict:
        d = {n: float(v) for n, v in zip(self.linear, lin)}
        if self.nonlinear:
            d["stribeck_velocity"] = float(vs)
        return {n: d[n] for n in self.names}

    def order(self) -> list[int]:
        """Index of each name of ``self.names`` in ``self.linear + self.nonlinear``."""
        full = list(self.linear) + list(self.nonlinear)
        return [full.index(n) for n in self.names]


@dataclass
class _Regression:
    """The stacked, filtered and decimated regression of one or more records."""

    y: np.ndarray            # (N,) force [N]
    parts: list              # per record: (qd, qdd, y_full, slice) at full rate
    decimation: int

    def design(self, basis: _Basis, vs: Optional[float]) -> np.ndarray:
        return np.vstack([_decimate(basis.columns(qd[sl], qdd[sl], vs), self.decimation)
                          for qd, qdd, _, sl in self.parts])

    def ddesign(self, basis: _Basis, vs: float) -> np.ndarray:
        return np.vstack([_decimate(basis.dcolumns(qd[sl], vs), self.decimation) for qd, _, _, sl in self.parts])


def relative_error(measured: np.ndarray, predicted: np.ndarray) -> float:
    """Relative RMS error ``|measured - predicted|_2 / |measured|_2`` (a fraction, not percent).

    Parameters
    ----------
    measured, predicted : ndarray, shape (n,)
        Any unit, the same for both.
    """
    measured, predicted = np.asarray(measured, float), np.asarray(predicted, float)
    den = float(np.linalg.norm(measured))
    return float(np.linalg.norm(measured - predicted) / den) if den > 0 else float("nan")


# =============================================================================================
# simulation: exact integration of the mass-damper under piecewise-constant force
# =============================================================================================
@dataclass(frozen=True)
class ActuatorSimulation:
    """A simulated record: the model's response, sampled at the record's times.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Sample times [s].
    position : ndarray, shape (n,)
        Simulated position [m].
    velocity : ndarray, shape (n,)
        Simulated velocity [m/s].
    force : ndarray, shape (n,)
        Force applied over ``[t_k, t_{k+1})`` [N]: the simulated controller output (closed loop)
        or the record's force (open loop).
    closed_loop : bool
        Whether the loop was simulated from its reference.
    """

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    force: np.ndarray
    closed_loop: bool


class _Plant:
    """Scalar constants of ``m xdd = u - c xd - F_f(xd) - offset`` for the simulator."""

    def __init__(self, p: dict) -> None:
        get = p.get
        self.m = float(p["mass"])
        if not self.m > 0:
            raise InputError(f"cannot simulate with mass {self.m!r} kg (must be > 0)")
        self.off = float(get("offset", 0.0))
        self.cp = float(get("viscous_pos", get("viscous", 0.0)))
        self.cn = float(get("viscous_neg", get("viscous", 0.0)))
        self.fcp = float(get("coulomb_pos", get("coulomb", 0.0)))
        self.fcn = float(get("coulomb_neg", get("coulomb", 0.0)))
        self.fsp = float(get("static_pos", get("static", self.fcp)))
        self.fsn = float(get("static_neg", get("static", self.fcn)))
        vs = get("stribeck_velocity")
        self.vs = float(vs) if vs is not None else None
        # breakaway thresholds while stuck: never below zero
        self.stick_p, self.stick_n = max(self.fsp, 0.0), max(self.fsn, 0.0)

    def step(self, x: float, v: float, a: float, h: float) -> tuple[float, float]:
        """Advance ``(x, v)`` by ``h`` [s] under the applied force ``a = u - offset`` [N].

        The viscous part is integrated exactly, the dry friction is constant over the step (exact
        for Coulomb; frozen at the step's start for Stribeck). A velocity reaching zero stops at
        the crossing time, then sticks while ``-static_neg <= a <= static_pos``.
        """
        m, rem = self.m, h
        for _ in range(3):                                   # at most: slide, stop, break away
            if v == 0.0:
                if -self.stick_n <= a <= self.stick_p:
                    return x, 0.0                            # stuck
                s = 1.0 if a > 0 else -1.0
                fd = self.fsp if s > 0 else self.fsn         # dry friction at breakaway
            else:
                s = 1.0 if v > 0 else -1.0
                if self.vs is None:
                    fd = self.fcp if s > 0 else self.fcn
                elif s > 0:
                    fd = self.fcp + (self.fsp - self.fcp) * math.exp(-(v / self.vs) ** 2)
                else:
                    fd = self.fcn + (self.fsn - self.fcn) * math.exp(-(v / self.vs) ** 2)
            c = self.cp if s > 0 else self.cn
            f = a - s * fd                                   # m vd = f - c v
            tau = rem
            stop = False
            if v != 0.0 and s * f < 0.0:                     # decelerating towards v = 0
                z = -c * v / f
                if abs(z) < 1e-12:
                    t0 = -m * v / f
                elif z > -1.0:
                    t0 = m / c * math.log1p(z)               # v(t0) = 0
                else:
                    t0 = math.inf
                if t0 < rem:
                    tau, stop = t0, True
            al = c / m
            at = al * tau
            if abs(at) < 1e-5:
                e = tau * (1.0 - at / 2.0 + at * at / 6.0)               # (1 - exp(-al tau)) / al
                w = tau * tau * (0.5 - at / 6.0 + at * at / 24.0)        # (tau - e) / al
            else:
                e = -math.expm1(-at) / al
                w = (tau - e) / al
            x = x + v * e + f / m * w
            if stop:
                v = 0.0
                rem -= tau
                if rem <= 0.0:
                    return x, v
                continue
            v = v * math.exp(-at) + f / m * e
            return x, v
        return x, v


def simulate_actuator(params: dict, record: ActuatorRecord, *, closed_loop: Optional[bool] = None,
                      x0: Optional[float] = None, v0: float = 0.0, substeps: Optional[int] = None) -> ActuatorSimulation:
    """Simulate ``m xdd = u - c xd - F_f(xd) - offset`` at the record's sample times.

    Parameters
    ----------
    params : dict
        Parameter values by name (:func:`parameter_names`; SI units, :data:`PARAM_UNITS`).
    record : ActuatorRecord
        Gives the times and either the force (open loop) or the reference, controller and pulses
        (closed loop).
    closed_loop : bool, optional
        Simulate the loop from its reference with the record's controller (default: when the
        record has one); ``False`` drives the model with the recorded force.
    x0 : float, optional
        Initial position [m] (default: the first recorded position).
    v0 : float
        Initial velocity [m/s].
    substeps : int, optional
        Integration steps per sample (default 1 for Coulomb friction, which is integrated exactly
        under a force held over the sample, and 10 for Stribeck friction).

    Returns
    -------
    ActuatorSimulation

    Notes
    -----
    The force is held over each sample interval (zero-order hold). In closed loop the command
    ``u_k`` is computed from the simulated position at ``t_k`` (:class:`EMPSController`).
    """
    plant = _Plant(params)
    if closed_loop is None:
        closed_loop = record.closed_loop
    if closed_loop and not record.closed_loop:
        raise InputError(f"{record.name}: cannot simulate the loop: the record has no controller and reference "
                         "(closed-loop records are EMPS .mat files with qg, kp and kv)")
    if substeps is None:
        substeps = 1 if plant.vs is None else 10
    t = record.t
    n = t.size
    xs, vs_, fs = np.empty(n), np.empty(n), np.empty(n)
    x = float(record.position[0]) if x0 is None else float(x0)
    v = float(v0)
    force = record.force
    if closed_loop:
        ctl = record.controller
        kp, kv, gain, lim = ctl.kp, ctl.kv, ctl.gain, ctl.limit
        ref = record.reference
        pulses = record.pulses
        two_dt = 2.0 * record.dt
        q1 = q2 = x                                          # q_{k-1}, q_{k-2}
    off, step = plant.off, plant.step
    tl = t.tolist()
    for k in range(n):
        xs[k], vs_[k] = x, v
        if closed_loop:
            cmd = kv * (kp * (ref[k] - x) - (x - q2) / two_dt)   # v_k = kv (kp (qg - q) - qd)
            cmd = lim if cmd > lim else (-lim if cmd < -lim else cmd)
            if pulses is not None:
                cmd += pulses[k]
            u = gain * cmd                                    # u_k = gtau v_k
            q2, q1 = q1, x
        else:
            u = force[k]
        fs[k] = u
        if k == n - 1:
            break
        h = (tl[k + 1] - tl[k]) / substeps
        a = u - off
        for _ in range(substeps):
            x, v = step(x, v, a, h)
        if not (math.isfinite(x) and math.isfinite(v)):
            raise SimulationError(f"{record.name}: the simulation diverged at t = {tl[k]:g} s")
    return ActuatorSimulation(t=t, position=xs, velocity=vs_, force=fs, closed_loop=bool(closed_loop))


# =============================================================================================
# the estimator
# =============================================================================================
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
        _Basis.check(friction, asymmetric, offset)
        if filter is None:
            filter = Butterworth()
        if not isinstance(filter, (Butterworth, SavitzkyGolay)):
            raise InputError(f"filter must be a Butterworth or SavitzkyGolay instance, got {filter!r}")
        for name, value, lo in (("decimation", decimation, 1), ("trim", trim, 0), ("max_iter", max_iter, 1)):
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < lo:
                raise InputError(f"{name} must be an integer >= {lo}, got {value!r}")
        _decimation_stages(int(decimation))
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
    def _basis(self) -> _Basis:
        return _Basis(self.friction, self.asymmetric, self.offset)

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

    def _measured_regression(self, records: list[ActuatorRecord]) -> _Regression:
        parts = []
        for rec in records:
            sl = self._slice(rec)
            _, qd, qdd = self.filter.differentiate(rec.position, rec.dt)
            y = rec.force
            if self.hold == "zoh":
                y = np.concatenate([y[:1], 0.5 * (y[1:] + y[:-1])])   # force centred on t_k
            parts.append((qd, qdd, y, sl))
        return self._regression(parts)

    def _simulated_regression(self, records: list[ActuatorRecord], params: dict) -> tuple[_Regression, list]:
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

    def _regression(self, parts: list) -> _Regression:
        y = np.concatenate([_decimate(y_full[sl], self.decimation) for _, _, y_full, sl in parts])
        return _Regression(y=y, parts=parts, decimation=self.decimation)

    def _solve(self, reg: _Regression, seed: Optional[dict] = None) -> tuple[dict, bool]:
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

    def _linearise(self, reg: _Regression, params: dict) -> tuple[np.ndarray, np.ndarray]:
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

    def _store(self, params: dict, reg: _Regression, records: list[ActuatorRecord]) -> None:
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
