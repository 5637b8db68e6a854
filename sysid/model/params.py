"""Typed physical parameter set of the catapult (docs/physics.md, "Parameters").

The set is a frozen :class:`CatapultParams` made of one frozen dataclass per group
(``leg``, ``flexor``, ``extensor``, ``actuator``, ``friction``, ``driver``), with exactly
the group and key names of ``configs/catapult.yaml``. All values are SI units.

``friction.law`` is a friction-law object (:mod:`sysid.model.friction`). A parameter file,
an override mapping or :meth:`CatapultParams.replace` may give it by name (``coulomb``,
``stribeck``): the name becomes its object when the group is built. A law with constants of
its own (the virtual rig's :class:`~sysid.model.friction.LowSpeedFriction`) is passed as an
object (:meth:`CatapultParams.with_friction_law`, or as an override's value).

Fields hold Python floats after loading. :meth:`CatapultParams.as_tensors` returns a copy
whose numeric fields are torch tensors (scalars, or shape ``(batch,)`` for batched
parameter sets), which is what the simulator consumes; gradients with respect to any
physical parameter flow through such tensors.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Union

import torch

from sysid._defaults import default_config_path
from sysid._errors import ConfigError, finite_float
from sysid._io import load_yaml
from sysid.model.friction import LAW_NAMES, AbstractFriction, law_from_name

__all__ = [
    "Leg",
    "Flexor",
    "Extensor",
    "Actuator",
    "Friction",
    "Driver",
    "CatapultParams",
    "load_params",
    "default_config_path",
    "FRICTION_LAWS",
    "MAX_MAGNITUDE",
    "Launcher",
    "LAUNCHER_DEFAULTS",
]

Scalar = Union[float, torch.Tensor]
FRICTION_LAWS = LAW_NAMES  # the law names a parameter file may give


#: Largest magnitude a value of each unit may have. The bounds are generous (orders of magnitude
#: beyond any bench-top catapult: the project's spring has k = 2780 N/m, the leg 1.5e-5 kg m^2)
#: and exist so that a typo such as ``extensor.k = 1e300`` is named here, with its key, instead of
#: surfacing later as a non-finite state of the simulator.
MAX_MAGNITUDE: dict[str, float] = {
    "kg": 1e3, "m": 10.0, "kg m^2": 1e3, "rad": 100.0, "N/m": 1e7, "N": 1e5, "N s/m": 1e5, "m/s": 1e3,
    "N/A": 1e4, "ohm": 1e6, "V": 1e5, "Hz": 1e9, "1": 1e3, "kg/m^3": 1e5,
}


def _f(unit: str, doc: str, check: str = "any") -> Any:
    """A float field with its unit, description, sign check (``positive``/``nonneg``/``any``) and
    magnitude bound (:data:`MAX_MAGNITUDE` of its unit)."""
    return field(metadata={"unit": unit, "doc": doc, "check": check, "max": MAX_MAGNITUDE[unit]})


@dataclass(frozen=True)
class Leg:
    """Leg and projectile. ``I = arm_inertia + projectile_mass * projectile_radius**2``."""

    projectile_mass: Scalar = _f("kg", "projectile (steel ball) mass", "positive")
    projectile_radius: Scalar = _f("m", "projectile distance from the knee along the leg", "positive")
    arm_inertia: Scalar = _f("kg m^2", "leg inertia about the knee", "positive")
    theta0: Scalar = _f("rad", "flexed rest angle, a hard stop")
    theta_max: Scalar = _f("rad", "mechanical extension limit")


@dataclass(frozen=True)
class Flexor:
    """Flexor line: attachment F = (l_f, theta + gamma_f) on the leg, lump L = (l_t, phi_t)."""

    l_f: Scalar = _f("m", "knee to flexor attachment F", "positive")
    gamma_f: Scalar = _f("rad", "angle of F relative to the leg axis")
    l_t: Scalar = _f("m", "knee to lump (point pulley) L", "positive")
    phi_t: Scalar = _f("rad", "angle of L in the femur frame")
    psi_a: Scalar = _f("rad", "direction of the line from L to the rotor")


@dataclass(frozen=True)
class Extensor:
    """Extensor spring from E = (l_e, theta + gamma_e) on the leg to anchor A = (a_e, phi_a)."""

    l_e: Scalar = _f("m", "knee to spring attachment E", "positive")
    gamma_e: Scalar = _f("rad", "angle of E relative to the leg axis")
    a_e: Scalar = _f("m", "knee to spring anchor A", "positive")
    phi_a: Scalar = _f("rad", "angle of A in the femur frame")
    k: Scalar = _f("N/m", "spring stiffness", "positive")
    f_pl: Scalar = _f("N", "spring preload", "nonneg")
    theta_k: Scalar = _f("rad", "leg angle at which the spring reaches its preload length")


@dataclass(frozen=True)
class Actuator:
    """Voice-coil rotor: mass m, viscous damping c, force limit f_max (|f_fc| <= f_max)."""

    mass: Scalar = _f("kg", "rotor mass", "positive")
    damping: Scalar = _f("N s/m", "viscous damping (back-EMF and mechanics)", "nonneg")
    f_max: Scalar = _f("N", "actuator force limit", "positive")


@dataclass(frozen=True)
class Friction:
    """Rotor friction: the law object and the levels it reads.

    ``law`` is an :class:`~sysid.model.friction.AbstractFriction` (e.g. ``CoulombFriction()``:
    static/kinetic, or ``StribeckFriction()``); a known name given instead (``"coulomb"``,
    ``"stribeck"``) is turned into its object here. Any other value is kept as given, for
    :meth:`CatapultParams.validate` to reject with the key's name.
    """

    law: AbstractFriction = field(metadata={"unit": "", "doc": "friction law", "check": "law"})
    coulomb: Scalar = _f("N", "kinetic (Coulomb) friction force", "nonneg")
    static: Scalar = _f("N", "static (breakaway) friction force", "nonneg")
    stribeck_velocity: Scalar = _f("m/s", "Stribeck velocity", "positive")

    def __post_init__(self):
        if isinstance(self.law, str) and self.law in LAW_NAMES:
            object.__setattr__(self, "law", law_from_name(self.law))


@dataclass(frozen=True)
class Driver:
    """Motor driver and coil: used to convert newtons to PWM duty (export)."""

    force_constant: Scalar = _f("N/A", "voice-coil force constant", "positive")
    resistance: Scalar = _f("ohm", "coil resistance", "positive")
    supply_voltage: Scalar = _f("V", "driver supply voltage", "positive")
    pwm_hz: Scalar = _f("Hz", "PWM carrier frequency", "positive")


@dataclass(frozen=True)
class Launcher:
    """Where the catapult stands and what the ball flies through (docs/physics.md, "Projectile flight").

    Optional in a parameter file: a file without the group gets :data:`LAUNCHER_DEFAULTS` (a
    knee 10 cm above the landing plane, mounted so that a full-stroke launch leaves at 45 degrees,
    a steel ball in still air).
    """

    pivot_height: Scalar = _f("m", "height of the knee above the landing plane's reference")
    mount_angle: Scalar = _f("rad", "direction of the femur axis from the world's +x, counter-clockwise")
    landing_height: Scalar = _f("m", "height of the landing plane")
    drag_coefficient: Scalar = _f("1", "drag coefficient of the ball (0: no drag)", "nonneg")
    air_density: Scalar = _f("kg/m^3", "air density", "nonneg")
    projectile_density: Scalar = _f("kg/m^3", "density of the ball (sets its diameter from its mass)", "positive")


#: The ``launcher`` group of a parameter file that has none (docs/physics.md, "Projectile flight").
LAUNCHER_DEFAULTS: dict[str, float] = {
    "pivot_height": 0.10, "mount_angle": -2.78539816, "landing_height": 0.0, "drag_coefficient": 0.47,
    "air_density": 1.204, "projectile_density": 7850.0,
}
_OPTIONAL_GROUPS = {"launcher": LAUNCHER_DEFAULTS}


_GROUPS: dict[str, type] = {
    "leg": Leg,
    "flexor": Flexor,
    "extensor": Extensor,
    "actuator": Actuator,
    "friction": Friction,
    "driver": Driver,
    "launcher": Launcher,
}


def _is_tensor(v: Any) -> bool:
    return isinstance(v, torch.Tensor)


def _float_value(v: Any) -> float:
    return float(v.detach().max()) if _is_tensor(v) else float(v)


@dataclass(frozen=True)
class CatapultParams:
    """The complete physical parameter set (SI units), one frozen dataclass per group.

    Construct with :func:`load_params` or :meth:`from_dict`; both validate. Derived
    quantities used by both hybrid models are properties here (leg inertia) or in
    :mod:`sysid.model.mechanics` (balance force, geometry).
    """

    leg: Leg
    flexor: Flexor
    extensor: Extensor
    actuator: Actuator
    friction: Friction
    driver: Driver
    launcher: Launcher = None  # type: ignore[assignment]  # filled with LAUNCHER_DEFAULTS when omitted

    def __post_init__(self) -> None:
        if self.launcher is None:
            object.__setattr__(self, "launcher", Launcher(**LAUNCHER_DEFAULTS))

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "config") -> "CatapultParams":
        """Build and validate from a nested mapping ``{group: {key: value}}``.

        Raises
        ------
        ConfigError
            One line naming ``source`` and the dotted key: unknown or missing key,
            non-numeric or non-finite value, non-positive mass/stiffness/length,
            unknown friction law, or geometry that cannot close.
        """
        if not isinstance(data, Mapping):
            raise ConfigError(f"{source}: expected a mapping of parameter groups, got {type(data).__name__}")
        for g in data:
            if g not in _GROUPS:
                raise ConfigError(f"{source}: unknown parameter group '{g}' (expected one of {', '.join(_GROUPS)})")
        groups = {}
        for gname, gcls in _GROUPS.items():
            if gname not in data and gname in _OPTIONAL_GROUPS:
                gdata = _OPTIONAL_GROUPS[gname]
            elif gname not in data:
                raise ConfigError(f"{source}: missing parameter group '{gname}'")
            else:
                gdata = data[gname]
            if not isinstance(gdata, Mapping):
                raise ConfigError(f"{source}: '{gname}' must be a mapping of keys to values")
            names = [f.name for f in dataclasses.fields(gcls)]
            for key in gdata:
                if key not in names:
                    raise ConfigError(f"{source}: unknown key '{gname}.{key}'")
            kwargs = {}
            for f in dataclasses.fields(gcls):
                dotted = f"{gname}.{f.name}"
                if f.name not in gdata:
                    raise ConfigError(f"{source}: missing key '{dotted}'")
                kwargs[f.name] = _coerce(gdata[f.name], f, dotted, source)
            groups[gname] = gcls(**kwargs)
        params = cls(**groups)
        params.validate(source)
        return params

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Nested plain-Python mapping (floats), the inverse of :meth:`from_dict`."""
        out: dict[str, dict[str, Any]] = {}
        for gname in _GROUPS:
            grp = getattr(self, gname)
            out[gname] = {
                f.name: (str(getattr(grp, f.name)) if f.name == "law" else _float_value(getattr(grp, f.name)))
                for f in dataclasses.fields(grp)
            }
        return out

    def with_overrides(self, overrides: Mapping[str, Any], source: str = "--set") -> "CatapultParams":
        """Return a validated copy with dotted-name overrides, e.g. ``{"actuator.mass": 0.02}``.

        ``friction.law`` takes a name (``"stribeck"``) or a law object; without an override
        the copy keeps this set's law object.
        """
        data = self.to_dict()
        data["friction"]["law"] = self.friction.law
        for dotted, value in overrides.items():
            parts = dotted.split(".")
            if len(parts) != 2 or parts[0] not in data or parts[1] not in data[parts[0]]:
                raise ConfigError(f"{source}: unknown parameter '{dotted}'")
            data[parts[0]][parts[1]] = value
        return CatapultParams.from_dict(data, source=source)

    def replace(self, **dotted: Any) -> "CatapultParams":
        """Copy with fields replaced by dotted name (``replace(**{"actuator.mass": t})``).

        Unlike :meth:`with_overrides` this accepts tensors (for gradients or batched
        parameter sets) and does not re-validate. ``friction.law`` takes a law object or a
        name (:class:`Friction`).
        """
        groups = {g: getattr(self, g) for g in _GROUPS}
        for name, value in dotted.items():
            g, _, key = name.partition(".")
            if g not in groups or key not in {f.name for f in dataclasses.fields(groups[g])}:
                raise ConfigError(f"replace: unknown parameter '{name}'")
            groups[g] = dataclasses.replace(groups[g], **{key: value})
        return CatapultParams(**groups)

    def with_friction_law(self, law: Union[AbstractFriction, str]) -> "CatapultParams":
        """Copy with ``friction.law`` replaced by ``law`` (a law object or a name), checked.

        Tensor fields are kept as they are (batched or differentiable sets stay so).

        Raises
        ------
        ConfigError
            ``law`` is neither a law object nor a known name.
        """
        out = self.replace(**{"friction.law": law})
        _check_law(out.friction.law, "with_friction_law")
        return out

    # ------------------------------------------------------------------ validation
    def validate(self, source: str = "config") -> None:
        """Check signs, magnitudes (:data:`MAX_MAGNITUDE`) and geometry; raise :class:`ConfigError` naming the key."""
        for gname in _GROUPS:
            grp = getattr(self, gname)
            for f in dataclasses.fields(grp):
                v = getattr(grp, f.name)
                check = f.metadata["check"]
                if check == "law":
                    continue
                fv = _float_value(v) if not _is_tensor(v) else v.detach()
                bad_pos = (fv <= 0) if check == "positive" else (fv < 0) if check == "nonneg" else False
                if _is_tensor(bad_pos):
                    bad_pos = bool(bad_pos.any())
                if bad_pos:
                    what = "positive" if check == "positive" else "non-negative"
                    raise ConfigError(f"{source}: '{gname}.{f.name}' must be {what} ({f.metadata['unit']}), got {_float_value(v)!r}")
                big = (fv.abs() > f.metadata["max"]) if _is_tensor(fv) else abs(fv) > f.metadata["max"]
                if _is_tensor(big):
                    big = bool(big.any())
                if big:
                    val = float(fv.reshape(-1)[fv.abs().argmax()]) if _is_tensor(fv) else fv
                    raise ConfigError(f"{source}: '{gname}.{f.name}' = {val:g} {f.metadata['unit']} is outside the "
                                      f"physical range (|value| <= {f.metadata['max']:g} {f.metadata['unit']})")
        _check_law(self.friction.law, source)
        if _float_value(self.friction.static) < _float_value(self.friction.coulomb) - 1e-15:
            raise ConfigError(f"{source}: 'friction.static' must be >= 'friction.coulomb'")
        lg, ex = self.leg, self.extensor
        if not _float_value(lg.theta0) < _float_value(lg.theta_max):
            raise ConfigError(f"{source}: 'leg.theta0' must be smaller than 'leg.theta_max'")
        if not _float_value(lg.theta0) < _float_value(ex.theta_k):
            raise ConfigError(f"{source}: 'extensor.theta_k' must be larger than 'leg.theta0' (spring preload length reached after release)")
        from sysid.model import mechanics  # local import: mechanics depends on this module

        mechanics.check_geometry(self, source)

    # ------------------------------------------------------------------ derived values
    # Derived constants are cached per instance (the instance is immutable; a simulation
    # converts its parameters with as_tensors() once, so a cache never outlives one graph).
    # A plain attribute cache (no functools.cached_property: its lock breaks torch.compile graphs).
    def _cached(self, name: str, fn):
        d = self.__dict__
        if name not in d:
            object.__setattr__(self, name, fn())
        return d[name]

    @property
    def inertia(self) -> Scalar:
        """Leg inertia about the knee, ``I = I_arm + m_p r_p^2`` [kg m^2]."""
        return self._cached("_inertia", lambda: self.leg.arm_inertia + self.leg.projectile_mass * self.leg.projectile_radius**2)

    @property
    def spring_rest_length(self) -> Scalar:
        """Spring length at its preload length, ``s(theta_k)`` [m]."""
        from sysid.model import mechanics
        return self._cached("_spring_rest", lambda: mechanics.spring_geometry(self.extensor.theta_k, self).length)

    @property
    def flexor_rest_length(self) -> Scalar:
        """Flexor segment length at rest, ``d(theta0)`` [m]."""
        from sysid.model import mechanics
        return self._cached("_flexor_rest", lambda: mechanics.flexor_geometry(self.leg.theta0, self).length)

    def _warm(self) -> "CatapultParams":
        """Fill the derived-constant cache (before a compiled region reads it)."""
        self.inertia, self.spring_rest_length, self.flexor_rest_length  # noqa: B018
        return self

    def as_tensors(self, dtype: torch.dtype = torch.float64, device: Union[str, torch.device, None] = None) -> "CatapultParams":
        """Copy whose numeric fields are tensors of ``dtype`` on ``device``.

        Fields that already are tensors are moved/cast (keeping their graph); floats become
        0-d tensors. The friction law object is shared.
        """
        groups = {}
        for gname in _GROUPS:
            grp = getattr(self, gname)
            kw = {}
            for f in dataclasses.fields(grp):
                v = getattr(grp, f.name)
                if f.name == "law":
                    kw[f.name] = v
                elif _is_tensor(v):
                    kw[f.name] = v.to(dtype=dtype, device=device)
                else:
                    kw[f.name] = torch.tensor(float(v), dtype=dtype, device=device)
            groups[gname] = type(grp)(**kw)
        return CatapultParams(**groups)._warm()

    def index(self, idx: torch.Tensor) -> "CatapultParams":
        """Rows ``idx`` of a batched parameter set (0-d fields are kept as they are)."""
        if not self._batched():
            return self
        groups = {}
        for gname in _GROUPS:
            grp = getattr(self, gname)
            kw = {}
            for f in dataclasses.fields(grp):
                v = getattr(grp, f.name)
                kw[f.name] = v[idx] if (_is_tensor(v) and v.dim() > 0) else v
            groups[gname] = type(grp)(**kw)
        return CatapultParams(**groups)._warm()

    def requires_grad(self) -> bool:
        """Whether any numeric field is a tensor that requires grad."""
        return any(_is_tensor(getattr(getattr(self, g), f.name)) and getattr(getattr(self, g), f.name).requires_grad
                   for g in _GROUPS for f in dataclasses.fields(_GROUPS[g]) if f.name != "law")

    def _batched(self) -> bool:
        d = self.__dict__
        if "_is_batched" not in d:
            object.__setattr__(self, "_is_batched", any(
                _is_tensor(getattr(getattr(self, g), f.name)) and getattr(getattr(self, g), f.name).dim() > 0
                for g in _GROUPS for f in dataclasses.fields(_GROUPS[g])))
        return d["_is_batched"]

    @staticmethod
    def names() -> list[str]:
        """All dotted parameter names, in file order."""
        return [f"{g}.{f.name}" for g, c in _GROUPS.items() for f in dataclasses.fields(c)]


