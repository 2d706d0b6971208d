"""The quadrotor of ForestTarget: RotorPy's ``Multirotor`` under a velocity flight controller.

RotorPy integrates the rigid body, rotor dynamics and aerodynamics (its ``Multirotor``
with the ``cmd_ctatt`` control abstraction: collective thrust and attitude in, RotorPy's
attitude PD and motor model inside). On top of it runs what a real drone's flight
controller does in velocity mode (as the paper's DJI M300 did for its pilot):

- the command is a velocity in the *heading frame* (forward, right, up; level, turned
  by the current yaw) and a yaw rate;
- a PI loop on the world velocity error gives the wanted acceleration
  ``a = k_p (v_cmd - v) + k_i * integral(v_cmd - v)`` (integral clamped to
  ``I_MAX``), its horizontal part limited to a tilt of ``max_tilt``;
- thrust and attitude follow as in RotorPy's SE(3) controller: ``F = m (a + g e_z)``,
  thrust ``F . b3``, body z axis along ``F``, body x axis towards the yaw setpoint, which
  integrates the commanded yaw rate (kept within ``YAW_LEAD`` of the actual yaw).

The loop runs at every RotorPy step (``sim_rate``, 50 Hz by default): the env's control
step holds the command for ``n_sub`` of them.

Frames: RotorPy's world (east-north-up, yaw counter-clockwise from +x) and body FLU
(x forward, y left, z up).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from guardian_policy.utils.angles import wrap_angle

G = 9.81
I_MAX = 3.0  # m/s^2, clamp of the velocity integral
YAW_LEAD = 0.5  # rad, the yaw setpoint stays this close to the actual yaw
#: vehicles: RotorPy parameter module, collision radius and half-height (m), overrides
VEHICLES: dict[str, tuple[str, float, float, dict[str, float]]] = {
    # AscTec Hummingbird (0.5 kg, 0.17 m arms). Motor time constant 0.02 s instead of
    # RotorPy's 0.005 s: a larger drone's slower motors, and a non-stiff ODE that RK45
    # crosses in one step per 20 ms (about 2x faster; tracking is unchanged).
    "hummingbird": ("rotorpy.vehicles.hummingbird_params", 0.3, 0.1, {"tau_m": 0.02}),
    "crazyflie": ("rotorpy.vehicles.crazyflie_params", 0.1, 0.04, {}),
}


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """Rotation matrix ``(3, 3)`` of a unit quaternion ``[x, y, z, w]`` (RotorPy's order)."""
    x, y, z, w = (float(v) for v in q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def rot_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion ``[x, y, z, w]`` of a rotation matrix (Shepperd's method)."""
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s, (r[1, 0] - r[0, 1]) / s]
    q = np.array(q)
    return q / np.linalg.norm(q)


class Drone:
    """A RotorPy multirotor flown by velocity and yaw-rate commands.

    Args:
        vehicle: a key of :data:`VEHICLES`.
        sim_rate: RotorPy steps per second (Hz); the flight controller runs at this rate.
        k_p, k_i: velocity loop gains (1/s, 1/s^2).
        max_tilt_deg: tilt limit of the horizontal acceleration command (degrees).
    """

    def __init__(self, vehicle: str = "hummingbird", sim_rate: float = 50.0, k_p: float = 2.5,
                 k_i: float = 1.0, max_tilt_deg: float = 30.0) -> None:
        if vehicle not in VEHICLES:
            raise ValueError(f"vehicle must be one of {tuple(VEHICLES)}. Got {vehicle!r}.")
        # RotorPy's parameter modules are found by name on use
        import importlib

        # RotorPy loads only when a drone is built
        from rotorpy.vehicles.multirotor import Multirotor

        module, self.radius, self.half_height, overrides = VEHICLES[vehicle]
        self.params = {**importlib.import_module(module).quad_params, **overrides}
        self.vehicle_name = vehicle
        self.sub_dt = 1.0 / float(sim_rate)
        self.mass = float(self.params["mass"])
        self.k_p, self.k_i = float(k_p), float(k_i)
        self.a_h_max = G * math.tan(math.radians(max_tilt_deg))
        self.hover_speed = math.sqrt(self.mass * G / (self.params["num_rotors"]
                                                       * self.params["k_eta"]))
        self._multirotor_cls = Multirotor
        self.vehicle = None
        self.state: dict[str, np.ndarray] = {}

    def reset(self, position: np.ndarray, yaw: float) -> None:
        """Hover at ``position`` ``(3,)`` (m) facing ``yaw`` (rad), rotors at hover speed."""
        half = 0.5 * yaw
        self.state = {
            "x": np.asarray(position, dtype=np.float64).copy(),
            "v": np.zeros(3),
            "q": np.array([0.0, 0.0, math.sin(half), math.cos(half)]),
            "w": np.zeros(3),
            "wind": np.zeros(3),
            "rotor_speeds": np.full(int(self.params["num_rotors"]), self.hover_speed),
        }
        # A fresh vehicle per episode: nothing carries over between episodes.
        self.vehicle = self._multirotor_cls(
            self.params, initial_state={k: v.copy() for k, v in self.state.items()},
            control_abstraction="cmd_ctatt",
            integrator_kwargs={"method": "RK45", "first_step": self.sub_dt})
        self._integral = np.zeros(3)
        self._yaw_sp = float(yaw)
        self._update_attitude()

    def _update_attitude(self) -> None:
        r = quat_to_rot(self.state["q"])
        self.rotation = r  # body (FLU) -> world
        self.yaw = math.atan2(r[1, 0], r[0, 0])
        self.pitch = math.asin(max(-1.0, min(1.0, r[2, 0])))  # nose up positive
        self.roll = math.atan2(r[2, 1], r[2, 2])  # right wing down positive

    @property
    def position(self) -> np.ndarray:
        return self.state["x"]

    @property
    def velocity(self) -> np.ndarray:
        return self.state["v"]

    @property
    def body_rates(self) -> np.ndarray:
        """Body FLU angular velocity (rad/s)."""
        return self.state["w"]

    def substep(self, v_heading: np.ndarray, yaw_rate: float) -> None:
        """Advance one RotorPy step (``sub_dt``) under the flight controller.

        Args:
            v_heading: ``(3,)`` commanded velocity (forward, left, up) in the heading
                frame (m/s).
            yaw_rate: commanded yaw rate (rad/s, counter-clockwise positive).
        """
        s = self.state
        cy, sy = math.cos(self.yaw), math.sin(self.yaw)
        vf, vl, vu = float(v_heading[0]), float(v_heading[1]), float(v_heading[2])
        v_cmd = np.array([cy * vf - sy * vl, sy * vf + cy * vl, vu])
        err = v_cmd - s["v"]
        self._integral = np.clip(self._integral + self.k_i * err * self.sub_dt, -I_MAX, I_MAX)
        a = self.k_p * err + self._integral
        ah = math.hypot(a[0], a[1])
        if ah > self.a_h_max:
            a[:2] *= self.a_h_max / ah
        a[2] = min(max(a[2], -0.7 * G), 1.5 * G)
        f = self.mass * (a + np.array([0.0, 0.0, G]))
        b3 = self.rotation[:, 2]
        thrust = float(f @ b3)
        self._yaw_sp = self.yaw + max(-YAW_LEAD, min(YAW_LEAD, wrap_angle(
            self._yaw_sp + yaw_rate * self.sub_dt - self.yaw)))
        b3_des = f / np.linalg.norm(f)
        c1 = np.array([math.cos(self._yaw_sp), math.sin(self._yaw_sp), 0.0])
        b2_des = np.cross(b3_des, c1)
        b2_des /= np.linalg.norm(b2_des)
        r_des = np.stack([np.cross(b2_des, b3_des), b2_des, b3_des], axis=1)
        control: dict[str, Any] = {"cmd_thrust": thrust, "cmd_q": rot_to_quat(r_des)}
        self.state = self.vehicle.step(s, control, self.sub_dt)
        self._update_attitude()
