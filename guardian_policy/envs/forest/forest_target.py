"""ForestTarget: fly a quadrotor (RotorPy) through a seeded forest to a red chair."""

from __future__ import annotations

import math
import time
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from guardian_policy.envs.forest.camera import Camera, Lighting, camera_rotation
from guardian_policy.envs.forest.drone import VEHICLES, Drone
from guardian_policy.envs.forest.mesh import scene_mesh
from guardian_policy.envs.forest.world import N_STARTS, SEASONS, ForestWorld
from guardian_policy.envs.gaze import visible_targets
from guardian_policy.utils.angles import wrap_angle
from guardian_policy.utils.checks import check_action

PROGRESS_REWARD = 1.0  # per metre of horizontal distance to the chair closed
SUCCESS_REWARD = 10.0
CRASH_REWARD = -10.0
STATE_LIMIT = 10.0  # the state vector is clipped to [-10, 10]
STATE_KEYS = ("target_forward", "target_right", "height", "v_forward", "v_right", "v_up",
              "roll", "pitch", "yaw_to_target", "yaw_rate", "distance")
NUM_OBSTACLES = 24  # rows of info["obstacles"]
OBSTACLE_BAND = 0.5  # m: info["obstacles"][:, 3] widens the collision band by this
THREAT_RANGE = 10.0  # m ahead: a tree nearer the flight line than its radius + drone
THREAT_MARGIN = 1.0  # radius + this margin is the threat of info["gaze_targets"]
GAZE_PATH_S = 2.0
GAZE_KEYS = ("waypoint", "threat", "path")
SIM_RATE = 50.0  # Hz: RotorPy steps (and flight-controller updates) at least this often
OPTION_KEYS = ("start", "season", "position", "yaw")