def _check_law(law: Any, source: str) -> None:
    """Raise a one-line :class:`ConfigError` unless ``law`` is a friction-law object."""
    if isinstance(law, AbstractFriction):
        return
    if isinstance(law, str):
        raise ConfigError(f"{source}: 'friction.law' must be one of {', '.join(LAW_NAMES)}, got {law!r}")
    raise ConfigError(f"{source}: 'friction.law' must be a string (a friction law name, e.g. {', '.join(LAW_NAMES)}) "
                      f"or a friction law object, got {type(law).__name__}")


def _coerce(value: Any, f: dataclasses.Field, dotted: str, source: str) -> Any:
    if f.metadata["check"] == "law":
        if isinstance(value, AbstractFriction):
            return value
        if not isinstance(value, str):
            raise ConfigError(f"{source}: '{dotted}' must be a string (a friction law name, e.g. {', '.join(FRICTION_LAWS)})")
        return value.strip().lower()
    if isinstance(value, bool):
        raise ConfigError(f"{source}: '{dotted}' must be a number, got {value!r}")
    return finite_float(value, f"{source}: '{dotted}'", ConfigError)



def load_params(path: Union[str, Path, None] = None, overrides: Mapping[str, Any] | None = None) -> CatapultParams:
    """Load and validate a parameter file (default ``configs/catapult.yaml``).

    Parameters
    ----------
    path
        YAML file with the six groups of docs/physics.md.
    overrides
        Optional dotted-name overrides (``{"actuator.mass": 0.02}``), applied before validation.

    Raises
    ------
    ConfigError
        Missing, unreadable, non-regular or oversized file, non-UTF-8 text, invalid or too deeply
        nested YAML, or any validation failure (one line naming the file and key).
    """
    p = Path(path) if path is not None else default_config_path()
    data = load_yaml(p, "config", error=ConfigError)
    params = CatapultParams.from_dict(data if data is not None else {}, source=str(p))
    if overrides:
        params = params.with_overrides(overrides, source=f"{p} --set")
    return params
