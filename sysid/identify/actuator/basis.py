"""The actuator model's parameters and its regressor: ``u = W(xd, xdd; v_s) theta``.

:func:`parameter_names` gives the parameters of a friction law (in the order of ``coef_``),
:data:`PARAM_UNITS` their SI units. :class:`Basis` builds the regressor columns of the inverse
dynamic model at full rate, and their derivative with respect to the Stribeck velocity ``v_s``
(the one nonlinear parameter); :class:`Regression` stacks the filtered and decimated
regression of one or more records (see :mod:`sysid.identify.actuator` for the model and the
method).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from sysid._errors import InputError
from sysid.identify.actuator.filters import decimate

__all__ = ["parameter_names", "PARAM_UNITS", "Basis", "Regression"]

#: SI unit of each parameter name.
PARAM_UNITS = {
    "mass": "kg", "viscous": "N s/m", "viscous_pos": "N s/m", "viscous_neg": "N s/m",
    "coulomb": "N", "coulomb_pos": "N", "coulomb_neg": "N", "static": "N", "static_pos": "N",
    "static_neg": "N", "stribeck_velocity": "m/s", "offset": "N",
}


def parameter_names(friction: str = "coulomb", asymmetric: bool = False, offset: Optional[bool] = None) -> tuple:
    """Names of the model's parameters, in the order of ``coef_`` (see the module docstring).

    Parameters
    ----------
    friction : {"coulomb", "stribeck"}
    asymmetric : bool
    offset : bool, optional
        Whether the constant force offset is a parameter (default: when symmetric).
    """
    Basis.check(friction, asymmetric, offset)
    return Basis(friction, asymmetric, offset).names


class Basis:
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
class Regression:
    """The stacked, filtered and decimated regression of one or more records."""

    y: np.ndarray            # (N,) force [N]
    parts: list              # per record: (qd, qdd, y_full, slice) at full rate
    decimation: int

    def design(self, basis: Basis, vs: Optional[float]) -> np.ndarray:
        return np.vstack([decimate(basis.columns(qd[sl], qdd[sl], vs), self.decimation)
                          for qd, qdd, _, sl in self.parts])

    def ddesign(self, basis: Basis, vs: float) -> np.ndarray:
        return np.vstack([decimate(basis.dcolumns(qd[sl], vs), self.decimation) for qd, _, _, sl in self.parts])
