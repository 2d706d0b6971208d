"""CanyonRun: low-altitude fixed-wing flight through a seeded procedural canyon."""

from __future__ import annotations

import math
import time
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from guardian_policy.envs.canyon.aircraft import AIRCRAFT, Aircraft
from guardian_policy.envs.canyon.mesh import obstacle_mesh, terrain_mesh
from guardian_policy.envs.canyon.raycast import EmbreeScene, RayCaster, project_to_image
from guardian_policy.envs.canyon.spec import IMAGE_KEY
from guardian_policy.envs.canyon.world import (
    MAX_BOXES_PER_OBSTACLE,
    MODES,
    OBSTACLE_NONE,
    CanyonWorld,
)
from guardian_policy.envs.gaze import visible_targets
from guardian_policy.keys import ENV_STATE_KEY
from guardian_policy.utils.angles import wrap_angle
from guardian_policy.utils.checks import check_action

WAYPOINT_REWARD = 0.5
STEP_REWARD = 0.0001
CENTERLINE_AHEAD = 10  # points in info["centerline_ahead"]
CENTERLINE_SPACING = 50.0  # m between them
GAZE_PATH_S = 2.0  # info["gaze_targets"]["path"] looks this many seconds of flight ahead
GAZE_KEYS = ("waypoint", "threat", "path")
STATE_LIMIT = 10.0  # the state vector is clipped to [-10, 10]
STATE_KEYS = ("airspeed", "height", "roll", "pitch", "heading_error", "lateral_offset",
              "flight_path_angle", "roll_rate", "pitch_rate")
_DEFAULTS = {"f16": (9000.0, 500.0), "c172x": (3500.0, 250.0)}  # flight distance, spacing
OPTION_KEYS: tuple[str, ...] = ()  # reset(options=...) keys understood
_START_BACK = 150.0  # the settling flight of the reset starts this far behind s = 0 (m)


