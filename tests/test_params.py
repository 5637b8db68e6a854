"""The parameter set: names and values of docs/physics.md, validation, round trips."""

from __future__ import annotations

import copy
import dataclasses
import json
import math

import pytest
import torch
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

import sysid
from sysid import CatapultParams, ConfigError, load_params
from sysid.model.friction import CoulombFriction, LowSpeedFriction, StribeckFriction
from sysid.model.params import default_config_path

# docs/physics.md, "Parameters" and "Projectile flight": exactly these groups, keys (in this order) and values.
PHYSICS_MD = {
    "leg": {"projectile_mass": 0.022, "projectile_radius": 0.060, "arm_inertia": 1.5e-5,
            "theta0": 0.246, "theta_max": 2.35},
    "flexor": {"l_f": 0.0367, "gamma_f": 0.0, "l_t": 0.062, "phi_t": -0.687, "psi_a": 3.14159265},
    "extensor": {"l_e": 0.015, "gamma_e": 3.14159265, "a_e": 0.060, "phi_a": 0.0, "k": 2780.0,
                 "f_pl": 15.0, "theta_k": 2.0},
    "actuator": {"mass": 0.015, "damping": 5.75, "f_max": 3.0},
    "friction": {"law": "coulomb", "coulomb": 2.14, "static": 2.85, "stribeck_velocity": 0.05},
    "driver": {"force_constant": 2.5, "resistance": 4.5, "supply_voltage": 7.4, "pwm_hz": 62500},
    "launcher": {"pivot_height": 0.10, "mount_angle": -2.78539816, "landing_height": 0.0, "drag_coefficient": 0.47,
                 "air_density": 1.204, "projectile_density": 7850.0},
}


def _data(params: CatapultParams) -> dict:
    return copy.deepcopy(params.to_dict())


# ----------------------------------------------------------------------------- the shipped config
def test_config_file_has_exactly_the_physics_md_names_and_values():
    raw = yaml.safe_load(default_config_path().read_text())
    assert list(raw) == list(PHYSICS_MD)
    for group, keys in PHYSICS_MD.items():
        assert list(raw[group]) == list(keys), group
        for key, value in keys.items():
            assert raw[group][key] == value, f"{group}.{key}"


def test_loaded_params_match_physics_md(params):
    assert params.to_dict() == {g: {k: (v if isinstance(v, str) else float(v)) for k, v in keys.items()}
                                for g, keys in PHYSICS_MD.items()}
    assert CatapultParams.names() == [f"{g}.{k}" for g, keys in PHYSICS_MD.items() for k in keys]
    assert params.friction.law == CoulombFriction() and params.friction.law.name == "coulomb"
    assert isinstance(params.leg.theta0, float)


def test_derived_values_of_the_set(params):
    # I = I_arm + m_p r_p^2; F_bal = tau_e(theta0) / r(theta0) ~ 5.466 N (docs/physics.md), above f_max
    assert params.inertia == pytest.approx(1.5e-5 + 0.022 * 0.060**2, rel=1e-14)
    f_bal = float(sysid.model.mechanics.balance_force(params))
    assert f_bal == pytest.approx(5.466, abs=2e-3)
    assert f_bal > params.actuator.f_max


def test_load_params_default_path_is_the_checkout_config(params):
    assert default_config_path().name == "catapult.yaml"
    assert load_params(default_config_path()) == params


# ----------------------------------------------------------------------------- validation
def _set(group, key, value):
    def mutate(d):
        d[group][key] = value
    return mutate


def _delete(group, key=None):
    def mutate(d):
        if key is None:
            del d[group]
        else:
            del d[group][key]
    return mutate


def _many(**dotted):
    def mutate(d):
        for name, value in dotted.items():
            g, k = name.split("__")
            d[g][k] = value
    return mutate