class ForestTargetEnv(gym.Env):
    """Fly a quadrotor from 72x128 RGB through a seeded forest to a red camping chair.

    ## Description

    The simulated counterpart of the paper's real-drone protocol (Yin et al., Sec.
    "Human-in-the-loop results on a real drone": a DJI M300 with a gimbal-stabilized
    camera flown through woods to a red camping chair from four start points, 144x256
    RGB in, translational velocities and a yaw rate out to its flight controller;
    ``info["max_deviation"]`` and ``info["max_speed"]`` are the paper's ``max(d)`` and
    ``max(v)``). Each seed gives a forest of broadleaf trees (frustum
    trunks, spherical crowns) and conifers (cones down to 0.6-2.6 m) on a fully
    jittered 5 m grid, trunks at least 1.5 m apart (about 0.03 trees per m^2, ~600 in
    the 140 m square), a season (``"spring"``: green foliage,
    ``"autumn"``: orange, red and yellow leaves, ``"winter"``: leafless broadleaf trunks,
    evergreen conifers, snow-white ground), a sun direction, a red chair at the origin
    and four start points 25-40 m from it at bearings 0, 90, 180 and 270 degrees. No
    tree part below 4 m comes within 3 m of a start point or the chair; elsewhere trees
    stand anywhere, so the straight line is often blocked and the pilot must weave. The
    drone is RotorPy's ``Multirotor`` (by default the AscTec Hummingbird parameters)
    under a velocity flight controller, see :mod:`~guardian_policy.envs.forest.drone`.
    A privileged scripted expert ships beside the env
    (:class:`~guardian_policy.envs.forest.expert.ForestExpert`).

    ## Action Space

    ``Box(-1, 1, (4,), float32)``, held for one control step (``dt``), tracked by the
    flight controller (a PI velocity loop at 50 Hz on RotorPy's attitude controller):

    | index | action | scaling (defaults) | -1 | +1 |
    |---|---|---|---|---|
    | 0 | forward velocity, heading frame | ``max_speed[0]`` = 3 m/s | backward | forward |
    | 1 | lateral velocity, heading frame | ``max_speed[1]`` = 1.5 m/s | left | right |
    | 2 | vertical velocity | ``max_speed[2]`` = 1.5 m/s | down | up |
    | 3 | yaw rate | ``max_yaw_rate_deg`` = 60 deg/s | turn left | turn right |

    The heading frame is level and turned by the drone's yaw. Out-of-range values are
    clipped to [-1, 1]; NaN or inf raise ``ValueError``.

    ## Observation Space

    ``Dict``:

    - ``"image"``: ``Box(0, 1, (3, rows, cols), float32)``, default ``(3, 72, 128)``,
      what the shipped forest policies read (``resolution=(144, 256)``: the paper's
      camera, 3.6-3.9x slower to render): RGB from a forward camera on a
      gimbal (level, turned with the drone's yaw, pitched down ``camera_tilt_deg``),
      pinhole with ``fov_deg`` horizontal field of view (default 90 deg; 58.7 deg
      vertical at 16:9), one ray per pixel, Lambert-shaded with sky light and fog
      (:mod:`~guardian_policy.envs.forest.camera`). Row 0 is the top, column 0 the left.
    - ``"state"``: ``Box(-10, 10, (11,), float32)`` (clipped to that range), privileged:

    | index | name (``STATE_KEYS``) | unit |
    |---|---|---|
    | 0 | target_forward | chair offset along the heading / 10 m |
    | 1 | target_right | chair offset to the right of the heading / 10 m |
    | 2 | height | height above the ground, m |
    | 3 | v_forward | velocity along the heading, m/s |
    | 4 | v_right | velocity to the right, m/s |
    | 5 | v_up | vertical velocity, m/s |
    | 6 | roll | rad, right side down positive |
    | 7 | pitch | rad, nose up positive |
    | 8 | yaw_to_target | rad, bearing of the chair minus the heading, right positive |
    | 9 | yaw_rate | rad/s, turning right positive |
    | 10 | distance | horizontal distance to the chair / 10 m |

    ## Rewards

    ``+1`` per metre of horizontal distance to the chair closed during the step (negative
    when moving away), ``+10`` on success, ``-10`` on a crash (``PROGRESS_REWARD``,
    ``SUCCESS_REWARD``, ``CRASH_REWARD``).

    ## Starting State

    Hovering (zero velocity, level, rotors at hover speed) at start point ``k`` (drawn
    from the seed, or ``options={"start": k}``), ``start_height`` (1.8 m) above the
    ground, facing the chair.

    ## Episode End

    - Termination, success (``info["success"]``): horizontal distance to the chair's
      seat center at most ``success_radius`` (2 m) at the end of a step. The chair is not
      an obstacle (it lies inside that radius).
    - Termination, crash (``info["crash"]``), ``info["crash_cause"]`` one of ``"trunk"``,
      ``"crown"`` (the drone's collision cylinder touches a tree; checked analytically at
      every RotorPy step against the same solids the meshes draw), ``"ground"``,
      ``"ceiling"`` (above ``max_altitude``, 6 m: over the canopy is not through the
      woods), ``"bounds"`` (more than 65 m from the chair, beyond the forest), ``"fdm"``
      (non-finite dynamics).
    - Truncation: ``max_time`` (60 s) of flight.

    ## Info

    Every ``reset`` and ``step`` returns (world frame: east-north-up metres, chair at the
    origin, yaw counter-clockwise from east; see :mod:`~guardian_policy.envs.forest.world`):

    | key | type, shape | meaning |
    |---|---|---|
    | ``position`` | float64 (3,) | drone position (m) |
    | ``velocity`` | float64 (3,) | world velocity (m/s) |
    | ``attitude`` | float64 (3,) | roll (right down +), pitch (nose up +), yaw (CCW from east) (rad) |
    | ``body_rates`` | float64 (3,) | body FLU angular velocity (rad/s) |
    | ``speed`` | float | current speed (m/s) |
    | ``target_position`` | float64 (3,) | the chair's seat center |
    | ``start_position`` | float64 (3,) | where the episode started |
    | ``start_index`` | int | start point 0-3 (-1: ``options["position"]``) |
    | ``season`` | str | ``"spring"``, ``"autumn"`` or ``"winter"`` |
    | ``distance_to_target`` | float | horizontal distance to the chair's seat center (m) |
    | ``max_deviation`` | float | max so far of the horizontal distance from the straight segment start -> chair (m), over the control steps |
    | ``max_speed`` | float | max so far of the speed at the control steps (m/s) |
    | ``success``, ``crash`` | bool | how the episode ended (both False while flying) |
    | ``crash_cause`` | str | see Episode End, ``""`` when no crash |
    | ``obstacles`` | float64 (24, 4) | the trees nearest the drone, nearest first: axis ``(x, y)``, horizontal extent (m) within the drone's collision height band (it touches a tree iff the horizontal distance to the axis < extent + ``drone_radius``), and the extent within that band widened by 0.5 m up and down (crowns just above or below) |
    | ``obstacles_num`` | int | rows of ``obstacles`` in use (fewer only in tiny worlds) |
    | ``drone_radius`` | float | radius of the drone's collision cylinder (m) |
    | ``time`` | float | flight time (s) |
    | ``world_seed`` | int | seed of the forest |
    | ``gaze_targets`` | dict of float64 (2,) | normalized image ``(x, y)`` (origin top-left; :meth:`~guardian_policy.envs.forest.camera.Camera.project`), NaN out of view: ``"waypoint"`` the chair's seat center; ``"threat"`` the nearest tree ahead (within 10 m along the flight direction) whose axis passes within its extent + drone radius + 1 m of the flight line, at the drone's height (NaN: none); ``"path"`` the point 2 s of flight ahead (at least 2 m) along the horizontal flight direction (velocity, or heading when slower than 0.3 m/s) |

    ## Arguments

    ```python
    gymnasium.make("guardian_policy/ForestTarget-v0", resolution=(72, 128), fov_deg=90.0,
                   camera_tilt_deg=10.0, gimbal=True, control_rate=10.0, max_time=60.0,
                   season=None, vehicle="hummingbird", success_radius=2.0,
                   start_height=1.8, max_altitude=6.0, max_speed=(3.0, 1.5, 1.5),
                   max_yaw_rate_deg=60.0, fog_distance=80.0, render_mode=None)
    ```

    - ``resolution``: ``(rows, cols)`` of the image.
    - ``fov_deg``: horizontal field of view (degrees). ``camera_tilt_deg``: downward
      pitch of the camera. ``gimbal``: False fixes the camera to the body (it then rolls
      and pitches with the drone).
    - ``control_rate``: control steps per second (Hz, 1-50); RotorPy and the flight
      controller run ``ceil(50 / control_rate)`` steps per control step.
    - ``season``: one of ``SEASONS`` or None (drawn per seed); ``options["season"]``
      overrides it for one episode.
    - ``vehicle``: ``"hummingbird"`` (0.5 kg, collision radius 0.3 m) or ``"crazyflie"``.
    - ``fog_distance``: the e-folding distance of the haze (m).
    - ``render_mode``: ``None`` or ``"rgb_array"`` (first-person view at twice the
      image size beside a top-down map, uint8 (H, W, 3)).

    ## Version History

    - v0: initial version; ``info["gaze_targets"]`` later left out-of-view points out
      (they were NaN; observations and dynamics unchanged).

    ## Notes

    - ``reset(seed=k)`` builds forest ``k``; without a seed it is drawn from the env's
      generator. Same seed, options and actions give bit-identical trajectories and
      images on one machine (a fresh RotorPy vehicle per episode). The forest of the last reset is kept,
      so resets of the same forest (its four start points) skip the mesh and Embree
      scene build (about 0.1-0.2 s).
    - ``options``: ``"start"`` (0-3), ``"season"``, ``"position"`` ((3,) m, start
      anywhere: tests and demos) with optional ``"yaw"`` (rad; default facing the chair).
    - Collision shape of the drone: a vertical cylinder (Hummingbird: radius 0.3 m,
      half-height 0.1 m). The tree solids are exact in the collision test; the meshes
      approximate them with 10-sided trunks, 14-sided cones and 80-face spheres.
    - For pilot models: ``env.unwrapped.dt`` is the control period (s) and
      ``env.unwrapped.fov_deg`` the image's ``(horizontal, vertical)`` field of view
      (degrees), ``env.unwrapped.action_scale`` what an action of +1 commands (the
      expert's ``ForestExpert.for_env`` reads it); ``env.unwrapped.camera.project`` maps
      world points into the image as
      ``info["gaze_targets"]`` does. The gaze-target names are those of CanyonRun
      (:data:`guardian_policy.pilots.base.GAZE_TARGETS`), the chair playing the waypoint.
    - ``info["gaze_targets"]`` leaves out the points out of view rather than holding NaN
      for them, as CanyonRun does: gymnasium's ``check_env`` compares infos with
      ``np.allclose``, for which NaN != NaN.
    - TorchRL: :func:`guardian_policy.envs.torchrl_env` gives the image as
      ``"observation"`` and the state vector as ``"state"``, the keys a guardian reads.
    - RotorPy draws its (zero) motor noise from numpy's global generator, which
      therefore advances; no result depends on it.
    - ``env.unwrapped.timing`` accumulates seconds spent in RotorPy, the camera and resets.
    - Units are SI; angles in radians except the ``*_deg`` arguments.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, resolution: tuple[int, int] = (72, 128), fov_deg: float = 90.0,
                 camera_tilt_deg: float = 10.0, gimbal: bool = True,
                 control_rate: float = 10.0, max_time: float = 60.0,
                 season: str | None = None, vehicle: str = "hummingbird",
                 success_radius: float = 2.0, start_height: float = 1.8,
                 max_altitude: float = 6.0,
                 max_speed: tuple[float, float, float] = (3.0, 1.5, 1.5),
                 max_yaw_rate_deg: float = 60.0, fog_distance: float = 80.0,
                 render_mode: str | None = None) -> None:
        if len(resolution) != 2 or not all(isinstance(v, int | np.integer) and not isinstance(v, bool)
                                           and v >= 1 for v in resolution):
            raise ValueError(f"resolution must be (rows, cols), two positive integers. Got {resolution!r}.")
        if season is not None and season not in SEASONS:
            raise ValueError(f"season must be one of {SEASONS} or None. Got {season!r}.")
        if vehicle not in VEHICLES:
            raise ValueError(f"vehicle must be one of {tuple(VEHICLES)}. Got {vehicle!r}.")
        if not (math.isfinite(control_rate) and 1.0 <= control_rate <= SIM_RATE):
            raise ValueError(f"control_rate must be in [1, 50] Hz. Got {control_rate}.")
        for name, v in (("max_time", max_time), ("success_radius", success_radius),
                        ("start_height", start_height), ("max_yaw_rate_deg", max_yaw_rate_deg),
                        ("fog_distance", fog_distance)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number. Got {v}.")
        if not (math.isfinite(max_altitude) and max_altitude > start_height):
            raise ValueError(f"max_altitude must exceed start_height ({start_height}). "
                             f"Got {max_altitude}.")
        if len(max_speed) != 3 or not all(math.isfinite(v) and v > 0 for v in max_speed):
            raise ValueError(f"max_speed must be 3 positive numbers (forward, lateral, "
                             f"vertical) in m/s. Got {max_speed!r}.")
        if not (math.isfinite(camera_tilt_deg) and -80.0 <= camera_tilt_deg <= 80.0):
            raise ValueError(f"camera_tilt_deg must be in [-80, 80]. Got {camera_tilt_deg}.")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array'. Got {render_mode!r}.")
        rows, cols = (int(v) for v in resolution)
        self.camera = Camera(rows, cols, fov_deg)  # checks fov
        self.render_mode, self.season = render_mode, season
        self.n_sub = int(math.ceil(SIM_RATE / control_rate - 1e-9))
        self.drone = Drone(vehicle, sim_rate=control_rate * self.n_sub)
        self._dt = 1.0 / float(control_rate)
        self.max_steps = int(math.ceil(max_time / self._dt - 1e-9))
        self.success_radius, self.start_height = float(success_radius), float(start_height)
        self.max_altitude, self.fog_distance = float(max_altitude), float(fog_distance)
        self.tilt, self.gimbal = math.radians(camera_tilt_deg), bool(gimbal)
        self._scale = np.array([*max_speed, math.radians(max_yaw_rate_deg)], dtype=np.float64)
        self.metadata = {**self.metadata, "render_fps": round(control_rate)}
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        self.observation_space = spaces.Dict({
            "image": spaces.Box(0.0, 1.0, (3, rows, cols), np.float32),
            "state": spaces.Box(-STATE_LIMIT, STATE_LIMIT, (len(STATE_KEYS),), np.float32),
        })
        self.timing = {"dynamics": 0.0, "camera": 0.0, "steps": 0, "reset": 0.0, "resets": 0}
        self.world: ForestWorld | None = None
        self._world_key: tuple[int, str] | None = None
        self._renderer = None

    @property
    def dt(self) -> float:
        """Control period (s): one :meth:`step` flies this long."""
        return self._dt

    @property
    def action_scale(self) -> np.ndarray:
        """(4,) what an action of +1 commands: forward, lateral, vertical speed (m/s) and
        yaw rate (rad/s) (``max_speed`` and ``max_yaw_rate_deg``)."""
        return self._scale.copy()

    @property
    def fov_deg(self) -> tuple[float, float]:
        """``(horizontal, vertical)`` field of view of the image (degrees)."""
        return self.camera.fov_deg

    # ------------------------------------------------------------------ reset
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        t0 = time.perf_counter()
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - set(OPTION_KEYS)
        if unknown:
            raise ValueError(f"options keys must be among {OPTION_KEYS}. Got {sorted(unknown)}.")
        world_seed = int(seed) if seed is not None else int(self.np_random.integers(2**31 - 1))
        season = options.get("season", self.season)
        if season is not None and season not in SEASONS:
            raise ValueError(f"options['season'] must be one of {SEASONS}. Got {season!r}.")
        if season is None:
            season = ForestWorld.season_of(world_seed)
        key = (world_seed, season)
        if key != self._world_key:
            self.world = ForestWorld.generate(world_seed, season, self.start_height)
            self.camera.set_scene(scene_mesh(self.world), Lighting.from_palette(
                self.world.palette, self.world.sun_azimuth, self.world.sun_elevation,
                self.fog_distance))
            self._world_key = key
            self._reach = float(self.world.max_extent().max(initial=0.0)) + self.drone.radius
            if self._renderer is not None:
                self._renderer.set_world(self.world, self.camera)
        w = self.world
        self.world_seed = world_seed
        chair = w.chair_center
        if "position" in options:
            p = np.asarray(options["position"], dtype=np.float64)
            if p.shape != (3,) or not np.isfinite(p).all():
                raise ValueError(f"options['position'] must be 3 finite numbers (m). Got {p}.")
            self._start_index = -1
        else:
            k = options.get("start")
            if k is None:
                k = int(np.random.default_rng([world_seed, 0x57A27]).integers(N_STARTS))
            if not (isinstance(k, int | np.integer) and 0 <= k < N_STARTS):
                raise ValueError(f"options['start'] must be an integer in [0, 3]. Got {k!r}.")
            self._start_index = int(k)
            p = w.starts[self._start_index].copy()
        yaw = options.get("yaw", math.atan2(chair[1] - p[1], chair[0] - p[0]))
        if not math.isfinite(float(yaw)):
            raise ValueError(f"options['yaw'] must be a finite number (rad). Got {yaw!r}.")
        self.drone.reset(p, float(yaw))
        self._start = p.copy()
        seg = chair[:2] - p[:2]
        self._seg, self._seg_len2 = seg, float(seg @ seg)
        self._steps = 0
        self._crash_cause = ""
        self._success = False
        self._dist = self._horizontal_distance()
        self._max_dev = self._deviation()
        self._max_speed = float(np.linalg.norm(self.drone.velocity))
        self._trajectory = [p.copy()]
        obs = self._observation()
        self.timing["reset"] += time.perf_counter() - t0
        self.timing["resets"] += 1
        return obs, self._info()

    # ------------------------------------------------------------------ step
    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool,
                                                dict[str, Any]]:
        if self.world is None:
            raise RuntimeError("ForestTargetEnv.reset must be called before step().")
        a = check_action(action, ("forward", "right", "up", "yaw_rate"))
        cmd = np.clip(a, -1.0, 1.0) * self._scale
        v_heading = np.array([cmd[0], -cmd[1], cmd[2]])  # (forward, left, up)
        yaw_rate = -float(cmd[3])  # counter-clockwise positive
        d = self.drone
        cand = self.world.near(d.position[:2], self._reach + 1.5 * float(
            np.linalg.norm(d.velocity)) * self._dt + 1.0)
        t0 = time.perf_counter()
        cause = ""
        for _ in range(self.n_sub):
            d.substep(v_heading, yaw_rate)
            pos = d.position
            if not (np.isfinite(pos).all() and np.isfinite(d.velocity).all()):
                cause = "fdm"
                break
            cause = self.world.collision(pos, d.radius, d.half_height, cand)
            if not cause and pos[2] > self.max_altitude:
                cause = "ceiling"
            if cause:
                break
        self.timing["dynamics"] += time.perf_counter() - t0
        self._steps += 1
        self.timing["steps"] += 1
        reward = 0.0
        if cause != "fdm":
            dist = self._horizontal_distance()
            reward += PROGRESS_REWARD * (self._dist - dist)
            self._dist = dist
            if not cause and dist > self.world.params.half_size - 5.0:
                cause = "bounds"
            self._max_dev = max(self._max_dev, self._deviation())
            self._max_speed = max(self._max_speed, float(np.linalg.norm(d.velocity)))
            self._trajectory.append(d.position.copy())
        self._crash_cause = cause
        if cause:
            reward += CRASH_REWARD
        elif self._dist <= self.success_radius:
            self._success = True
            reward += SUCCESS_REWARD
        terminated = bool(cause) or self._success
        truncated = (not terminated) and self._steps >= self.max_steps
        obs = self._observation() if cause != "fdm" else self._last_obs
        return obs, float(reward), terminated, bool(truncated), self._info()

    # ------------------------------------------------------------------ internals
    def _horizontal_distance(self) -> float:
        p = self.drone.position
        return math.hypot(p[0], p[1])  # the chair stands at the origin

    def _deviation(self) -> float:
        """Horizontal distance of the drone from the segment start -> chair."""
        rel = self.drone.position[:2] - self._start[:2]
        u = 0.0 if self._seg_len2 == 0.0 else min(max(float(rel @ self._seg) / self._seg_len2,
                                                      0.0), 1.0)
        off = rel - u * self._seg
        return math.hypot(off[0], off[1])

    def _camera_rotation(self) -> np.ndarray:
        d = self.drone
        return camera_rotation(d.yaw, self.tilt, None if self.gimbal else d.rotation)

    def _observation(self) -> dict[str, np.ndarray]:
        d = self.drone
        t0 = time.perf_counter()
        self._cam_rot = self._camera_rotation()
        img = self.camera.render(d.position, self._cam_rot)
        self.timing["camera"] += time.perf_counter() - t0
        p, v = d.position, d.velocity
        cy, sy = math.cos(d.yaw), math.sin(d.yaw)
        tx, ty = -p[0], -p[1]  # chair at the origin
        bearing = math.atan2(ty, tx)
        state = np.array([
            (cy * tx + sy * ty) / 10.0, (sy * tx - cy * ty) / 10.0, p[2],
            cy * v[0] + sy * v[1], sy * v[0] - cy * v[1], v[2], d.roll, d.pitch,
            -wrap_angle(bearing - d.yaw), -float(d.body_rates[2]), self._dist / 10.0,
        ], dtype=np.float32)
        np.clip(state, -STATE_LIMIT, STATE_LIMIT, out=state)
        self._last_obs = {"image": img, "state": state}
        return self._last_obs

    def _obstacles(self) -> tuple[np.ndarray, int]:
        w, d = self.world, self.drone
        p = d.position
        out = np.zeros((NUM_OBSTACLES, 4))
        n = min(NUM_OBSTACLES, w.num_trees)
        if n == 0:
            return out, 0
        d2 = ((w.tree_xy - p[:2]) ** 2).sum(axis=1)
        idx = np.argpartition(d2, n - 1)[:n] if n < w.num_trees else np.arange(n)
        idx = idx[np.lexsort((idx, d2[idx]))]  # nearest first; ties by index
        out[:n, :2] = w.tree_xy[idx]
        lo, hi = p[2] - d.half_height, p[2] + d.half_height
        out[:n, 2] = w.radius_in_band(lo, hi, idx)
        out[:n, 3] = w.radius_in_band(lo - OBSTACLE_BAND, hi + OBSTACLE_BAND, idx)
        return out, n

    def _info(self) -> dict[str, Any]:
        d = self.drone
        obstacles, n_obs = self._obstacles()
        return {
            "position": d.position.copy(),
            "velocity": d.velocity.copy(),
            "attitude": np.array([d.roll, d.pitch, d.yaw]),
            "body_rates": np.asarray(d.body_rates, dtype=np.float64).copy(),
            "speed": float(np.linalg.norm(d.velocity)),
            "target_position": self.world.chair_center,
            "start_position": self._start.copy(),
            "start_index": self._start_index,
            "season": self.world.season,
            "distance_to_target": float(self._dist),
            "max_deviation": float(self._max_dev),
            "max_speed": float(self._max_speed),
            "success": bool(self._success),
            "crash": bool(self._crash_cause),
            "crash_cause": self._crash_cause,
            "obstacles": obstacles,
            "obstacles_num": n_obs,
            "drone_radius": float(d.radius),
            "time": self._steps * self._dt,
            "world_seed": self.world_seed,
            "gaze_targets": self._gaze_targets(obstacles[:n_obs]),
        }

    def _gaze_targets(self, obstacles: np.ndarray) -> dict[str, np.ndarray]:
        d = self.drone
        p, v = d.position, d.velocity
        vh = math.hypot(v[0], v[1])
        u = (np.array([v[0], v[1]]) / vh if vh > 0.3
             else np.array([math.cos(d.yaw), math.sin(d.yaw)]))
        nan3 = [math.nan] * 3
        pts = [self.world.chair_center.tolist(), nan3, nan3]
        if len(obstacles):
            rel = obstacles[:, :2] - p[:2]
            along = rel @ u
            lateral = np.abs(rel[:, 0] * u[1] - rel[:, 1] * u[0])
            threat = ((along > 0.0) & (along <= THREAT_RANGE)
                      & (lateral < obstacles[:, 2] + d.radius + THREAT_MARGIN))
            if threat.any():
                j = np.flatnonzero(threat)[np.argmin(along[threat])]
                pts[1] = [obstacles[j, 0], obstacles[j, 1], p[2]]
        ahead = max(GAZE_PATH_S * vh, 2.0)
        pts[2] = [p[0] + ahead * u[0], p[1] + ahead * u[1], p[2]]
        xy = self.camera.project(np.array(pts), p, self._cam_rot)
        return visible_targets(GAZE_KEYS, xy)

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; pass render_mode='rgb_array'.")
            return None
        if self.world is None:
            raise RuntimeError("ForestTargetEnv.reset must be called before render().")
        if self._renderer is None:
            # the chase-view renderer loads only with a render_mode
            from guardian_policy.envs.forest.render import Renderer

            self._renderer = Renderer(2 * self.camera.rows, 2 * self.camera.cols,
                                      self.camera.fov_deg[0])
            self._renderer.set_world(self.world, self.camera)
        return self._renderer.render(self.drone.position, self._cam_rot,
                                     np.asarray(self._trajectory), self._start)

    def close(self) -> None:
        self._renderer = None
