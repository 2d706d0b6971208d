"""JSBSim aircraft behind a stick-like control law and an auto-throttle.

Two models that ship with the ``jsbsim`` package:

- ``"f16"`` (default, 110 m/s): the F-16 model. Roll stick commands roll rate (full stick
  60 deg/s; measured, the model reaches a peak of about 36 deg/s at this speed, and much
  less while pulling, at high alpha), pitch stick commands load
  factor on top of the one that holds the flight path (``cos(gamma) / cos(roll)``): full
  pull +4 g, full push -2 g. Hands off holds the bank angle and, nearly, the flight path;
  pulling in a bank tightens the turn. The stick goes through the model's FCS
  (actuators, surface mixing, differential tail, flaperons, yaw damper) with its roll
  and pitch loops switched off (``fcs/fbw-override``): the model's pitch loop integrates
  every pitch rate away, so it fights each turn and pull-up, and its accelerometer
  outputs jump by +-1.5 g whenever the flaperons move. Our rate loops replace them: a
  roll-rate loop on the ailerons, a pitch-rate loop whose reference is the steady-turn
  pitch rate of the commanded load factor plus a correction from the load factor
  measured kinematically (velocity change), and a yaw-damper reference offset so that
  the damper stops holding opposite rudder in coordinated turns.
- ``"c172x"``: a Cessna 172 behind a simple attitude autopilot. Roll stick commands a bank
  rate (full stick 45 deg/s, bank held within +-60 deg), pitch stick a flight-path-angle
  rate (full stick 8 deg/s); hands off holds bank and flight path.

Both hold ``cruise_speed`` with a PI auto-throttle. JSBSim runs at its own rate (120 Hz)
between control steps; the outer loops above run at least at 20 Hz.

Nothing is written to disk (``disable_output``) and JSBSim's console banner and messages
are silenced.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import jsbsim
import numpy as np

from guardian_policy.envs.canyon.frames import body_to_world

FT = 0.3048  # m per ft
G = 9.80665  # m/s^2
#: world z = 0 sits this high above JSBSim's sea level (m); terrain there is at 0.
ALTITUDE_OFFSET = 300.0
NZ_PULL, NZ_PUSH = 4.0, 2.0  # F-16: extra g at full pull / push of the pitch stick
ELEVATOR_LIMIT = 0.8  # F-16: |elevator-cmd-norm| kept below this
P_MAX = math.radians(60.0)  # F-16: roll rate at full roll stick (rad/s)
_R_MERIDIAN = 6_335_439.327  # WGS84 meridional radius of curvature at the equator (m)
_R_PRIME = 6_378_137.0  # WGS84 prime-vertical radius at the equator (m)


@dataclass(frozen=True)
class AircraftSpec:
    """Per-model constants. Speeds in m/s (true airspeed), radius in m."""

    model: str
    cruise_speed: float
    stall_speed: float
    max_speed: float
    radius: float
    alpha_trim_deg: float
    throttle_trim: float
    elevator_trim: float
    retractable_gear: bool


AIRCRAFT: dict[str, AircraftSpec] = {
    "f16": AircraftSpec("f16", 110.0, 65.0, 280.0, 5.0, 4.5, 0.24, 0.03, True),
    "c172x": AircraftSpec("c172x", 50.0, 27.0, 80.0, 6.0, 2.0, 0.7, 0.0, False),
}


def _quiet_fdm() -> jsbsim.FGFDMExec:
    """An FGFDMExec whose construction banner does not reach the console."""
    fd = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        fdm = jsbsim.FGFDMExec(jsbsim.get_default_root_dir(), None)
        fdm.set_debug_level(0)
    finally:
        os.dup2(fd, 1)
        os.close(fd)
        os.close(devnull)
    return fdm


class Aircraft:
    """One JSBSim aircraft flown by (roll, pitch) stick inputs in [-1, 1].

    Args:
        model: ``"f16"`` or ``"c172x"``.
        control_rate: control steps per second (Hz).
        cruise_speed: auto-throttle target (m/s true airspeed); default per model.

    After :meth:`reset` and every :meth:`step`, the attributes ``position`` ``(3,)`` (m,
    world ENU), ``velocity`` ``(3,)`` (m/s), ``roll``, ``pitch``, ``heading`` (rad,
    heading clockwise from north), ``rotation`` ``(3, 3)`` (body to world), ``airspeed``
    (m/s), ``p``, ``q`` (body roll and pitch rates, rad/s), ``n_kin`` (load factor from
    the velocity change) and ``time`` (s) describe the aircraft.
    """

    def __init__(self, model: str = "f16", control_rate: float = 20.0,
                 cruise_speed: float | None = None) -> None:
        if model not in AIRCRAFT:
            raise ValueError(f"aircraft must be one of {tuple(AIRCRAFT)}. Got {model!r}.")
        self.spec = AIRCRAFT[model]
        self.cruise_speed = float(cruise_speed or self.spec.cruise_speed)
        self._model = model
        self._control_rate = float(control_rate)
        self._build()
        self.position = np.zeros(3)
        self.velocity = np.zeros(3)
        self._reset_laws()

    def _build(self) -> None:
        # A fresh FGFDMExec per episode: reset_to_initial_conditions() keeps some FCS
        # states (flap schedules) and round-off from the previous episode, which breaks
        # bit-identical replays; loading the model costs a few milliseconds.
        self.fdm = fdm = _quiet_fdm()
        if not fdm.load_model(self._model):
            raise RuntimeError(f"JSBSim could not load the {self._model!r} model.")
        fdm.disable_output()
        dt_fdm = fdm.get_delta_t()
        self.n_sub = max(1, round(1.0 / (self._control_rate * dt_fdm)))
        self.dt = self.n_sub * dt_fdm  # one control step (s)
        # Outer loops run every few FDM steps so that they stay >= 20 Hz at any control rate.
        n_chunks = math.ceil(self.dt * 20.0 - 1e-9)
        base, extra = divmod(self.n_sub, n_chunks)
        self._chunks = [base + (1 if k < extra else 0) for k in range(n_chunks)]
        pm = fdm.get_property_manager()
        node = lambda path: pm.get_node(path, False)  # noqa: E731
        # Reading through property nodes skips the string lookup of fdm[...] in the hot loop.
        self._r = [node(p) for p in (
            "position/lat-geod-rad", "position/long-gc-rad", "position/h-sl-meters",
            "velocities/v-north-fps", "velocities/v-east-fps", "velocities/v-down-fps",
            "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad",
            "velocities/vt-fps", "velocities/p-rad_sec", "velocities/q-rad_sec",
            "accelerations/Nz", "simulation/sim-time-sec")]
        self._aileron = node("fcs/aileron-cmd-norm")
        self._elevator = node("fcs/elevator-cmd-norm")
        self._throttle = node("fcs/throttle-cmd-norm")
        self._rudder = node("fcs/rudder-cmd-norm")
        self._yaw_trim = node("fcs/yaw-trim-cmd-norm")
        if self._model == "f16":
            # The F-16 FCS's pitch channel integrates any pitch rate away (so it fights
            # every turn and pull-up) and its roll channel saturates: fly the surfaces
            # through the FCS's actuators and mixers with our own rate loops instead.
            fdm["fcs/fbw-override"] = 1.0

    # F-16 loop gains: elevator per rad/s and per rad of pitch-rate error, pitch rate
    # per g of load-factor error, aileron per rad/s of roll-rate error
    k_q, k_i, k_nq, k_p = 8.0, 8.0, 0.5, 1.0

    def _reset_laws(self) -> None:
        self._v_prev, self._t_prev, self.n_kin = np.zeros(3), math.inf, 1.0
        self._i_nz = self.spec.elevator_trim
        self._i_thr = self.spec.throttle_trim
        self._bank_ref = 0.0
        self._gamma_ref = 0.0

    # ------------------------------------------------------------------ state
    def _read(self) -> None:
        lat, lon, hsl, vn, ve, vd, phi, theta, psi, vt, p, q, nz, t = (
            n.get_double_value() for n in self._r)
        self.position = np.array([lon * _R_PRIME, lat * _R_MERIDIAN, hsl - ALTITUDE_OFFSET])
        self.velocity = np.array([ve * FT, vn * FT, -vd * FT])
        self.roll, self.pitch, self.heading = phi, theta, psi
        self.airspeed = vt * FT
        self.p, self.q, self.nz, self.time = p, q, nz, t
        self.gamma = math.asin(max(-1.0, min(1.0, -vd / vt))) if vt > 1e-6 else 0.0
        # Load factor from the change of the world velocity over the last chunk: the
        # model's accelerometers (Nz, n-pilot-z) jump by +-1.5 g whenever the flaperons
        # move for roll, this one only sees what the aircraft really does.
        self.rotation = body_to_world(phi, theta, psi)
        if t > self._t_prev:
            acc = (self.velocity - self._v_prev) / (t - self._t_prev)
            acc[2] += G
            self.n_kin = float(-(acc @ self.rotation[:, 2])) / G
        self._v_prev, self._t_prev = self.velocity, t

    # ------------------------------------------------------------------ reset / step
    def reset(self, position: np.ndarray, heading: float, settle_s: float = 1.0) -> None:
        """Place the aircraft in level flight at ``cruise_speed`` and fly ``settle_s`` s
        hands-off so the control loops start trimmed.

        Args:
            position: ``(3,)`` world position (m) at the start of the settling flight.
            heading: rad, clockwise from north.
        """
        self._build()
        fdm = self.fdm
        fdm["ic/lat-geod-rad"] = float(position[1]) / _R_MERIDIAN
        fdm["ic/long-gc-rad"] = float(position[0]) / _R_PRIME
        fdm["ic/h-sl-ft"] = (float(position[2]) + ALTITUDE_OFFSET) / FT
        fdm["ic/terrain-elevation-ft"] = 0.0
        fdm["ic/psi-true-rad"] = float(heading)
        fdm["ic/vt-fps"] = self.cruise_speed / FT
        fdm["ic/alpha-deg"] = self.spec.alpha_trim_deg
        fdm["ic/beta-deg"] = 0.0
        fdm["ic/gamma-deg"] = 0.0
        fdm["ic/phi-deg"] = 0.0
        fdm["ic/p-rad_sec"] = fdm["ic/q-rad_sec"] = fdm["ic/r-rad_sec"] = 0.0
        # Zero the pilot inputs before the FCS is re-initialised from them.
        self._aileron.set_double_value(0.0)
        self._elevator.set_double_value(0.0)
        self._throttle.set_double_value(self.spec.throttle_trim)
        fdm["fcs/mixture-cmd-norm"] = 1.0
        if self.spec.retractable_gear:
            # Gear down would also drop the F-16's flaperons (its flap schedule follows it).
            fdm["gear/gear-cmd-norm"] = 0.0
            fdm["gear/gear-pos-norm"] = 0.0
        fdm.run_ic()
        fdm["propulsion/set-running"] = -1
        self._reset_laws()
        self._read()
        for _ in range(round(settle_s / self.dt)):
            self.step(0.0, 0.0)

    def step(self, roll: float, pitch: float) -> None:
        """Fly one control step with stick ``(roll, pitch)`` in [-1, 1] (right, nose up)."""
        dt_fdm = self.dt / self.n_sub
        law = self._law_f16 if self.spec.model == "f16" else self._law_c172
        run = self.fdm.run
        for n in self._chunks:
            law(roll, pitch, n * dt_fdm)
            for _ in range(n):
                run()
            self._read()

    # ------------------------------------------------------------------ control laws
    def _autothrottle(self, dt: float) -> None:
        err = self.cruise_speed - self.airspeed
        self._i_thr = min(max(self._i_thr + 0.02 * err * dt, 0.0), 1.0)
        self._throttle.set_double_value(min(max(self._i_thr + 0.05 * err, 0.0), 1.0))

    def _law_f16(self, roll: float, pitch: float, dt: float) -> None:
        # Pitch stick commands load factor on top of the one that holds the flight path
        # (gravity and bank compensated, capped so a knife-edge does not ask for infinite
        # g): pulling in a bank tightens the turn, hands off holds the flight path.
        n_hold = math.cos(self.gamma) / max(math.cos(self.roll), 0.3)
        nz_cmd = n_hold + pitch * (NZ_PULL if pitch > 0 else NZ_PUSH)
        nz_cmd = min(max(nz_cmd, -2.0), 8.0)
        # Fly the body pitch rate of a steady turn at nz_cmd. The model's accelerometer
        # outputs (accelerations/Nz, n-pilot-z) jump by +-1.5 g when the flaperons
        # deflect for roll, so a load-factor loop would pitch the nose down at every roll;
        # the pitch rate is a clean signal.
        q_ref = G / max(self.airspeed, 1.0) * (nz_cmd - math.cos(self.gamma) * math.cos(self.roll))
        # The steady-turn pitch rate alone changes the load factor only as fast as alpha
        # follows (about a second); the kinematic load-factor error speeds that up.
        q_ref += self.k_nq * (nz_cmd - self.n_kin)
        err = q_ref - self.q
        self._i_nz = min(max(self._i_nz + self.k_i * err * dt, -1.0), 1.0)
        u = self._i_nz + self.k_q * err
        # Elevator and roll share the differential tail (clipped at 0.436 rad): past
        # half elevator the tail has no roll authority left.
        self._elevator.set_double_value(min(max(-u, -ELEVATOR_LIMIT), ELEVATOR_LIMIT))
        # Roll-rate loop (the FCS roll/pitch channels are bypassed, see _build).
        p_cmd = roll * P_MAX
        ail = p_cmd / P_MAX + self.k_p * (p_cmd - self.p)
        self._aileron.set_double_value(min(max(ail, -1.0), 1.0))
        # The model's yaw damper (gain 100 on r above 150 ft/s) treats the yaw rate of a
        # coordinated turn as an error and holds full opposite rudder: offset its
        # reference by that rate through rudder-cmd (error input) and cancel the
        # feed-through with yaw-trim-cmd, so it damps only deviations from the turn.
        vg_fps = self.airspeed / FT
        gain = float(np.interp(vg_fps, (80.0, 100.0, 150.0), (0.0, 15.0, 100.0)))
        r_turn = G * math.sin(self.roll) * math.cos(self.pitch) / max(self.airspeed, 1.0)
        self._rudder.set_double_value(-gain * r_turn)
        self._yaw_trim.set_double_value(gain * r_turn)
        self._autothrottle(dt)

    def _law_c172(self, roll: float, pitch: float, dt: float) -> None:
        lim = math.radians(60.0)
        self._bank_ref = min(max(self._bank_ref + roll * math.radians(45.0) * dt, -lim), lim)
        self._gamma_ref = min(max(self._gamma_ref + pitch * math.radians(8.0) * dt,
                                  -math.radians(15.0)), math.radians(15.0))
        ail = 2.0 * (self._bank_ref - self.roll) - 0.3 * self.p
        self._aileron.set_double_value(min(max(ail, -1.0), 1.0))
        err = self._gamma_ref - self.gamma
        self._i_nz = min(max(self._i_nz + 1.5 * err * dt, -1.0), 1.0)
        elev = -(self._i_nz + 3.0 * err) + 0.5 * self.q
        self._elevator.set_double_value(min(max(elev, -1.0), 1.0))
        self._autothrottle(dt)