INVALID = [
    ("unknown key", _set("leg", "colour", 1.0), r"unknown key 'leg\.colour'"),
    ("missing key", _delete("leg", "theta0"), r"missing key 'leg\.theta0'"),
    ("unknown group", lambda d: d.update(motor={"kv": 1.0}), r"unknown parameter group 'motor'"),
    ("missing group", _delete("driver"), r"missing parameter group 'driver'"),
    ("group not a mapping", lambda d: d.update(leg=[1, 2]), r"'leg' must be a mapping"),
    ("zero rotor mass", _set("actuator", "mass", 0.0), r"'actuator\.mass' must be positive"),
    ("negative projectile mass", _set("leg", "projectile_mass", -0.022), r"'leg\.projectile_mass' must be positive"),
    ("zero inertia", _set("leg", "arm_inertia", 0.0), r"'leg\.arm_inertia' must be positive"),
    ("zero stiffness", _set("extensor", "k", 0.0), r"'extensor\.k' must be positive"),
    ("negative stiffness", _set("extensor", "k", -2780.0), r"'extensor\.k' must be positive"),
    ("zero length l_f", _set("flexor", "l_f", 0.0), r"'flexor\.l_f' must be positive"),
    ("negative length l_t", _set("flexor", "l_t", -0.062), r"'flexor\.l_t' must be positive"),
    ("zero length a_e", _set("extensor", "a_e", 0.0), r"'extensor\.a_e' must be positive"),
    ("negative damping", _set("actuator", "damping", -1.0), r"'actuator\.damping' must be non-negative"),
    ("negative preload", _set("extensor", "f_pl", -1.0), r"'extensor\.f_pl' must be non-negative"),
    ("nan", _set("leg", "theta0", math.nan), r"'leg\.theta0' must be finite"),
    ("inf", _set("extensor", "k", math.inf), r"'extensor\.k' must be finite"),
    ("inf string", _set("actuator", "f_max", "inf"), r"'actuator\.f_max' must be finite"),
    ("non-numeric", _set("actuator", "damping", "lots"), r"'actuator\.damping' must be a number"),
    ("none", _set("actuator", "mass", None), r"'actuator\.mass' must be a number"),
    ("bool", _set("actuator", "mass", True), r"'actuator\.mass' must be a number"),
    ("list", _set("flexor", "l_f", [0.03, 0.04]), r"'flexor\.l_f' must be a number"),
    ("bad friction law", _set("friction", "law", "viscous"), r"'friction\.law' must be one of coulomb, stribeck"),
    ("friction law not a string", _set("friction", "law", 3), r"'friction\.law' must be a string"),
    ("static below coulomb", _set("friction", "static", 2.0), r"'friction\.static' must be >= 'friction\.coulomb'"),
    # l_f = l_t and beta = theta + gamma_f - phi_t = 0 at theta0: F meets the lump, the line has no length
    ("flexor cannot close", _many(flexor__l_f=0.05, flexor__l_t=0.05, flexor__phi_t=0.246),
     r"flexor geometry cannot close.*flexor\.phi_t"),
    # beta crosses 0 inside [theta0, theta_max] (at theta = 1): the moment arm changes sign
    ("beta hits 0 in range", _many(flexor__l_f=0.05, flexor__l_t=0.05, flexor__phi_t=1.0),
     r"flexor geometry.*flexor\.phi_t"),
    # beta crosses pi inside the range: the moment arm changes sign
    ("moment arm changes sign", _set("flexor", "phi_t", -2.0), r"moment arm must stay positive.*flexor\.phi_t"),
    # spring attachment in front of the knee: the spring lengthens as the leg extends
    ("spring does not drive", _set("extensor", "gamma_e", 0.0), r"extensor geometry.*extensor\.theta_k"),
    ("theta_k below theta0", _set("extensor", "theta_k", 0.2), r"'extensor\.theta_k' must be larger than 'leg\.theta0'"),
    ("theta_k equal theta0", _set("extensor", "theta_k", 0.246), r"'extensor\.theta_k' must be larger than 'leg\.theta0'"),
    ("theta_max below theta0", _set("leg", "theta_max", 0.1), r"'leg\.theta0' must be smaller than 'leg\.theta_max'"),
]


@pytest.mark.parametrize("mutate, match", [c[1:] for c in INVALID], ids=[c[0] for c in INVALID])
def test_invalid_parameters_raise_config_error_naming_the_key(params, mutate, match):
    data = _data(params)
    mutate(data)
    with pytest.raises(ConfigError, match=match) as info:
        CatapultParams.from_dict(data, source="test.yaml")
    message = str(info.value)
    assert message.startswith("test.yaml: ")
    assert "\n" not in message
    assert isinstance(info.value, ValueError)


def test_not_a_mapping():
    with pytest.raises(ConfigError, match="expected a mapping of parameter groups"):
        CatapultParams.from_dict([1, 2, 3])


