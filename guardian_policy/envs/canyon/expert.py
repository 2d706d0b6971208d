"""A privileged scripted pilot for CanyonRun: the demonstrator for behaviour cloning.

It reads only the documented ``info`` keys of
:class:`~guardian_policy.envs.canyon.canyon_run.CanyonRunEnv` (never the ray image, never
the env's internals) and flies:

1. a path in the canyon frame ``(s, e, h)``: straight segments from the last waypoint
   (remembered; at the start, where the aircraft was) to the next one, through a passage
   point of the next obstacle when one is within 700 m (the free point, ``clearance``
   from its boxes, nearest the straight line; chosen once per obstacle so the plan does
   not dither), kept inside the walls, the floor and the rim with margins;
2. cascaded guidance on the path point ``lookahead_s`` seconds ahead, each loop slower
   than the one inside it: offset -> wanted lateral speed -> wanted course -> turn rate
   (plus the canyon's own curvature) -> lateral acceleration -> bank target; height ->
   wanted climb speed -> climb angle -> vertical acceleration -> load factor at the
   current bank. Path slopes are fed forward;
3. stick: roll = proportional on the bank error, damped by the roll rate (differenced
   from ``info["attitude"]``); pitch = the wanted load factor minus the one that holds
   the flight path, scaled by the F-16 law's +4 g / -2 g stick range. Near a wall or far
   off the path the lateral acceleration wins over height keeping; with a large bank
   error it rolls before it pulls.

The stick mapping assumes the F-16 law of :mod:`~guardian_policy.envs.canyon.aircraft`;
the C172's attitude autopilot reads the same stick differently and the expert is not
tuned for it.

Tuning/evaluation split: gains were tuned on seeds 10_000 and above only; the reported
figures (see :mod:`guardian_policy.envs.canyon.evaluate_expert`) use seeds 0..99, which
the tuning never saw.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from guardian_policy.envs.canyon.aircraft import NZ_PULL, NZ_PUSH, G

_LEVELS = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
_SPACING = 50.0  # m between info["centerline_ahead"] points


class CanyonExpert:
    """Look-ahead pursuit of the next waypoint and the centerline, with obstacle passages.

    Args:
        lookahead_s: lateral pursuit look-ahead time (s); the look-ahead distance is
            ``max(min_lookahead, airspeed * lookahead_s)``.
        lookahead_v_s: the same for the height profile (s).
        min_lookahead: shortest look-ahead distance (m).
        clearance: distance kept from obstacle boxes (m), measured from the flight path.
        wall_margin: distance kept from the walls (m).
        floor_margin, rim_margin: heights kept above the floor and below the rim (m).
        max_bank_deg: bank-angle limit (degrees).
        k_roll: roll stick per radian of bank error.
        k_offset, max_side_speed: lateral speed wanted per metre of offset from the path
            (1/s) and its limit (m/s).
        k_course: turn rate wanted per radian of course error (1/s).
        k_offset_v, max_climb_speed: the same for height (1/s, m/s).
        k_climb: vertical acceleration per (m/s x rad) of climb-angle error (1/s).
        lateral_priority_m: lateral error (m) beyond which the lateral acceleration wins
            over height keeping when both need the pitch channel.
        k_roll_rate: stick per rad/s of roll rate (damping).
        lead_s: the path reaches an obstacle's passage ``10 m + lead_s * airspeed`` before
            the obstacle (s).
        roll_first_deg: above this bank error (degrees) the expert rolls before it pulls.
        rate_hz: the env's control rate (Hz), to difference the roll angle.

    Example:
        >>> import gymnasium as gym, guardian_policy.envs  # doctest: +SKIP
        >>> env = gym.make("guardian_policy/CanyonRun-v0")  # doctest: +SKIP
        >>> obs, info = env.reset(seed=10_000)  # doctest: +SKIP
        >>> expert = CanyonExpert(); expert.reset()  # doctest: +SKIP
        >>> obs, r, term, trunc, info = env.step(expert.act(obs, info))  # doctest: +SKIP
    """

    def __init__(self, lookahead_s: float = 0.5, lookahead_v_s: float = 0.5,
                 min_lookahead: float = 60.0, k_offset: float = 0.35,
                 max_side_speed: float = 14.0, k_course: float = 0.8,
                 k_offset_v: float = 0.5, max_climb_speed: float = 10.0, k_climb: float = 1.2,
                 clearance: float = 13.0, wall_margin: float = 22.0,
                 floor_margin: float = 30.0, rim_margin: float = 25.0,
                 max_bank_deg: float = 60.0, k_roll: float = 4.0, k_roll_rate: float = 0.3,
                 lateral_priority_m: float = 8.0, roll_first_deg: float = 25.0, lead_s: float = 0.25, rate_hz: float = 20.0) -> None:
        for name, v in (("lookahead_s", lookahead_s), ("lookahead_v_s", lookahead_v_s),
                        ("min_lookahead", min_lookahead),
                        ("max_bank_deg", max_bank_deg), ("k_roll", k_roll),
                        ("k_offset", k_offset), ("k_course", k_course),
                        ("k_offset_v", k_offset_v), ("k_climb", k_climb)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number. Got {v}.")
        self.lookahead_s, self.lookahead_v_s = lookahead_s, lookahead_v_s
        self.min_lookahead = min_lookahead
        self.clearance, self.wall_margin = clearance, wall_margin
        self.floor_margin, self.rim_margin = floor_margin, rim_margin
        self.max_bank = math.radians(max_bank_deg)
        self.k_roll, self.k_roll_rate = k_roll, k_roll_rate
        self.k_offset, self.max_side_speed, self.k_course = k_offset, max_side_speed, k_course
        self.k_offset_v, self.max_climb_speed = k_offset_v, max_climb_speed
        self.k_climb = k_climb
        self.rate_hz = rate_hz
        self.roll_first = math.radians(roll_first_deg)
        self.lead_s = lead_s
        self.lateral_priority_m = lateral_priority_m
        self.reset()

    def reset(self) -> None:
        """Forget the obstacle passage chosen in the previous episode."""
        self._passage_key: tuple | None = None
        self._passage: tuple[float, float] = (0.0, 0.0)
        self._last_roll: float | None = None
        self._prev_wp: tuple[float, float, float] | None = None
        self._target: tuple[float, float, float] | None = None

    # ------------------------------------------------------------------ geometry helpers
    @staticmethod
    def _canyon_axes(info: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Along-track offsets ``(K+1,)``, centerline xy ``(K+1, 2)``, floor z ``(K+1,)``.

        Index 0 is the aircraft's own station, rebuilt from its canyon-frame offset.
        """
        s, e, h = info["canyon_frame"]
        psi = info["canyon_heading"]
        pos = info["position"]
        nrm = np.array([math.cos(psi), -math.sin(psi)])
        c0 = pos[:2] - e * nrm
        ahead = info["centerline_ahead"]
        ds = _SPACING * np.arange(len(ahead) + 1)
        xy = np.concatenate([c0[None], ahead[:, :2]])
        fz = np.concatenate([[pos[2] - h], ahead[:, 2]])
        return ds, xy, fz

    @staticmethod
    def _half_width(info: dict[str, Any], ds: float, h: float) -> float:
        prof = info["half_width_ahead"]  # (K, 5), first row 50 m ahead
        depth = info["depth_ahead"]
        k = min(max(ds / _SPACING - 1.0, 0.0), len(prof) - 1.0)
        i = min(int(k), len(prof) - 2)
        t = k - i
        row = prof[i] + t * (prof[i + 1] - prof[i])
        d = depth[i] + t * (depth[i + 1] - depth[i])
        return float(np.interp(h / d, _LEVELS, row))

    def _choose_passage(self, info: dict[str, Any], boxes: np.ndarray, e_ref: float,
                        h_ref: float) -> tuple[float, float]:
        s = info["canyon_frame"][0]
        s_mid = 0.5 * (boxes[:, 0].min() + boxes[:, 1].max())
        ds = s_mid - s
        depth = float(np.interp(ds, _SPACING * np.arange(1, 11), info["depth_ahead"]))
        h = np.arange(self.floor_margin + 5.0, depth - self.rim_margin - 5.0, 3.0)
        hw = np.array([self._half_width(info, ds, hh) for hh in h]) - self.wall_margin
        e = np.arange(-float(hw.max()), float(hw.max()) + 1e-6, 3.0)
        E, H = np.meshgrid(e, h)  # (nh, ne)
        ok = np.abs(E) <= hw[:, None]
        c = self.clearance
        for b in boxes:
            ok &= ~((E > b[2] - c) & (E < b[3] + c) & (H > b[4] - c) & (H < b[5] + c))
        if not ok.any():
            return e_ref, h_ref
        cost = np.where(ok, (E - e_ref) ** 2 + (H - h_ref) ** 2, np.inf)
        j = np.unravel_index(np.argmin(cost), cost.shape)
        return float(E[j]), float(H[j])

    # ------------------------------------------------------------------ the controller
    def act(self, obs: dict[str, np.ndarray] | None, info: dict[str, Any]) -> np.ndarray:
        """Stick ``(roll, pitch)`` float32 ``(2,)`` in [-1, 1] from the privileged ``info``.

        ``obs`` is accepted for the common ``act(obs, info)`` signature and not used.
        """
        s, e, h = (float(x) for x in info["canyon_frame"])
        roll = float(info["attitude"][0])
        vel = info["velocity"]
        v = max(float(info["airspeed"]), 1.0)
        depth_here = float(info["canyon_depth"])
        look = max(self.min_lookahead, v * self.lookahead_s)

        # Knots of the canyon-frame path (s, e, h), starting at the aircraft.
        wp = info["next_waypoint_canyon"]
        # Keys hidden by a sensor-limited wrapper read NaN: treat them as unknown.
        if info["has_next_waypoint"] and np.isfinite(wp).all():
            target = (float(wp[0]), float(wp[1]), float(wp[2]))
        else:
            target = (s + 400.0, 0.0, 0.55 * depth_here)
        # The path runs from the last waypoint (remembered; at the start: where the
        # aircraft was) to the next one, so tracking errors do not re-anchor it.
        if self._prev_wp is None:
            self._prev_wp = (s, e, h)
        if self._target is not None and target[0] != self._target[0] and \
                self._target[0] < target[0]:
            self._prev_wp = self._target
        self._target = target
        knots = [self._prev_wp, target, (target[0] + 1000.0, target[1], target[2])]
        boxes = info["obstacle_boxes"][: info["obstacle_num_boxes"]]
        if (info["obstacle_kind"] != 0 and info["obstacle_distance"] < 700.0
                and len(boxes) and np.isfinite(boxes).all()):
            s0, s1 = float(boxes[:, 0].min()), float(boxes[:, 1].max())
            key = (s0, s1)
            if key != self._passage_key:
                # Reference: where the straight line to the waypoint crosses the obstacle.
                sm = 0.5 * (s0 + s1)
                if target[0] > sm:
                    u = (sm - s) / max(target[0] - s, 1.0)
                    e_ref, h_ref = e + u * (target[1] - e), h + u * (target[2] - h)
                else:
                    e_ref, h_ref = target[1], target[2]
                self._passage = self._choose_passage(info, boxes, e_ref, h_ref)
                self._passage_key = key
            pe, ph = self._passage
            lead = 10.0 + self.lead_s * v
            knots = [k for k in knots if not (s0 - lead <= k[0] <= s1 + 15.0)]
            knots += [(s0 - lead, pe, ph), (s1 + 15.0, pe, ph)]
        knots.sort(key=lambda k: k[0])
        ks = np.array([k[0] for k in knots])
        look_v = max(self.min_lookahead, v * self.lookahead_v_s)
        ke, kh = [k[1] for k in knots], [k[2] for k in knots]
        e_aim = float(np.interp(s + look, ks, ke))
        h_aim = float(np.interp(s + look_v, ks, kh))
        # Path slopes (de/ds, dh/ds) there: velocity feed-forward, so a ramp is tracked
        # without the lag of a PD loop.
        e_slope = float(np.interp(s + look + 10.0, ks, ke) - np.interp(s + look - 10.0, ks, ke)) / 20
        h_slope = float(np.interp(s + look_v + 10.0, ks, kh)
                        - np.interp(s + look_v - 10.0, ks, kh)) / 20

        # Keep the targets inside the canyon.
        ds_axis, xy, _ = self._canyon_axes(info)
        d_aim, d_v = min(look, ds_axis[-1]), min(look_v, ds_axis[-1])
        depth_v = float(np.interp(d_v, ds_axis[1:], info["depth_ahead"]))
        h_aim = min(max(h_aim, self.floor_margin + 5.0), depth_v - self.rim_margin - 5.0)
        hw_aim = self._half_width(info, d_aim, h_aim) - self.wall_margin
        e_aim = min(max(e_aim, -hw_aim), hw_aim)

        # Canyon-frame PD guidance: lateral and vertical accelerations that bring (e, h)
        # to the targets, plus the centripetal acceleration of the canyon's own curve.
        vel = info["velocity"]
        psi_c = float(info["canyon_heading"])
        course = math.atan2(vel[0], vel[1])
        vg = math.hypot(vel[0], vel[1])
        chi = (course - psi_c + math.pi) % (2 * math.pi) - math.pi
        h_dot = float(vel[2])
        head = [math.atan2(*(xy[k + 1] - xy[k])) for k in (0, 1)]
        kappa = ((head[1] - head[0] + math.pi) % (2 * math.pi) - math.pi) / _SPACING
        # Cascades, each loop slower than the one inside it so nothing overshoots:
        # offset -> wanted lateral / vertical speed -> wanted course / climb angle ->
        # wanted turn rate / vertical acceleration; the path slopes are fed forward.
        e_dot_t = (min(max(self.k_offset * (e_aim - e), -self.max_side_speed),
                       self.max_side_speed) + e_slope * vg)
        chi_t = math.asin(max(-0.6, min(0.6, e_dot_t / max(vg, 1.0))))
        a_lat = vg * (self.k_course * (chi_t - chi) + vg * kappa)
        h_dot_t = (min(max(self.k_offset_v * (h_aim - h), -self.max_climb_speed),
                       self.max_climb_speed) + h_slope * vg)
        gamma_t = math.asin(max(-0.4, min(0.4, h_dot_t / v)))
        gamma_now = math.asin(max(-1.0, min(1.0, h_dot / v)))
        a_v = self.k_climb * v * (gamma_t - gamma_now)
        if h < self.floor_margin:
            a_v = max(a_v, 0.5 * G)
        if h > depth_here - self.rim_margin:
            a_v = min(a_v, -0.3 * G)
        a_v = min(max(a_v, -0.9 * G), 2.0 * G)
        a_up = G + a_v
        # Bank of a level turn with a_lat; the pitch channel then adds a_v.
        bank = math.atan2(a_lat, G)
        bank = max(-self.max_bank, min(self.max_bank, bank))

        # Roll: proportional on bank error, damped by the roll rate (from successive
        # attitudes; info has no body rates). Pitch: the load factor that gives a_up at
        # the current bank, as an increment over the flight-path-holding one.
        p = 0.0 if self._last_roll is None else (roll - self._last_roll) * self.rate_hz
        self._last_roll = roll
        roll_cmd = self.k_roll * (bank - roll) - self.k_roll_rate * p
        gamma = math.asin(max(-1.0, min(1.0, vel[2] / v)))
        cos_r = max(math.cos(roll), 0.3)
        n_want = a_up / (G * cos_r)
        near_wall = abs(e) > float(info["half_width"]) - 2.0 * self.wall_margin
        if abs(roll) > math.radians(15.0) and (near_wall or abs(e_aim - e) > self.lateral_priority_m):
            # Near a wall or far off the path: never pull less than what the wanted
            # lateral acceleration needs at the current bank, even if that costs height.
            a_lat_ok = min(abs(a_lat), G * math.tan(self.max_bank))
            if a_lat * roll > 0:
                n_want = max(n_want, 0.8 * a_lat_ok / (G * abs(math.sin(roll))))
        n_hold = math.cos(gamma) / cos_r
        dn = n_want - n_hold
        if abs(bank - roll) > self.roll_first:
            # Pulling while banked the wrong way turns the wrong way: roll first.
            dn = min(dn, 0.3)
        pitch_cmd = dn / (NZ_PULL if dn > 0 else NZ_PUSH)
        return np.clip(np.array([roll_cmd, pitch_cmd], dtype=np.float32), -1.0, 1.0)
