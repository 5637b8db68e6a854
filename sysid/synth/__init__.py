"""Synthetic recordings: the virtual rig (every dataset it writes is labelled synthetic).

The public names of the rig's modules (:mod:`sysid.synth.rig`: the simulation,
:mod:`sysid.synth.settings`, :mod:`sysid.synth.profile_sets`, :mod:`sysid.synth.camera`,
:mod:`sysid.synth.writer`, :mod:`sysid.synth.post_launch`: what the arm does after launch); the
command line is ``python -m sysid.rig``.
"""

from sysid.synth.post_launch import Bounce, FreeSwing, GentleStop, HardStop, parse_post_launch
from sysid.synth.profile_sets import V1_PROFILES, V2_PROFILES, RigProfile, parse_profiles
from sysid.synth.rig import RIG_LAW, RigRun, RigTrial, compare_with_plain, run_rig
from sysid.synth.settings import V2_FILM, RigSettings
from sysid.synth.writer import trial_csv, write_dataset

__all__ = ["Bounce", "FreeSwing", "GentleStop", "HardStop", "RIG_LAW", "RigProfile", "RigRun", "RigSettings", "RigTrial",
           "V1_PROFILES", "V2_FILM", "V2_PROFILES", "compare_with_plain", "parse_post_launch", "parse_profiles", "run_rig",
           "trial_csv", "write_dataset"]