def test_load_params_file_errors(tmp_path):
    with pytest.raises(ConfigError, match=r"missing\.yaml: cannot read config"):
        load_params(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("leg: [unclosed\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: invalid YAML at line"):
        load_params(bad)
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    with pytest.raises(ConfigError, match="missing parameter group 'leg'"):
        load_params(empty)


def test_load_params_from_a_written_file_and_overrides(tmp_path, params):
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(params.to_dict()))
    assert load_params(path) == params
    p2 = load_params(path, overrides={"actuator.mass": 0.02})
    assert p2.actuator.mass == 0.02
    with pytest.raises(ConfigError, match=r"unknown parameter 'actuator\.weight'"):
        load_params(path, overrides={"actuator.weight": 0.02})


# ----------------------------------------------------------------------------- round trips
def test_with_overrides_round_trip(params):
    p2 = params.with_overrides({"actuator.mass": 0.03, "friction.law": "stribeck", "extensor.k": "3000"})
    assert p2.actuator.mass == 0.03 and p2.friction.law == StribeckFriction() and p2.extensor.k == 3000.0
    assert p2.leg == params.leg and p2.flexor == params.flexor and p2.driver == params.driver
    assert params.actuator.mass == 0.015  # the original is untouched (frozen)
    back = p2.with_overrides({"actuator.mass": 0.015, "friction.law": "coulomb", "extensor.k": 2780.0})
    assert back == params
    assert params.with_overrides({}) == params


@pytest.mark.parametrize("overrides, match", [
    ({"actuator.weight": 1.0}, r"--set: unknown parameter 'actuator\.weight'"),
    ({"actuator": 1.0}, r"--set: unknown parameter 'actuator'"),
    ({"leg.theta0.x": 1.0}, r"--set: unknown parameter 'leg\.theta0\.x'"),
    ({"actuator.mass": -1.0}, r"--set: 'actuator\.mass' must be positive"),
    ({"actuator.mass": "heavy"}, r"--set: 'actuator\.mass' must be a number"),
    ({"friction.law": "sticky"}, r"--set: 'friction\.law' must be one of"),
])
def test_with_overrides_rejects(params, overrides, match):
    with pytest.raises(ConfigError, match=match):
        params.with_overrides(overrides)


def test_to_dict_from_dict_round_trip(params):
    d = params.to_dict()
    json.dumps(d)  # plain Python values only
    assert CatapultParams.from_dict(d) == params
    assert CatapultParams.from_dict(d).to_dict() == d


@settings(max_examples=25, deadline=None)
@given(mass=st.floats(1e-4, 1.0), damping=st.floats(0.0, 50.0), k=st.floats(100.0, 1e5),
       coulomb=st.floats(0.0, 5.0), extra=st.floats(0.0, 5.0), law=st.sampled_from(["coulomb", "stribeck"]))
def test_round_trips_over_valid_sets(mass, damping, k, coulomb, extra, law):
    base = load_params()
    overrides = {"actuator.mass": mass, "actuator.damping": damping, "extensor.k": k,
                 "friction.coulomb": coulomb, "friction.static": coulomb + extra, "friction.law": law}
    p = base.with_overrides(overrides)
    for name, value in overrides.items():
        g, key = name.split(".")
        got = getattr(getattr(p, g), key)
        assert (got.name if key == "law" else got) == value
    assert CatapultParams.from_dict(p.to_dict()) == p
    original = {name: getattr(getattr(base, name.split(".")[0]), name.split(".")[1]) for name in overrides}
    assert p.with_overrides(original) == base


