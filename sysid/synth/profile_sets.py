"""The rig's command profiles: the bundled sets (``v1``, ``v2``) and the profile-spec parser.

A spec string (:func:`parse_profiles`) is ``v1`` or ``v2`` (the 20 and 30 profiles of
``datasets/virtual-rig-v1``, ``-v2``), a YAML file (a list of ``{id, kind: poly, f0_N, t_d_s, n}`` /
``{id, kind: knots, knot_dt_s, knots_N: [...]}``), or an inline list
``poly:T_D:N[:F0],knots:F1;F2;...[@DT]``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from sysid._cli import parse_float
from sysid._errors import InputError
from sysid._io import load_yaml
from sysid.data.format import DatasetError, ProfileSpec

__all__ = ["RigProfile", "V1_PROFILES", "V2_PROFILES", "parse_profiles", "MAX_PROFILES", "MAX_KNOTS"]

MAX_PROFILES = 10_000   # profiles of one spec (a rig dataset lists profiles x trials <= 100 000 trials)
MAX_KNOTS = 10_000      # knots of one knots profile (the bundled ones have 41)


@dataclass(frozen=True)
class RigProfile:
    """A profile of a rig run: its id and command."""

    profile_id: str
    spec: ProfileSpec


def _poly(pid, t_d, n, f0=3.0):
    return RigProfile(pid, ProfileSpec("poly", f0_N=f0, t_d_s=t_d, n=n))


def _knots(pid, values, dt=0.005):
    return RigProfile(pid, ProfileSpec("knots", knot_dt_s=dt, knots_N=tuple(float(v) for v in values)))


_K = 41  # knots of the v1 profiles: 0.2 s at 5 ms
#: The 20 profiles of ``datasets/virtual-rig-v1``: fast and slow releases, poly and knots. The
#: plain model launches them at 79.8 (k10, the slowest full stroke it can do) to 99.0 rad/s (k01, k02).
V1_PROFILES: tuple[RigProfile, ...] = (
    _poly("p01", 0.01, 1.0), _poly("p02", 0.02, 2.0), _poly("p03", 0.05, 0.5), _poly("p04", 0.05, 2.0),
    _poly("p05", 0.10, 2.0), _poly("p06", 0.10, 4.0), _poly("p07", 0.20, 8.0), _poly("p08", 0.15, 0.5),
    _poly("p09", 0.20, 1.0), _poly("p10", 0.30, 1.0),
    _knots("k01", [3.0] * 8 + [-3.0] * 33),                       # docs/physics.md reference profile
    _knots("k02", [3.0] + [-3.0] * (_K - 1)),                     # fastest drop
    _knots("k03", [3.0] + [-1.0] * (_K - 1)),
    _knots("k04", [round(3.0 - 6.0 * i / (_K - 1), 6) for i in range(_K)]),   # linear 3 -> -3 N
    _knots("k05", [3.0] + [0.0] * (_K - 1)),
    _knots("k06", [3.0] + [1.0] * (_K - 1)),
    _knots("k07", [3.0] + [1.8] * (_K - 1)),                      # held at 1.8 N
    _knots("k08", [3.0] + [2.0] * 10 + [1.0] * 10 + [0.0] * (_K - 21)),     # 50 ms staircase 3, 2, 1, 0 N
    _knots("k09", [3.0] + [2.2] * (_K - 1)),                      # held at 2.2 N: plain 82.4 rad/s
    _knots("k10", [3.0, 2.5] + [3.0] * (_K - 2)),                 # plain model's slowest full stroke
)

#: The 30 profiles of ``datasets/virtual-rig-v2``: the 20 of v1 and 10 slow releases (commands held
#: at 0.5-2.5 N after the 3 N hold, a slow staircase, slow polynomial decays).
V2_PROFILES: tuple[RigProfile, ...] = V1_PROFILES + (
    _knots("h05", [3.0] + [0.5] * (_K - 1)), _knots("h12", [3.0] + [1.2] * (_K - 1)),
    _knots("h15", [3.0] + [1.5] * (_K - 1)), _knots("h20", [3.0] + [2.0] * (_K - 1)),
    _knots("h24", [3.0] + [2.4] * (_K - 1)), _knots("h25", [3.0] + [2.5] * (_K - 1)),
    _knots("h26", [3.0] + [2.4] * 20 + [1.5] * (_K - 21)),       # 100 ms at 2.4 N, then 1.5 N
    _poly("s01", 0.40, 1.0), _poly("s02", 0.30, 2.0), _poly("s03", 0.50, 0.5),
)


def parse_profiles(spec: str, what: str = "profiles") -> tuple[RigProfile, ...]:
    """Profiles of a spec string: ``v1``, ``v2``, a YAML file, or an inline list (module notes).

    ``what`` names the spec in error messages (a command line passes its option's name).

    Raises
    ------
    InputError
        Unknown name, unreadable file, or a malformed entry (one line naming it).
    """
    text = spec.strip()
    if not text:
        raise InputError(f"{what}: empty")
    if text == "v1":
        return V1_PROFILES
    if text == "v2":
        return V2_PROFILES
    p = Path(text)
    if p.suffix.lower() in (".yaml", ".yml") or (p.exists() and not p.is_dir()):
        return _profiles_from_yaml(p, what)
    items = text.split(",")
    if len(items) > MAX_PROFILES:
        raise InputError(f"{what}: {len(items)} profiles, more than the limit of {MAX_PROFILES}")
    out = []
    for k, item in enumerate(s.strip() for s in items):
        where = f"{what}: item {k + 1} ({item!r})"
        kind, sep, body = item.partition(":")
        if not sep:
            raise InputError(f"{where}: expected poly:T_D:N[:F0] or knots:F1;F2;...[@DT]")
        try:
            if kind == "poly":
                parts = body.split(":")
                if len(parts) not in (2, 3):
                    raise InputError(f"{where}: expected poly:T_D:N[:F0]")
                t_d, n = parse_float(parts[0], f"{where}: t_d"), parse_float(parts[1], f"{where}: n")
                f0 = parse_float(parts[2], f"{where}: f0") if len(parts) == 3 else 3.0
                ps = ProfileSpec("poly", f0_N=f0, t_d_s=t_d, n=n)
            elif kind == "knots":
                vals, _, dt_text = body.partition("@")
                dt = parse_float(dt_text, f"{where}: knot interval") if dt_text else 0.005
                cells = vals.split(";")
                if len(cells) > MAX_KNOTS:
                    raise InputError(f"{where}: {len(cells)} knots, more than the limit of {MAX_KNOTS}")
                values = tuple(parse_float(v, f"{where}: knot {j + 1}") for j, v in enumerate(cells))
                ps = ProfileSpec("knots", knot_dt_s=dt, knots_N=values)
            else:
                raise InputError(f"{where}: unknown profile kind {kind!r} (expected poly or knots)")
        except DatasetError as exc:
            raise InputError(f"{where}: {exc}") from None
        out.append(RigProfile(f"{'p' if kind == 'poly' else 'k'}{k + 1:02d}", ps))
    return tuple(out)


def _profiles_from_yaml(path: Path, what: str) -> tuple[RigProfile, ...]:
    """The profiles of a YAML file, read through :func:`sysid._io.load_yaml` (regular file, bounded
    size and nesting, UTF-8) and at most :data:`MAX_PROFILES` of them."""
    if not path.exists() and not path.is_symlink():
        raise InputError(f"{what}: {str(path)!r} not found")
    try:
        data = load_yaml(path, "profile set")
    except InputError as exc:
        raise InputError(f"{what}: {exc}") from None
    if not isinstance(data, list) or not data:
        raise InputError(f"{what}: {path}: expected a non-empty list of profiles")
    if len(data) > MAX_PROFILES:
        raise InputError(f"{what}: {path}: {len(data)} profiles, more than the limit of {MAX_PROFILES}")
    out, ids = [], set()
    for k, item in enumerate(data):
        where = f"{what}: {path}: entry {k + 1}"
        if not isinstance(item, dict):
            raise InputError(f"{where}: expected a mapping")
        pid = str(item.get("id", "")).strip()
        if not pid or not re.fullmatch(r"[A-Za-z0-9_.-]+", pid):
            raise InputError(f"{where}: 'id' must be a non-empty name of letters, digits, '_', '-', '.'")
        if pid in ids:
            raise InputError(f"{where}: duplicated id {pid!r}")
        ids.add(pid)
        try:
            kind = item.get("kind")
            if kind == "poly":
                ps = ProfileSpec("poly", f0_N=float(item.get("f0_N", 3.0)), t_d_s=float(item["t_d_s"]), n=float(item["n"]))
            elif kind == "knots":
                ps = ProfileSpec("knots", knot_dt_s=float(item.get("knot_dt_s", 0.005)),
                                 knots_N=tuple(float(v) for v in item["knots_N"]))
            else:
                raise InputError(f"{where}: unknown kind {kind!r} (expected poly or knots)")
        except KeyError as exc:
            raise InputError(f"{where}: missing key {exc.args[0]!r}") from None
        except (TypeError, ValueError) as exc:
            raise InputError(f"{where}: {exc}") from None
        if ps.kind == "knots" and len(ps.knots_N) > MAX_KNOTS:
            raise InputError(f"{where}: {len(ps.knots_N)} knots, more than the limit of {MAX_KNOTS}")
        out.append(RigProfile(pid, ps))
    return tuple(out)