class CanyonRunEnv(gym.Env):
    """Fly a fixed-wing aircraft (JSBSim) down a procedural canyon, catching waypoints.

    ## Description

    The paper's simulated task (Yin et al., Sec. "Human-in-the-loop Experiments"): fly
    low through a meandering canyon, catch the waypoints ("stars") and avoid walls, floor
    and obstacles. Each seed gives a new canyon: a curving centerline, walls and floor
    whose width, depth and floor height vary, obstacles between waypoints (pillars and
    beams in ``regular``; beams in the narrower ``narrow``; walls with a window to fly
    through in ``gaps``), and waypoints at 0.4-0.8 of the canyon depth. The aircraft is a
    JSBSim model (by default the F-16, flown through its FCS with our rate loops, see
    :mod:`~guardian_policy.envs.canyon.aircraft`); an auto-throttle holds its cruise speed.
    A scripted privileged expert ships beside the env
    (:class:`~guardian_policy.envs.canyon.expert.CanyonExpert`).

    ## Action Space

    ``Box(-1, 1, (2,), float32)``: stick ``(roll, pitch)``.

    | index | action | -1 | +1 |
    |---|---|---|---|
    | 0 | roll: roll-rate command (F-16: 60 deg/s commanded at full stick; see Notes) | roll left | roll right |
    | 1 | pitch: load factor above the flight-path-holding one (F-16: -2 g .. +4 g) | push | pull |

    Hands off (0, 0) holds the bank angle and (nearly) the flight path. Out-of-range
    values are clipped to [-1, 1]; NaN or inf raise ``ValueError``.

    ## Observation Space

    ``Dict``:

    - ``"raycast"``: ``Box(0, 1, (3, rows, cols), float32)``, default ``(3, 19, 33)``, cast
      from the aircraft along its body axes (row 0 up, column 0 left; field of view
      ``fov_deg``). Channel 0: ``1 - distance / max_range`` of the first hit (0 where
      nothing is hit); channel 1: 1 where that hit is a waypoint; channel 2: 1 where it
      is an obstacle. With ``ray_supersample = k > 1``: per pixel the nearest of its
      ``k x k`` rays' returns, and the shares of them hitting a waypoint / an obstacle.
      With ``ray_foveation > 0`` the same pixels on a grid finer towards the boresight.
    - ``"state"``: ``Box(-10, 10, (9,), float32)`` (clipped to that range):

    | index | name (``STATE_KEYS``) | unit |
    |---|---|---|
    | 0 | airspeed | true airspeed / cruise speed |
    | 1 | height | height above the floor / local canyon depth |
    | 2 | roll | rad, right wing down positive |
    | 3 | pitch | rad, nose up positive |
    | 4 | heading_error | rad, heading minus canyon direction, right positive |
    | 5 | lateral_offset | offset from the centerline / local half-width, right positive |
    | 6 | flight_path_angle | rad, climbing positive |
    | 7 | roll_rate | rad/s |
    | 8 | pitch_rate | rad/s |

    ## Rewards

    ``+0.5`` for each waypoint caught (the flight path between two control steps passes
    within ``waypoint_radius`` of its center)
    and ``+0.0001`` for each step flown without crashing (the paper's numbers). Nothing
    else: the step that crashes earns only the waypoints it caught.

    ## Starting State

    Wings level at cruise speed on the centerline at 0.55 of the canyon depth, heading
    down the canyon, after one second of hands-off flight that trims the control loops.
    The start is a function of the world alone: the randomness is in the canyon.

    ## Episode End

    - Termination (crash, ``info["crash"] = True``), ``info["crash_cause"]`` one of:
      ``"wall"``, ``"floor"``, ``"obstacle"``, ``"ceiling"`` (above the canyon rim),
      ``"stall"`` (airspeed below the model's stall limit), ``"overspeed"``, ``"end"``
      (the closed end of the canyon), ``"fdm"`` (non-finite flight dynamics).
    - Truncation: ``flight_distance`` flown along the centerline, or ``max_steps`` steps.

    ## Info

    Every ``reset`` and ``step`` returns (world frame: east-north-up metres, see
    :mod:`~guardian_policy.envs.canyon.world`; canyon frame: along-track ``s``, lateral
    ``e`` right positive, height above the floor ``h``):

    | key | type, shape | meaning |
    |---|---|---|
    | ``position`` | float64 (3,) | aircraft world position (m) |
    | ``velocity`` | float64 (3,) | world velocity (m/s) |
    | ``attitude`` | float64 (3,) | roll, pitch, heading (rad; heading clockwise from north) |
    | ``airspeed`` | float | true airspeed (m/s) |
    | ``canyon_frame`` | float64 (3,) | aircraft (s, e, h) (m) |
    | ``canyon_heading`` | float | centerline heading at the aircraft (rad) |
    | ``half_width`` | float | wall half-width at the aircraft's s and h (m) |
    | ``canyon_depth`` | float | rim height above the floor at the aircraft's s (m) |
    | ``centerline_ahead`` | float64 (10, 3) | world (x, y, floor z) every 50 m ahead |
    | ``half_width_ahead`` | float64 (10, 5) | wall half-width there at heights (0, 1/4, 1/2, 3/4, 1) x depth (m) |
    | ``depth_ahead`` | float64 (10,) | canyon depth at those points (m) |
    | ``has_next_waypoint`` | bool | a waypoint is left to catch |
    | ``next_waypoint`` | float64 (3,) | world position of the next waypoint (zeros: none left) |
    | ``next_waypoint_canyon`` | float64 (3,) | the same in the canyon frame |
    | ``waypoints_caught`` | int | waypoints caught so far |
    | ``waypoints_passed`` | int | waypoints caught or missed so far |
    | ``waypoints_total`` | int | waypoints in the episode |
    | ``obstacle_kind`` | int | next obstacle: 0 none, 1 pillar, 2 beam, 3 wall with a gap |
    | ``obstacle_position`` | float64 (3,) | world center of its first box (zeros: none) |
    | ``obstacle_distance`` | float | along-track distance to its front face (m, inf: none) |
    | ``obstacle_boxes`` | float64 (4, 6) | its boxes (s_min, s_max, e_min, e_max, h_min, h_max) in the canyon frame, zero rows unused |
    | ``obstacle_num_boxes`` | int | rows of ``obstacle_boxes`` in use |
    | ``distance`` | float | along-track distance flown (m) |
    | ``crash`` | bool | the episode ended in a crash |
    | ``crash_cause`` | str | see Episode End, ``""`` when no crash |
    | ``world_seed`` | int | seed of the canyon |
    | ``gaze_targets`` | dict of float64 (2,) | where a pilot would look, as normalized ``(x, y)`` coordinates of the ray image (origin top-left, x right, y down; ``x = (column + 0.5) / cols`` for the column whose azimuth the point has, likewise y with rows and elevation, see :func:`~guardian_policy.envs.canyon.raycast.project_to_image`), each in [0, 1]; a name is present only while its point is in view (not behind the aircraft, inside the field of view), so the dict may be empty: ``"waypoint"`` the next waypoint's center (absent: none left); ``"threat"`` of the next obstacle, the center of its box nearest the flight path (the line along the velocity), absent when farther than ``max_range`` or none; ``"path"`` the centerline point 2 s of flight (``2 x airspeed``) ahead along the canyon, at the aircraft's height above the floor |

    ## Arguments

    ```python
    gymnasium.make("guardian_policy/CanyonRun-v0", mode="regular", aircraft="f16",
                   control_rate=20.0, flight_distance=None, waypoint_spacing=None,
                   max_steps=None, rows=19, cols=33, fov_deg=(120.0, 60.0),
                   max_range=800.0, waypoint_radius=20.0, obstacles=True,
                   ray_supersample=1, ray_foveation=0.0, render_mode=None)
    ```

    - ``mode``: ``"regular"``, ``"narrow"`` or ``"gaps"``.
    - ``aircraft``: ``"f16"`` (110 m/s) or ``"c172x"`` (50 m/s).
    - ``control_rate``: control steps per second (Hz); JSBSim runs at 120 Hz in between.
    - ``flight_distance``: along-track length of an episode (m). Default 9,000 m for the
      F-16 (about 82 s, 1,640 steps at 20 Hz) and 3,500 m for the C172 (about 70 s).
    - ``waypoint_spacing``: along-track distance between waypoints (m); default 500 (F-16),
      250 (C172).
    - ``max_steps``: step limit; default twice the steps of a cruise-speed flight.
    - ``rows``, ``cols``, ``fov_deg`` (horizontal, vertical), ``max_range`` (m): the ray image.
    - ``ray_supersample``: ``k x k`` rays per pixel, spread over the pixel's cell: channel 0
      the nearest return, channels 1 and 2 the share of the pixel's rays hitting a waypoint
      or an obstacle (see :mod:`~guardian_policy.envs.canyon.raycast`); about ``k * k``
      times the ray-casting time. 1 (default): one ray a pixel, channels 1-2 binary.
    - ``ray_foveation``: ``k`` in [0, 1) of a foveated ray grid, the pixel of normalized
      index ``u`` in [-1, 1] looking at ``fov / 2 * u ((1 - k) + k u^2)`` along each axis:
      rays ``1 - k`` times the even spacing apart at the boresight, ``1 + 2 k`` times it at
      the edges (see :mod:`~guardian_policy.envs.canyon.raycast`); ``gaze_targets`` are
      projected on the same grid. 0 (default): evenly spaced rays (the paper's image).
    - ``waypoint_radius``: radius of the waypoint spheres, and the catch distance (m).
    - ``obstacles``: place obstacles.
    - ``render_mode``: ``None`` or ``"rgb_array"`` (chase view and map, uint8 (H, W, 3)).

    ## Version History

    - v0: initial version; ``ray_supersample`` and ``ray_foveation`` added later (defaults
      1 and 0: unchanged);
      ``info["gaze_targets"]`` later left out-of-view points out (they were NaN;
      observations and dynamics unchanged).

    ## Notes

    - ``reset(seed=k)`` builds the canyon of seed ``k``; without a seed the canyon seed is
      drawn from the env's generator. Same seed and same actions give bit-identical
      trajectories on one machine (a fresh JSBSim instance per episode); on another CPU
      the last bits of the ray casting can differ. ``reset`` takes no ``options``:
      a non-empty dict raises ``ValueError`` naming its keys.
    - Worlds: waypoints every ``waypoint_spacing`` m, consecutive ones at most ~30 m apart
      laterally and ~0.1 depth vertically; in ``regular`` 40 % of the gaps between
      waypoints hold an obstacle (a full-height pillar or a beam across the canyon) whose
      edge lies 4-14 m beside the straight line between the two waypoints. The default
      ``waypoint_radius`` (20 m) is a catch distance: the "stars" are large targets.
    - Stall / overspeed limits (true airspeed): F-16 65 / 280 m/s, C172 27 / 80 m/s.
    - Measured F-16 handling at 110 m/s (slow for the type: about 5.5 deg of alpha in
      level flight, about 22 deg when pulling one extra g): full roll stick reaches a
      peak roll rate of about 36 deg/s (27 deg of bank after 1 s) hands-off in pitch;
      while pulling +1 g the roll stalls near 25 deg of bank (ailerons lose authority at
      high alpha and the pitch loop saturates the differential tail).
    - TorchRL's ``GymEnv`` renames the ``"state"`` observation to ``"observation"``
      (its convention for a state vector beside pixels), which is the key a guardian
      reads its image from; :func:`guardian_policy.envs.torchrl_env` renames both back
      (image ``"observation"``, state vector ``"state"``) and adds ``"is_init"``.
    - ``env.unwrapped.timing`` accumulates seconds spent in the FDM and the ray casting.
    - For pilot models: ``env.unwrapped.dt`` is the control period (s) and
      ``env.unwrapped.fov_deg`` the ray image's ``(horizontal, vertical)`` field of view
      (degrees); :func:`~guardian_policy.envs.canyon.raycast.project_to_image` maps world
      points into the ray image as ``info["gaze_targets"]`` does.
    - ``info["gaze_targets"]`` leaves out the points out of view rather than holding NaN
      for them: gymnasium's ``check_env`` compares infos with ``np.allclose``, for which
      NaN != NaN, and would call the env non-deterministic. Read a target with
      ``info["gaze_targets"].get("threat")`` (None: not in view).
    - Units are SI; angles in radians except the ``fov_deg`` argument.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, mode: str = "regular", aircraft: str = "f16", control_rate: float = 20.0,
                 flight_distance: float | None = None, waypoint_spacing: float | None = None,
                 max_steps: int | None = None, rows: int = 19, cols: int = 33,
                 fov_deg: tuple[float, float] = (120.0, 60.0), max_range: float = 800.0,
                 waypoint_radius: float = 20.0, obstacles: bool = True,
                 ray_supersample: int = 1, ray_foveation: float = 0.0,
                 render_mode: str | None = None) -> None:
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}. Got {mode!r}.")
        if aircraft not in AIRCRAFT:
            raise ValueError(f"aircraft must be one of {tuple(AIRCRAFT)}. Got {aircraft!r}.")
        if not (math.isfinite(control_rate) and 1.0 <= control_rate <= 120.0):
            raise ValueError(f"control_rate must be in [1, 120] Hz. Got {control_rate}.")
        for name, v in (("rows", rows), ("cols", cols)):
            if not (isinstance(v, int | np.integer) and v >= 1):
                raise ValueError(f"{name} must be a positive integer. Got {v!r}.")
        if len(fov_deg) != 2 or not all(0.0 < f < 180.0 for f in fov_deg):
            raise ValueError(f"fov_deg must be (horizontal, vertical) in (0, 180). Got {fov_deg}.")
        for name, v in (("max_range", max_range), ("waypoint_radius", waypoint_radius)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number. Got {v}.")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array'. Got {render_mode!r}.")
        dist0, spacing0 = _DEFAULTS[aircraft]
        self.mode, self.render_mode = mode, render_mode
        # None, not any falsy value, selects the default: 0 must fail below, not fly 9 km
        self.flight_distance = float(dist0 if flight_distance is None else flight_distance)
        self.waypoint_spacing = float(spacing0 if waypoint_spacing is None else waypoint_spacing)
        for name, v in (("flight_distance", self.flight_distance),
                        ("waypoint_spacing", self.waypoint_spacing)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number. Got {v}.")
        self.waypoint_radius, self.use_obstacles = float(waypoint_radius), bool(obstacles)
        self.aircraft = Aircraft(aircraft, control_rate)
        nominal = self.flight_distance / self.aircraft.cruise_speed / self.aircraft.dt
        self.max_steps = int(max_steps) if max_steps is not None else int(2 * nominal) + 1
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be a positive integer. Got {max_steps}.")
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.aircraft.dt)}
        self.caster = RayCaster(rows, cols, fov_deg[0], fov_deg[1], max_range,
                                supersample=ray_supersample, foveation=ray_foveation)
        self._fov = (float(fov_deg[0]), float(fov_deg[1]))
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = spaces.Dict({
            IMAGE_KEY: spaces.Box(0.0, 1.0, (3, rows, cols), np.float32),
            ENV_STATE_KEY: spaces.Box(-STATE_LIMIT, STATE_LIMIT, (len(STATE_KEYS),), np.float32),
        })
        self._ahead_offsets = CENTERLINE_SPACING * np.arange(1, CENTERLINE_AHEAD + 1)
        self.timing = {"fdm": 0.0, "raycast": 0.0, "steps": 0, "reset": 0.0, "resets": 0}
        self.world: CanyonWorld | None = None
        self._renderer = None

    @property
    def dt(self) -> float:
        """Control period (s): one :meth:`step` flies this long."""
        return self.aircraft.dt

    @property
    def fov_deg(self) -> tuple[float, float]:
        """``(horizontal, vertical)`` field of view of the ray image (degrees)."""
        return self._fov

    # ------------------------------------------------------------------ reset
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        t0 = time.perf_counter()
        if options:
            # as ForestTarget does: a misspelt or foreign option must not be ignored
            raise ValueError(f"options keys must be among {OPTION_KEYS} (CanyonRun takes none: the "
                             f"seed decides the flight). Got {sorted(options)}.")
        super().reset(seed=seed)
        world_seed = int(seed) if seed is not None else int(self.np_random.integers(2**31 - 1))
        ac = self.aircraft
        settle_s = 1.0
        length = (self.flight_distance + ac.cruise_speed * settle_s + self.caster.max_range
                  + 300.0)
        self.world = w = CanyonWorld.generate(
            world_seed, self.mode, length=length, waypoint_spacing=self.waypoint_spacing,
            first_waypoint=max(self.waypoint_spacing, 300.0),
            last_waypoint=self.flight_distance - 100.0, obstacles=self.use_obstacles,
            start_back=_START_BACK + 300.0)
        self.world_seed = world_seed
        self.caster.set_scene(EmbreeScene(terrain_mesh(w), obstacle_mesh(w)))
        self._ahead_table = np.concatenate(
            [w.center, w.floor[:, None], w.depth[:, None], w.half_width], axis=1)  # (N, 9)
        start = w.to_world(-_START_BACK, 0.0, 0.55 * w.depth_at(-_START_BACK))
        ac.reset(start, w.heading_at(-_START_BACK), settle_s=settle_s)
        self._seg = w.project(ac.position[0], ac.position[1], 0)[2]
        self._ob_first = 0
        self._ob_pos_cache: tuple[int, np.ndarray] = (-1, np.zeros(3))
        self._ob_centers_cache: tuple[int, list[list[float]]] = (-1, [])
        self._center_floor = np.concatenate([w.center, w.floor[:, None]], axis=1).tolist()
        self._canyon_state()
        self._s0 = self._s
        self._next_wp = 0
        self._caught = 0
        self._steps = 0
        self._crash_cause = ""
        self._trajectory = [ac.position.copy()]
        if self._renderer is not None:
            self._renderer.set_world(w)
        obs = self._observation()
        self.timing["reset"] += time.perf_counter() - t0
        self.timing["resets"] += 1
        return obs, self._info()

    # ------------------------------------------------------------------ step
    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool,
                                                dict[str, Any]]:
        if self.world is None:
            raise RuntimeError("CanyonRunEnv.reset must be called before step().")
        reward, terminated, truncated = self._advance(action)
        obs = self._observation() if self._crash_cause != "fdm" else self._last_obs
        return obs, reward, terminated, truncated, self._info()

    # ------------------------------------------------------------------ internals
    def _advance(self, action: np.ndarray) -> tuple[float, bool, bool]:
        """Fly one step and score it: ``(reward, terminated, truncated)``; the observation
        and info are left to the caller (the vector env casts all its rays together)."""
        a = check_action(action, ("roll", "pitch"))
        roll, pitch = min(max(a[0], -1.0), 1.0), min(max(a[1], -1.0), 1.0)
        ac = self.aircraft
        p_prev = ac.position
        t0 = time.perf_counter()
        ac.step(roll, pitch)
        self.timing["fdm"] += time.perf_counter() - t0
        self._steps += 1
        self.timing["steps"] += 1
        self._trajectory.append(ac.position.copy())
        reward = 0.0
        if not (np.isfinite(ac.position).all() and math.isfinite(ac.airspeed)):
            self._crash_cause = "fdm"
        else:
            self._crash_cause = self._sweep(p_prev, ac.position)
            self._canyon_state()
            reward += WAYPOINT_REWARD * self._catch(p_prev, ac.position)
            if not self._crash_cause:
                if ac.airspeed < ac.spec.stall_speed:
                    self._crash_cause = "stall"
                elif ac.airspeed > ac.spec.max_speed:
                    self._crash_cause = "overspeed"
        terminated = bool(self._crash_cause)
        if not terminated:
            reward += STEP_REWARD
        truncated = (not terminated) and (self._s - self._s0 >= self.flight_distance
                                          or self._steps >= self.max_steps)
        return reward, terminated, bool(truncated)

    def _canyon_state(self) -> None:
        ac, w = self.aircraft, self.world
        self._s, self._e, self._seg = w.project(ac.position[0], ac.position[1], self._seg)
        # Obstacles more than 50 m behind can no longer be hit: skip them in the sweeps.
        while (self._ob_first < len(w.obstacles)
               and w.obstacles[self._ob_first].s_max < self._s - 50.0):
            self._ob_first += 1
        self._floor = w.floor_at(self._s)
        self._h = ac.position[2] - self._floor
        # Quantities both the observation and the info use, computed once per step.
        self._depth = w.depth_at(self._s)
        self._hw = w.half_width_at(self._s, min(max(self._h, 0.0), self._depth))
        self._psi_c = w.heading_at(self._s)

    def _sweep(self, p0: np.ndarray, p1: np.ndarray) -> str:
        # Check the straight path between control steps every <= 8 m so that nothing is
        # skipped over at low control rates: the thinnest obstacle is 12 m deep, plus the
        # aircraft's radius on both sides.
        w, r = self.world, self.aircraft.spec.radius
        n = max(1, math.ceil(float(np.linalg.norm(p1 - p0)) / 8.0))
        seg = self._seg
        for k in range(1, n + 1):
            x, y, z = p0 + (p1 - p0) * (k / n)
            s, e, seg = w.project(x, y, seg)
            cause = w.collision(s, e, z - w.floor_at(s), r, first_obstacle=self._ob_first)
            if cause:
                return cause
        return ""

    def _catch(self, p0: np.ndarray, p1: np.ndarray) -> int:
        """Waypoints caught by the segment p0 -> p1; passed ones stop being candidates."""
        w, r, caught = self.world, self.waypoint_radius, 0
        d = p1 - p0
        dd = float(d @ d)
        while self._next_wp < len(w.waypoints):
            c = w.waypoints[self._next_wp]
            t = 0.0 if dd == 0.0 else min(max(float((c - p0) @ d) / dd, 0.0), 1.0)
            if float(np.linalg.norm(p0 + t * d - c)) <= r:
                caught += 1
            elif self._s <= w.waypoints_canyon[self._next_wp, 0] + r:
                break
            self._next_wp += 1
        self._caught += caught
        return caught

    def _observation(self) -> dict[str, np.ndarray]:
        ac, w = self.aircraft, self.world
        t0 = time.perf_counter()
        img = self.caster.image(ac.position, ac.rotation, w.waypoints[self._next_wp:],
                                self.waypoint_radius)
        self.timing["raycast"] += time.perf_counter() - t0
        return self._observation_from(img)

    def _observation_from(self, img: np.ndarray) -> dict[str, np.ndarray]:
        """The observation of ray image ``img`` ``(3, rows, cols)`` and the aircraft's state."""
        ac = self.aircraft
        state = np.array([ac.airspeed / ac.cruise_speed, self._h / self._depth, ac.roll,
                          ac.pitch, wrap_angle(ac.heading - self._psi_c), self._e / self._hw, ac.gamma,
                          ac.p, ac.q], dtype=np.float32)
        np.minimum(np.maximum(state, -STATE_LIMIT, out=state), STATE_LIMIT, out=state)  # np.clip, cheaper
        self._last_obs = {IMAGE_KEY: img, ENV_STATE_KEY: state}
        return self._last_obs

    def _info(self) -> dict[str, Any]:
        ac, w = self.aircraft, self.world
        s, depth = self._s, self._depth
        # One gather for all the per-sample quantities ahead, with np.interp's arithmetic
        # (slope * offset + value) so the figures are the same as np.interp's.
        sq = np.minimum(s + self._ahead_offsets, w.s[-1])
        i = np.minimum(np.maximum(((sq - w.s[0]) // (w.s[1] - w.s[0])).astype(np.intp), 0), len(w.s) - 2)
        tbl = self._ahead_table
        slope = (tbl[i + 1] - tbl[i]) / (w.s[i + 1] - w.s[i])[:, None]
        rows = slope * (sq - w.s[i])[:, None] + tbl[i]  # (K, 9)
        ahead, depth_ahead, hw_ahead = rows[:, :3], rows[:, 3], rows[:, 4:]
        zero3 = np.zeros(3)
        k = self._next_wp
        has_wp = k < len(w.waypoints)
        j = self._ob_first
        while j < len(w.obstacles) and w.obstacles[j].s_max < s - ac.spec.radius:
            j += 1
        boxes = np.zeros((MAX_BOXES_PER_OBSTACLE, 6))
        n_boxes = 0
        if j < len(w.obstacles):
            ob = w.obstacles[j]
            boxes[: len(ob.boxes)] = ob.boxes
            n_boxes = len(ob.boxes)
            b0 = ob.boxes[0]
            kind, ob_dist = ob.kind, max(ob.s_min - s, 0.0)
            if self._ob_pos_cache[0] != j:
                self._ob_pos_cache = (j, w.to_world(0.5 * (b0[0] + b0[1]),
                                                    0.5 * (b0[2] + b0[3]),
                                                    0.5 * (b0[4] + b0[5])))
            ob_pos = self._ob_pos_cache[1].copy()
        else:
            kind, ob_dist, ob_pos = OBSTACLE_NONE, math.inf, zero3
        gaze = self._gaze_targets(j, has_wp)
        return {
            "position": ac.position.copy(),
            "velocity": ac.velocity.copy(),
            "attitude": np.array([ac.roll, ac.pitch, ac.heading]),
            "airspeed": float(ac.airspeed),
            "canyon_frame": np.array([s, self._e, self._h]),
            "canyon_heading": self._psi_c,
            "half_width": self._hw,
            "canyon_depth": depth,
            "centerline_ahead": ahead,
            "half_width_ahead": hw_ahead,
            "depth_ahead": depth_ahead,
            "has_next_waypoint": has_wp,
            "next_waypoint": w.waypoints[k].copy() if has_wp else zero3,
            "next_waypoint_canyon": w.waypoints_canyon[k].copy() if has_wp else zero3.copy(),
            "waypoints_caught": self._caught,
            "waypoints_passed": k,
            "waypoints_total": len(w.waypoints),
            "obstacle_kind": int(kind),
            "obstacle_position": ob_pos,
            "obstacle_distance": float(ob_dist),
            "obstacle_boxes": boxes,
            "obstacle_num_boxes": n_boxes,
            "distance": float(s - self._s0),
            "crash": bool(self._crash_cause),
            "crash_cause": self._crash_cause,
            "world_seed": self.world_seed,
            "gaze_targets": gaze,
        }

    def _gaze_targets(self, j: int, has_wp: bool) -> dict[str, np.ndarray]:
        """``info["gaze_targets"]``: image coordinates of the next waypoint, the threat
        (the box of obstacle ``j`` whose center is nearest the flight path, within
        ``max_range``) and the centerline ``GAZE_PATH_S`` of flight ahead, those in view."""
        ac, w = self.aircraft, self.world
        pos = ac.position
        nan3 = [math.nan] * 3
        pts = [w.waypoints[self._next_wp].tolist() if has_wp else nan3, nan3, nan3]
        if j < len(w.obstacles):
            if self._ob_centers_cache[0] != j:
                b = w.obstacles[j].boxes
                self._ob_centers_cache = (j, [
                    w.to_world(0.5 * (x[0] + x[1]), 0.5 * (x[2] + x[3]),
                               0.5 * (x[4] + x[5])).tolist() for x in b])
            # The box whose center is nearest the line along the velocity (plain floats:
            # at most four boxes).
            px, py, pz = pos.tolist()
            vx, vy, vz = ac.velocity.tolist()
            vn = max(math.sqrt(vx * vx + vy * vy + vz * vz), 1e-9)
            best, best_off, best_d2 = None, math.inf, math.inf
            for c in self._ob_centers_cache[1]:
                rx, ry, rz = c[0] - px, c[1] - py, c[2] - pz
                d2 = rx * rx + ry * ry + rz * rz
                along = max((rx * vx + ry * vy + rz * vz) / vn, 0.0)
                off = d2 - along * along
                if off < best_off:
                    best, best_off, best_d2 = c, off, d2
            if best is not None and best_d2 <= self.caster.max_range ** 2:
                pts[1] = best
        # The centerline point (e = 0) there, from plain-float copies of the samples
        # (world.to_world's interpolation, without its numpy overhead).
        i, f = w._index(min(self._s + GAZE_PATH_S * ac.airspeed, float(w.s[-1])))
        (x0, y0, z0), (x1, y1, z1) = self._center_floor[i], self._center_floor[i + 1]
        pts[2] = [x0 + f * (x1 - x0), y0 + f * (y1 - y0), z0 + f * (z1 - z0) + self._h]
        xy = project_to_image(pts, pos, ac.roll, ac.pitch, ac.heading, self._fov,
                              self.caster.rows, self.caster.cols, rotation=ac.rotation,
                              foveation=self.caster.foveation)
        return visible_targets(GAZE_KEYS, xy)

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; pass render_mode='rgb_array'.")
            return None
        if self.world is None:
            raise RuntimeError("CanyonRunEnv.reset must be called before render().")
        if self._renderer is None:
            # the chase-view renderer loads only with a render_mode
            from guardian_policy.envs.canyon.render import Renderer

            self._renderer = Renderer()
            self._renderer.set_world(self.world)
        return self._renderer.render(self.aircraft, np.asarray(self._trajectory),
                                     self.world.waypoints[self._next_wp:], self.waypoint_radius)

    def close(self) -> None:
        self._renderer = None