# ----------------------------------------------------------------------------- friction law objects
def test_friction_law_is_an_object_resolved_from_its_name(params):
    assert isinstance(params.friction.law, CoulombFriction) and str(params.friction.law) == "coulomb"
    assert params.to_dict()["friction"]["law"] == "coulomb"                      # the file's spelling
    s = params.with_overrides({"friction.law": " Stribeck"})
    assert s.friction.law == StribeckFriction()
    assert params.replace(**{"friction.law": "stribeck"}).friction.law == StribeckFriction()
    film = LowSpeedFriction(kappa=2.5, lam=14.0)
    for p in (params.with_friction_law(film), params.with_overrides({"friction.law": film}),
              params.replace(**{"friction.law": film})):
        assert p.friction.law is film and p.leg == params.leg
    # an object law survives other overrides and tensor conversion; a batched set keeps it
    p = params.with_friction_law(film).with_overrides({"actuator.mass": 0.02})
    assert p.friction.law is film and p.as_tensors().friction.law is film
    b = p.replace(**{"friction.static": torch.tensor([2.9, 3.0], dtype=torch.float64)})
    assert b.index(torch.tensor([1])).friction.law is film and float(b.index(torch.tensor([1])).friction.static) == 3.0
    with pytest.raises(ConfigError, match=r"with_friction_law: 'friction\.law' must be one of coulomb, stribeck, got 'film'"):
        params.with_friction_law("film")
    with pytest.raises(ConfigError, match=r"with_friction_law: 'friction\.law' must be a string .* or a friction law object"):
        params.with_friction_law(3)
    with pytest.raises(ConfigError, match=r"rig: 'friction\.law' must be one of"):
        params.replace(**{"friction.law": "film"}).validate("rig")
    with pytest.raises(dataclasses.FrozenInstanceError):
        film.kappa = 1.0                                                        # type: ignore[misc]
    with pytest.raises(sysid.InputError, match="kappa must be >= 0 and lam > 0"):
        LowSpeedFriction(kappa=1.0, lam=0.0)


# ----------------------------------------------------------------------------- tensors
def test_replace_with_tensors_keeps_the_graph(params):
    mass = torch.tensor(0.02, requires_grad=True)
    arm = torch.tensor(2e-5, requires_grad=True)
    p = params.replace(**{"actuator.mass": mass, "leg.arm_inertia": arm})
    assert p.actuator.mass is mass and p.leg.arm_inertia is arm
    assert p.actuator.damping == params.actuator.damping and p.flexor == params.flexor
    assert params.actuator.mass == 0.015 and params.leg.arm_inertia == 1.5e-5  # original untouched
    inertia = p.inertia
    inertia.backward()
    assert arm.grad is not None and float(arm.grad) == pytest.approx(1.0)
    t = p.as_tensors()
    assert t.actuator.mass.dtype == torch.float64 and t.friction.law == params.friction.law
    assert t.actuator.mass.requires_grad  # as_tensors keeps the graph
    assert t.to_dict() == p.to_dict()


def test_replace_with_batched_tensors(params):
    masses = torch.tensor([0.01, 0.015, 0.02])
    p = params.replace(**{"actuator.mass": masses})
    assert p.actuator.mass.shape == (3,)
    sub = p.index(torch.tensor([0, 2]))
    assert torch.equal(sub.actuator.mass, masses[[0, 2]])
    assert sub.actuator.damping == params.actuator.damping
    assert dataclasses.is_dataclass(sub) and sub.leg == params.leg


def test_replace_rejects_unknown_names(params):
    with pytest.raises(ConfigError, match=r"unknown parameter 'actuator\.weight'"):
        params.replace(**{"actuator.weight": 1.0})
    with pytest.raises(ConfigError, match=r"unknown parameter 'mass'"):
        params.replace(mass=1.0)


def test_params_are_frozen(params):
    with pytest.raises(dataclasses.FrozenInstanceError):
        params.actuator.mass = 1.0  # type: ignore[misc]


# ----------------------------------------------------------------------------- the optional launcher group
def test_launcher_group_is_optional_and_validated():
    p = load_params()
    data = _data(p)
    del data["launcher"]
    q = CatapultParams.from_dict(data, source="old.yaml")  # a file from before the group: its defaults
    assert q.launcher == p.launcher and float(q.launcher.mount_angle) == pytest.approx(math.pi / 4 - math.pi / 2 - 2.0)
    bad = _data(p)
    bad["launcher"]["projectile_density"] = 0.0
    with pytest.raises(ConfigError, match=r"old.yaml: 'launcher.projectile_density' must be positive"):
        CatapultParams.from_dict(bad, source="old.yaml")
    bad = _data(p)
    bad["launcher"]["height"] = 1.0
    with pytest.raises(ConfigError, match=r"unknown key 'launcher.height'"):
        CatapultParams.from_dict(bad, source="old.yaml")
    assert p.with_overrides({"launcher.pivot_height": 0.5}).launcher.pivot_height == 0.5
