"""Pilots: scripted, simulated-human and classic synthetic pilots, people at the stick and
live gaze sources (liblsl is loaded only when an :class:`LSLGazeSource` is built), and the
flight loop every flight goes through (:func:`fly_lockstep`, :func:`fly`)."""

from guardian_policy.pilots.base import GAZE_TARGETS, GazeSample, Pilot, sanitize_gaze
from guardian_policy.pilots.classic import LaggyPilot, NoisyPilot, NoopPilot, SensorLimitedPilot
from guardian_policy.pilots.flight import (
    Flight,
    FlightStopped,
    Transition,
    episode_record,
    fly,
    fly_lockstep,
)
from guardian_policy.pilots.human_input import JoystickPilot, KeyboardPilot
from guardian_policy.pilots.live_gaze import LSLGazeSource, MouseGaze
from guardian_policy.pilots.network_pilot import NetworkPilot
from guardian_policy.pilots.registry import (
    PEER_PILOTS,
    make_expert,
    make_intent,
    make_pilot,
    pilot_names,
    register_pilot,
    reset_pilot,
    unregister_pilot,
)
from guardian_policy.pilots.simulated_human import HumanProfile, SimulatedHumanPilot, load_profiles

__all__ = [
    "GAZE_TARGETS",
    "Flight",
    "FlightStopped",
    "GazeSample",
    "HumanProfile",
    "JoystickPilot",
    "KeyboardPilot",
    "LSLGazeSource",
    "LaggyPilot",
    "MouseGaze",
    "NetworkPilot",
    "NoisyPilot",
    "NoopPilot",
    "PEER_PILOTS",
    "Pilot",
    "SensorLimitedPilot",
    "SimulatedHumanPilot",
    "Transition",
    "episode_record",
    "load_profiles",
    "fly",
    "fly_lockstep",
    "make_expert",
    "make_intent",
    "make_pilot",
    "pilot_names",
    "register_pilot",
    "reset_pilot",
    "sanitize_gaze",
    "unregister_pilot",
]
