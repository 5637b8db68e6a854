"""Bench records of a one-axis actuator: the typed record, its closed-loop controller, the file readers.

A record holds the force on the load [N] and its position [m], sampled uniformly; a closed-loop
record also holds the reference position and the loop's controller (:class:`EMPSController`),
so that the output-error refinement of :class:`~sysid.identify.actuator.ActuatorIdentifier` can
re-simulate it. :func:`load_record` reads ``.csv`` and MATLAB ``.mat`` files (the EMPS
benchmark's variables are recognised) and checks them on the way in: every problem is one
:class:`~sysid.InputError` line naming the file and the line or sample.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence, Union

import numpy as np
from scipy import io as sio

from sysid._errors import InputError, finite_float
from sysid._io import MAX_TABLE_BYTES, read_bytes

__all__ = ["ActuatorRecord", "EMPSController", "ColumnsError", "load_record", "DEFAULT_COLUMNS", "MIN_SAMPLES", "UNIFORM_TOL"]

DEFAULT_COLUMNS = ("t_s", "force_N", "position_m")  # CSV columns: time [s], force [N], position [m]
MIN_SAMPLES = 10                                    # a record has at least this many samples
UNIFORM_TOL = 0.01                                  # sampling steps may differ from the median by 1 %



class ColumnsError(InputError):
    """A record file lacks the time, force or position column (or ``.mat`` variable) it is read by.

    The message ends in the advice to name them with the ``columns`` argument of
    :func:`load_record`; a command line can give its own advice from :attr:`problem`.

    Parameters
    ----------
    problem : str
        What is missing, naming the file and what it has.
    what : {"columns", "variables"}
        What the file holds: CSV columns or ``.mat`` variables.
    """

    def __init__(self, problem: str, what: str) -> None:
        self.problem, self.what = problem, what
        super().__init__(f"{problem}; name the time, force and position {what} with the columns argument "
                         "(TIME,FORCE,POSITION)")

    def __reduce__(self):
        return type(self), (self.problem, self.what)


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
    ColumnsError
        A missing time, force or position column or variable.
    InputError
        Unreadable file (missing, not a regular file, over ``sysid._io.MAX_TABLE_BYTES``),
        non-numeric or non-finite value (with its line), time not strictly
        increasing or not uniform, fewer than :data:`MIN_SAMPLES` rows.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"{path}: no such file")
    # a regular file of at most MAX_TABLE_BYTES (a FIFO or device is refused without blocking)
    data = read_bytes(p, "record", max_bytes=MAX_TABLE_BYTES)
    if p.suffix.lower() == ".mat":
        return _load_mat(p, columns, data)
    return _load_csv(p, _parse_columns(columns), data)


def _load_csv(p: Path, cols: tuple[str, str, str], content: bytes) -> ActuatorRecord:
    import io

    import pandas as pd

    where = p.name
    try:
        df = pd.read_csv(io.BytesIO(content), dtype=str, keep_default_na=False, skipinitialspace=True)
    except pd.errors.EmptyDataError:
        raise InputError(f"{where}: empty file (expected a header line with {','.join(cols)})") from None
    except (OSError, UnicodeDecodeError, pd.errors.ParserError) as exc:
        raise InputError(f"{where}: cannot read as CSV ({_first_line(exc)})") from None
    df.columns = [str(c).strip() for c in df.columns]
    missing = [c for c in cols if c not in df.columns]
    if missing:
        have = ", ".join(df.columns) if len(df.columns) else "none"
        raise ColumnsError(f"{where}: no column {missing[0]!r} (the file has: {have})", "columns")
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


def _load_mat(p: Path, columns, content: bytes) -> ActuatorRecord:
    import io

    where = p.name
    try:
        raw = sio.loadmat(io.BytesIO(content))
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
        raise ColumnsError(f"{where}: neither the EMPS variables (t, qm, vir, gtau) nor {', '.join(cols)} "
                           f"(the file has: {', '.join(names) or 'none'})", "variables")
    return ActuatorRecord(t=get(cols[0]), force=get(cols[1]), position=get(cols[2]), name=where, layout="mat")
