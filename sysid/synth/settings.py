"""Everything the virtual rig adds to the parameter file: film constants, variation, camera, timing.

:class:`RigSettings` is written whole to a rig dataset's ``truth.json`` (``settings``); its film
constants ``kappa, lam`` define the rig's friction law
(:class:`sysid.model.friction.LowSpeedFriction`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from sysid._errors import InputError
from sysid.model.friction import LowSpeedFriction
from sysid.synth.post_launch import POST_LAUNCH, GentleStop, PostLaunch

__all__ = ["RigSettings", "V2_FILM"]

#: Film constants of ``datasets/virtual-rig-v2`` (``--kappa 2.5 --lam 14``): a weaker film than v1's
#: (``kappa 5, lam 3``) that thins out at a ~5x higher sliding speed (``v_f = 0.7 m/s``), so that it
#: still drags during the first part of the stroke. Fast drops (commands at or below 0 N) pay little
#: (2-10 ms, 1-4 rad/s); releases that keep the command above ~1.5 N creep through it for 35-80 ms
#: and launch below 80 rad/s (the paper's failing regime).
V2_FILM: tuple[float, float] = (2.5, 14.0)


@dataclass(frozen=True)
class RigSettings:
    """Everything the rig adds to the parameter file (all of it goes to ``truth.json``).

    Attributes
    ----------
    kappa, lam : float
        :class:`LowSpeedFriction` constants (dimensionless).
    variation : dict
        Relative standard deviation of the log-normal trial-to-trial variation, by dotted
        parameter name.
    fps : float
        Camera frame rate [1/s].
    trigger_offset_s : (float, float)
        Range of the command start after the first frame [s] (uniform).
    rotation_rad : (float, float)
        Range of the image frame's rotation relative to the femur frame [rad] (drawn once per run).
    pivot_mm : (float, float, float, float)
        Ranges ``(x_lo, x_hi, y_lo, y_hi)`` of the knee's image position [mm] (once per run).
    pivot_jitter_mm : float
        Per-trial shift of the whole rig in the image [mm] (standard deviation).
    r_base_mm, r_arm_mm : float
        Distances of the base marker (femur axis) and the arm marker (leg axis) from the knee [mm].
    noise_mm : float
        Tracking noise [mm] per coordinate and frame (standard deviation).
    dropouts_per_s : (float, float, float)
        Mean number of tracking gaps per second of recording, pivot / base / arm.
    dropout_frames : (int, int)
        Range of a gap's length [frames].
    post_launch_s : float
        Recording after a full-stroke launch [s].
    stuck_record_s : float
        Recording after the command start when the leg does not launch, or fizzles (launches
        before the spring's end) [s].
    t_end_s : float
        Simulation horizon [s].
    post_decel_min_rad_s2 : float
        Smallest post-launch deceleration of the unloaded arm [rad/s^2] (:class:`GentleStop`).
    post_launch : PostLaunch
        What the unloaded arm does after the launch (:mod:`sysid.synth.post_launch`; default
        :class:`GentleStop`, the bundled datasets'). It goes to ``truth.json`` as
        ``camera.post_launch`` (a sentence) and, unless it is the default, ``camera.post_launch_model``.
    """

    kappa: float = 5.0
    lam: float = 3.0
    variation: dict = field(default_factory=lambda: {
        "friction.coulomb": 0.015, "friction.static": 0.01, "friction.stribeck_velocity": 0.03,
        "actuator.damping": 0.015, "actuator.mass": 0.01, "extensor.f_pl": 0.005, "extensor.k": 0.003,
    })
    fps: float = 6000.0
    trigger_offset_s: tuple[float, float] = (0.005, 0.025)
    rotation_rad: tuple[float, float] = (-0.6, 0.6)
    pivot_mm: tuple[float, float, float, float] = (90.0, 130.0, 60.0, 90.0)
    pivot_jitter_mm: float = 0.03
    r_base_mm: float = 35.0
    r_arm_mm: float = 45.0
    noise_mm: float = 0.05
    dropouts_per_s: tuple[float, float, float] = (2.0, 2.0, 8.0)
    dropout_frames: tuple[int, int] = (1, 6)
    post_launch_s: float = 0.03
    stuck_record_s: float = 0.30
    t_end_s: float = 0.40
    post_decel_min_rad_s2: float = 5000.0
    post_launch: PostLaunch = GentleStop()

    def __post_init__(self):
        self.law()                                    # one-line InputError for kappa < 0 or lam <= 0
        if not isinstance(self.post_launch, tuple(POST_LAUNCH.values())):
            raise InputError(f"post_launch must be one of the behaviours of sysid.synth.post_launch "
                             f"({', '.join(POST_LAUNCH)}), got {self.post_launch!r}")

    def law(self) -> LowSpeedFriction:
        """The rig's friction law, :class:`~sysid.model.friction.LowSpeedFriction` ``(kappa, lam)``."""
        return LowSpeedFriction(self.kappa, self.lam)

    @property
    def version(self) -> str:
        """``v1`` or ``v2`` for the film of that bundled dataset, else ``kappa=K lam=L``."""
        film = (float(self.kappa), float(self.lam))
        if film == (5.0, 3.0):
            return "v1"
        if film == V2_FILM:
            return "v2"
        return f"kappa={self.kappa:g} lam={self.lam:g}"

