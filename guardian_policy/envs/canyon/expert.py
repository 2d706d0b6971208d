"""A privileged scripted pilot for CanyonRun: the demonstrator for behaviour cloning.

It reads only the documented ``info`` keys of
:class:`~guardian_policy.envs.canyon.canyon_run.CanyonRunEnv` (never the ray image, never
the env's internals) and flies:

1. a **plan** in the canyon frame ``(s, e, h)``: knots at the last waypoint (remembered;
   at the start, where the aircraft was), the next waypoint and, for the next obstacle
   (known as soon as the previous one is passed, i.e. several hundred metres ahead), a
   flat passage segment that starts ``passage_lead`` before the obstacle and ends as
   far behind it. The passage point is chosen on a grid of the obstacle's cross-section:
   at least ``clearance`` from its boxes, ``preferred_clearance`` where the passage
   allows, near the straight line between the waypoints, inside the walls, floor and rim
   margins; it is re-chosen (with hysteresis) once the waypoint behind the obstacle is
   known. The piecewise-linear knot line is smoothed with a Gaussian of
   ``smoothing_m`` (a path with bounded curvature the aircraft can fly at its roll and
   load-factor limits; the smoothed line cuts waypoint corners by a few metres, well
   inside the catch radius, and leaves the passage segments flat);
2. **guidance**: the lateral and vertical accelerations that follow the plan: the
   path's curvature (and the canyon's own, and the floor's) fed forward from
   ``preview_s`` (lateral; the lag of the bank) and ``preview_v_s`` (vertical; the lag
   of the load factor) ahead, plus PD feedback on the offset and its rate;
3. **control**: the bank angle that points the wanted specific force (lateral plus
   ``g`` plus vertical; a push-over counts as at least 0.8 g so it does not steepen
   the bank or cut the turn), flown by a bank loop with the bank target's rate fed
   forward; the load factor is the least-squares fit of the wanted force along the
   current lift direction (so it pulls only as far as the bank is right), weighting the
   axis of the next obstacle's passage ``priority_weight`` times more within
   ``priority_range`` (a pillar: lateral; a beam: vertical), as the F-16 law's stick
   increment over the flight-path-holding load factor (+4 g / -2 g stick range). With
   a bank error above ``roll_first_deg`` it rolls before it pulls (the model's
   differential tail has little roll authority left when pulling). Floor and rim
   margins override the vertical acceleration.

Measured on this F-16 model: full roll stick gives 25-35 deg/s (not the 60 deg/s the
law commands; less while pulling), so the lateral loop is the slow one; its gains and
preview reflect that.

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

from guardian_policy.envs.canyon.aircraft import NZ_PULL, NZ_PUSH, P_MAX, G
from guardian_policy.utils.angles import wrap_angle

_LEVELS = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
_SPACING = 50.0  # m between info["centerline_ahead"] points
_GRID_DS = 5.0  # m between samples of the planned path
_BEHIND, _AHEAD = 200.0, 700.0  # planned path extent around the aircraft (m)


class CanyonExpert:
    """Smoothed-path planner with feed-forward guidance and a bank / load-factor autopilot.

    Args:
        clearance: least distance kept from obstacle boxes (m), measured from the flight
            path (the aircraft's radius is 5 m).
        preferred_clearance: distance from obstacle boxes wanted where the passage allows
            it without a large detour (m).
        wall_margin: distance kept from the walls (m).
        floor_margin, rim_margin: heights kept above the floor and below the rim (m).
        smoothing_m: standard deviation of the Gaussian that smooths the knot line (m).
        passage_lead: the passage segment starts and ends this far before and behind the
            obstacle (m).
        preview_s, preview_v_s: how far ahead (s) the path's lateral and vertical
            curvature are fed forward.
        k_p, k_d: lateral PD gains (1/s^2, 1/s) on the offset from the path.
        k_p_v, k_d_v: the same for height.
        k_bank: bank-angle loop gain (1/s).
        max_bank_deg: bank-angle limit (degrees).
        max_g_up, max_g_down: vertical acceleration limits (g) asked of the guidance.
        roll_first_deg: above this bank error (degrees) the pull is limited to +0.2 g.
        priority_weight, priority_range: weight of the passage axis in the load-factor
            fit, and the distance to the obstacle (m) from which it applies.
        rate_hz: the env's control rate (Hz), to difference the roll angle.

    Example:
        >>> import gymnasium as gym, guardian_policy.envs  # doctest: +SKIP
        >>> env = gym.make("guardian_policy/CanyonRun-v0")  # doctest: +SKIP
        >>> obs, info = env.reset(seed=10_000)  # doctest: +SKIP
        >>> expert = CanyonExpert(); expert.reset(seed=10_000)  # doctest: +SKIP
        >>> obs, r, term, trunc, info = env.step(expert.act(obs, info))  # doctest: +SKIP
    """

    def __init__(self, clearance: float = 13.0, preferred_clearance: float = 22.0,
                 wall_margin: float = 22.0, floor_margin: float = 30.0,
                 rim_margin: float = 25.0, smoothing_m: float = 60.0,
                 passage_lead: float = 60.0, preview_s: float = 1.0, k_p: float = 0.2,
                 k_d: float = 0.9, k_p_v: float = 0.4, k_d_v: float = 1.0,
                 k_bank: float = 3.5, max_bank_deg: float = 70.0, max_g_up: float = 2.5,
                 max_g_down: float = 0.8, roll_first_deg: float = 25.0,
                 preview_v_s: float = 0.4,
                 priority_weight: float = 3.0, priority_range: float = 500.0,
                 rate_hz: float = 20.0) -> None:
        for name, v in (("clearance", clearance), ("smoothing_m", smoothing_m),
                        ("k_p", k_p), ("k_d", k_d), ("k_p_v", k_p_v), ("k_d_v", k_d_v),
                        ("k_bank", k_bank), ("max_bank_deg", max_bank_deg),
                        ("rate_hz", rate_hz)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number. Got {v}.")
        self.clearance = clearance
        self.preferred_clearance = max(preferred_clearance, clearance)
        self.wall_margin = wall_margin
        self.floor_margin, self.rim_margin = floor_margin, rim_margin
        self.passage_lead, self.preview_s = passage_lead, preview_s
        self.k_p, self.k_d, self.k_p_v, self.k_d_v = k_p, k_d, k_p_v, k_d_v
        self.k_bank = k_bank
        self.roll_first = math.radians(roll_first_deg)
        self.priority_weight, self.priority_range = priority_weight, priority_range
        self.preview_v_s = preview_v_s
        self.max_bank = math.radians(max_bank_deg)
        self.max_g_up, self.max_g_down = max_g_up, max_g_down
        self.rate_hz = rate_hz
        sig = smoothing_m / _GRID_DS
        half = int(math.ceil(3 * sig))
        k = np.exp(-0.5 * (np.arange(-half, half + 1) / sig) ** 2)
        self._kernel = k / k.sum()
        self._half = half
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Forget the previous episode (passage, remembered waypoint, roll history).

        Args:
            seed: accepted for the pilots' common interface and ignored (the expert is
                deterministic).
        """
        del seed
        self._passage_key: tuple | None = None
        self._passage: tuple[float, float] = (0.0, 0.0)
        self._last_roll: float | None = None
        self._last_bank_t: float | None = None
        self._prev_wp: tuple[float, float, float] | None = None
        self._target: tuple[float, float, float] | None = None

    # ------------------------------------------------------------------ geometry helpers
    @staticmethod
    def _half_widths(info: dict[str, Any], ds: np.ndarray | float, h: np.ndarray) -> np.ndarray:
        """Canyon half-width (m) ``ds`` m ahead at height ``h`` above the floor, for arrays.

        Linear in ``ds`` between the profiles of ``info["half_width_ahead"]`` (``(K, 5)``,
        first row 50 m ahead) and in ``h / depth`` between their levels, with np.interp's
        arithmetic (``slope * (x - x_j) + y_j``, ends held), vectorized: the planner asks
        for ten or more a step.
        """
        prof = info["half_width_ahead"]
        depth = info["depth_ahead"]
        n = len(prof)
        h = np.asarray(h, dtype=np.float64)
        # np.minimum/np.maximum: np.clip's result, without its Python-level dispatch
        k = np.minimum(np.maximum(np.asarray(ds, dtype=np.float64) / _SPACING - 1.0, 0.0), n - 1.0)
        k = np.broadcast_to(k, h.shape)
        i = np.minimum(k.astype(np.intp), n - 2)
        t = k - i
        rows = prof[i] + t[:, None] * (prof[i + 1] - prof[i])  # (m, levels)
        x = h / (depth[i] + t * (depth[i + 1] - depth[i]))
        j = np.minimum(np.maximum(np.searchsorted(_LEVELS, x, side="right") - 1, 0), len(_LEVELS) - 2)
        m = np.arange(len(x))
        y0, y1 = rows[m, j], rows[m, j + 1]
        inner = (y1 - y0) / (_LEVELS[j + 1] - _LEVELS[j]) * (x - _LEVELS[j]) + y0
        return np.where(x >= _LEVELS[-1], rows[:, -1], np.where(x <= _LEVELS[0], rows[:, 0], inner))

    def _choose_passage(self, info: dict[str, Any], boxes: np.ndarray, e_ref: float,
                        h_ref: float, prev: tuple[float, float] | None
                        ) -> tuple[float, float]:
        s = float(info["canyon_frame"][0])
        ds = 0.5 * (boxes[:, 0].min() + boxes[:, 1].max()) - s
        depth = float(np.interp(ds, _SPACING * np.arange(1, len(info["depth_ahead"]) + 1),
                                info["depth_ahead"]))
        h = np.arange(self.floor_margin + 5.0, depth - self.rim_margin - 5.0, 2.0)
        if h.size == 0:
            return e_ref, h_ref
        hw = self._half_widths(info, ds, h) - self.wall_margin
        e = np.arange(-float(hw.max()), float(hw.max()) + 1e-6, 2.0)
        E, H = np.meshgrid(e, h)  # (nh, ne)
        ok = np.abs(E) <= hw[:, None]
        dist = np.full(E.shape, np.inf)
        for b in boxes:
            dx = np.maximum(np.maximum(b[2] - E, E - b[3]), 0.0)
            dh = np.maximum(np.maximum(b[4] - H, H - b[5]), 0.0)
            dist = np.minimum(dist, np.hypot(dx, dh))
        ok &= dist >= self.clearance
        if prev is not None:
            # A re-chosen passage stays on the side of every box the first one was on:
            # switching sides late is a manoeuvre the aircraft may not have room for.
            pe, ph = prev
            for b in boxes:
                ok &= (((E < b[2]) & (pe < b[2])) | ((E > b[3]) & (pe > b[3]))
                       | ((H < b[4]) & (ph < b[4])) | ((H > b[5]) & (ph > b[5])))
        if not ok.any():
            return e_ref, h_ref
        short = np.maximum(self.preferred_clearance - dist, 0.0)
        cost = (E - e_ref) ** 2 + (H - h_ref) ** 2 + 3.0 * short ** 2
        if prev is not None:  # hysteresis: do not swap sides on a small change of plan
            cost += 0.5 * ((E - prev[0]) ** 2 + (H - prev[1]) ** 2)
        cost = np.where(ok, cost, np.inf)
        j = np.unravel_index(np.argmin(cost), cost.shape)
        return float(E[j]), float(H[j])

    def _smooth(self, y: np.ndarray) -> np.ndarray:
        """Gaussian smoothing with linear extrapolation at both ends."""
        n = self._half
        lo = y[0] + (y[0] - y[1]) * np.arange(n, 0, -1)
        hi = y[-1] + (y[-1] - y[-2]) * np.arange(1, n + 1)
        return np.convolve(np.concatenate([lo, y, hi]), self._kernel, mode="valid")

    # ------------------------------------------------------------------ planning
    def _knots(self, info: dict[str, Any], s: float, e: float, h: float
               ) -> list[tuple[float, float, float]]:
        depth_here = float(info["canyon_depth"])
        wp = info["next_waypoint_canyon"]
        # Keys hidden by a sensor-limited wrapper read NaN: treat them as unknown.
        known = bool(info["has_next_waypoint"]) and bool(np.isfinite(wp).all())
        target = ((float(wp[0]), float(wp[1]), float(wp[2])) if known
                  else (s + 400.0, 0.0, 0.55 * depth_here))
        if self._prev_wp is None:
            self._prev_wp = (s, e, h)
        if self._target is not None and self._target[0] < target[0]:
            self._prev_wp = self._target
        self._target = target
        knots = [self._prev_wp, target]
        if not known:
            knots = [(s, e, h), target]
        boxes = info["obstacle_boxes"][: info["obstacle_num_boxes"]]
        cur = None
        if (info["obstacle_kind"] != 0 and info["obstacle_distance"] < _AHEAD
                and len(boxes) and np.isfinite(boxes).all()):
            s0, s1 = float(boxes[:, 0].min()), float(boxes[:, 1].max())
            cur = (s0, s1)
            sm = 0.5 * (s0 + s1)
            # Reference: where the straight line between the waypoints around the
            # obstacle crosses it (the one behind it is known once the one before is
            # caught; until then the waypoint before stands in for it).
            if target[0] > sm:
                a = self._prev_wp
                u = (sm - a[0]) / max(target[0] - a[0], 1.0)
                e_ref, h_ref = a[1] + u * (target[1] - a[1]), a[2] + u * (target[2] - a[2])
            else:
                e_ref, h_ref = target[1], target[2]
            key = (s0, s1, target[0])
            if key != self._passage_key:
                prev = self._passage if (self._passage_key is not None
                                         and self._passage_key[:2] == (s0, s1)) else None
                self._passage = self._choose_passage(info, boxes, e_ref, h_ref, prev)
                self._passage_key = key
            pe, ph = self._passage
        if cur is not None:
            lead = self.passage_lead
            knots = [k for k in knots if not (s0 - lead <= k[0] <= s1 + lead)]
            knots += [(s0 - lead, pe, ph), (s1 + lead, pe, ph)]
        knots.sort(key=lambda k: k[0])
        return knots

    def plan(self, info: dict[str, Any]) -> dict[str, np.ndarray]:
        """The smoothed planned path around the aircraft (for inspection and plots).

        Returns ``ds`` (along-track offsets from the aircraft, m), ``e`` and ``h`` (canyon
        frame, m) and ``z`` (world height, m) on a 5 m grid. Updates the remembered
        waypoint and passage as :meth:`act` does.
        """
        s, e, h = (float(x) for x in info["canyon_frame"])
        knots = self._knots(info, s, e, h)
        ks = np.array([k[0] for k in knots])
        ds = np.arange(-_BEHIND, _AHEAD + 1e-6, _GRID_DS)
        sq = s + ds
        e_r = np.interp(sq, ks, [k[1] for k in knots])
        h_r = np.interp(sq, ks, [k[2] for k in knots])
        # Keep the knot line inside the canyon (before smoothing, so it stays smooth).
        ahead = _SPACING * np.arange(0, len(info["depth_ahead"]) + 1)
        depth = np.interp(ds, ahead, np.concatenate([[info["canyon_depth"]],
                                                      info["depth_ahead"]]))
        h_r = np.minimum(np.maximum(h_r, self.floor_margin + 5.0), depth - self.rim_margin - 5.0)
        hw_ahead = self._half_widths(info, ahead[1:], np.interp(ahead[1:], ds, h_r))
        hw = np.interp(ds, ahead, np.concatenate([[info["half_width"]], hw_ahead]))
        lim = np.maximum(hw - self.wall_margin, 0.0)
        e_r = np.minimum(np.maximum(e_r, -lim), lim)
        floor_z = np.concatenate([[info["position"][2] - h], info["centerline_ahead"][:, 2]])
        fz = np.interp(ds, ahead, floor_z)
        behind = ds < 0  # floor behind: extrapolated along the first segment's slope
        fz[behind] = floor_z[0] + (floor_z[1] - floor_z[0]) / _SPACING * ds[behind]
        e_s, h_s = self._smooth(e_r), self._smooth(h_r)
        return {"ds": ds, "e": e_s, "h": h_s, "z": self._smooth(fz + h_r)}

    # ------------------------------------------------------------------ the controller
    def act(self, obs: dict[str, np.ndarray] | None, info: dict[str, Any]) -> np.ndarray:
        """Stick ``(roll, pitch)`` float32 ``(2,)`` in [-1, 1] from the privileged ``info``.

        ``obs`` is accepted for the common ``act(obs, info)`` signature and not used.
        """
        s, e, h = (float(x) for x in info["canyon_frame"])
        roll = float(info["attitude"][0])
        vel = info["velocity"]
        v = max(float(info["airspeed"]), 1.0)
        z = float(info["position"][2])
        path = self.plan(info)

        psi_c = float(info["canyon_heading"])
        course = math.atan2(vel[0], vel[1])
        vg = math.hypot(vel[0], vel[1])
        chi = wrap_angle(course - psi_c)
        s_dot, e_dot, z_dot = vg * math.cos(chi), vg * math.sin(chi), float(vel[2])

        i0 = _BEHIND / _GRID_DS  # grid index of the aircraft
        ip = i0 + max(s_dot, 1.0) * self.preview_s / _GRID_DS
        ipv = i0 + max(s_dot, 1.0) * self.preview_v_s / _GRID_DS

        def at(y: np.ndarray, u: float, order: int) -> float:
            k = min(max(int(u), 1), len(y) - 3)
            t = u - k
            if order == 0:
                return float(y[k] + t * (y[k + 1] - y[k]))
            if order == 1:
                d0 = (y[k + 1] - y[k - 1]) / (2 * _GRID_DS)
                d1 = (y[k + 2] - y[k]) / (2 * _GRID_DS)
            else:
                d0 = (y[k + 1] - 2 * y[k] + y[k - 1]) / _GRID_DS ** 2
                d1 = (y[k + 2] - 2 * y[k + 1] + y[k]) / _GRID_DS ** 2
            return float(d0 + t * (d1 - d0))

        # Canyon curvature at the preview point, from the centerline samples ahead.
        xy = np.concatenate([(info["position"][:2] - e * np.array([math.cos(psi_c),
                                                                   -math.sin(psi_c)]))[None],
                             info["centerline_ahead"][:, :2]])
        seg = np.diff(xy, axis=0)
        heads = np.arctan2(seg[:, 0], seg[:, 1])
        dk = wrap_angle(np.diff(heads))
        kap = dk / _SPACING  # at 50, 100, ... m ahead
        d_prev = s_dot * self.preview_s
        kappa = float(np.interp(d_prev, _SPACING * np.arange(1, len(kap) + 1), kap))

        e_path, e1, e2 = at(path["e"], i0, 0), at(path["e"], i0, 1), at(path["e"], ip, 2)
        z_path, z1, z2 = at(path["z"], i0, 0), at(path["z"], i0, 1), at(path["z"], ipv, 2)
        a_lat = (s_dot ** 2 * (e2 + kappa) + self.k_d * (s_dot * e1 - e_dot)
                 + self.k_p * (e_path - e))
        a_v = (s_dot ** 2 * z2 + self.k_d_v * (s_dot * z1 - z_dot)
               + self.k_p_v * (z_path - z))
        depth_here = float(info["canyon_depth"])
        if h < self.floor_margin:
            a_v = max(a_v, 0.5 * G)
        if h > depth_here - self.rim_margin:
            a_v = min(a_v, -0.3 * G)
        a_v = min(max(a_v, -self.max_g_down * G), self.max_g_up * G)
        a_up = G + a_v
        # A push-over does not cut the turn: lateral limit and bank use at least 0.8 g
        # of vertical force, and the load factor then splits the difference.
        a_lat_max = max(a_up, 0.8 * G) * math.tan(self.max_bank)
        a_lat = min(max(a_lat, -a_lat_max), a_lat_max)
        # Bank for the lateral acceleration; a push-over (small a_up) does not steepen it.
        bank_t = math.atan2(a_lat, max(a_up, 0.8 * G))

        # Bank loop: rate of the bank target fed forward, proportional on the error.
        rate = self.rate_hz
        bank_dot = 0.0 if self._last_bank_t is None else (bank_t - self._last_bank_t) * rate
        self._last_bank_t = bank_t
        bank_dot = min(max(bank_dot, -P_MAX), P_MAX)
        p = 0.0 if self._last_roll is None else (roll - self._last_roll) * rate
        self._last_roll = roll
        p_cmd = self.k_bank * (bank_t - roll) + 0.5 * bank_dot - 0.1 * p
        roll_cmd = p_cmd / P_MAX

        # Load factor: the least-squares fit of the wanted specific force along the
        # current lift direction, weighting the axis the next obstacle's passage is in
        # (a pillar: lateral, a beam: vertical) more, so that the other one gives way.
        gamma = math.asin(max(-1.0, min(1.0, z_dot / v)))
        w_lat = w_v = 1.0
        if info["obstacle_kind"] != 0 and info["obstacle_distance"] < self.priority_range:
            if info["obstacle_kind"] == 1:
                w_lat = self.priority_weight
            elif info["obstacle_kind"] == 2:
                w_v = self.priority_weight
        sr, cr = math.sin(roll), math.cos(roll)
        n_want = ((w_lat * a_lat * sr + w_v * a_up * cr)
                  / (G * (w_lat * sr * sr + w_v * cr * cr)))
        n_hold = math.cos(gamma) / max(math.cos(roll), 0.3)
        dn = n_want - n_hold
        if abs(bank_t - roll) > self.roll_first:
            # The F-16's differential tail loses roll authority when pulling: roll first.
            dn = min(dn, 0.2)
        pitch_cmd = dn / (NZ_PULL if dn > 0 else NZ_PUSH)
        return np.array([min(max(roll_cmd, -1.0), 1.0), min(max(pitch_cmd, -1.0), 1.0)], dtype=np.float32)
