"""PointMazeCamera: gymnasium-robotics' PointMaze (the medium maze) seen from above by a small
MuJoCo camera, registered with gymnasium and with guardian_policy from this module.

Importing this module registers::

    gymnasium id   point_maze_example/PointMazeCamera-v0   (PointMazeCameraEnv)
    EnvSpec        the same id: image "image", actions ("force_x", "force_y"), MazeExpert,
                   gaze targets waypoint (the goal) / path (the route's next corner) /
                   threat (the ball), 20 Hz, the record's fields, the experiment's success
                   rate, reserved seeds

The literature's noisy and laggy pilots are the package's ``peer_noisy`` and ``peer_laggy``
(``guardian_policy.pilots.PEER_PILOTS``), built around this EnvSpec's expert. The module
lives outside the package and uses only its public API; put its folder on
``sys.path`` (a script beside it has it) and import ``point_maze_camera``, or name the env
in a recipe as ``point_maze_camera:point_maze_example/PointMazeCamera-v0`` with
``GUARDIAN_POLICY_ENV_MODULES=point_maze_camera``.
"""

from __future__ import annotations

import atexit
import math
import os
import weakref
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium_robotics.envs.maze.maps import MEDIUM_MAZE
from gymnasium_robotics.envs.maze.point_maze import PointMazeEnv
from maze_expert import MazeExpert, cell_centre, cell_of, route

from guardian_policy.envs import EnvSpec, register_env

ENV_ID = "point_maze_example/PointMazeCamera-v0"

# Mesa's llvmpipe splits a frame over threads; a 64 x 64 frame gains nothing from that and
# loses the hand-offs (guardian-policy bench env here: 197 steps/s in the calling thread, 144
# with llvmpipe's threads). Read when the first GL context is made, so set before any render.
os.environ.setdefault("LP_NUM_THREADS", "0")

MAZE_MAP: tuple[tuple[int, ...], ...] = tuple(tuple(row) for row in MEDIUM_MAZE)
FRAME_SKIP = 5  # MuJoCo steps of 0.01 s per control step: 20 Hz control
SIM_DT = 0.01  # point.xml's timestep
MAX_STEPS = 200  # 10 s: twice the expert's longest episode on its tuning seeds
GOAL_RADIUS = 0.45  # gymnasium-robotics' success distance
IMAGE_SHAPE = (3, 64, 64)
# an orthographic camera straight down on the map's centre; its view is 2 d tan(fovy / 2)
# wide, so this distance frames the 8 m map exactly (8 pixels a cell)
VIEW_M = 8.0
CAMERA_DISTANCE = VIEW_M / 2.0 / math.tan(math.radians(45.0 / 2.0))
STATE_KEYS = ("x", "y", "vx", "vy")
# the walls keep the ball inside the 8 m map; gymnasium-robotics clips each joint's speed to
# 5 m/s before a MuJoCo step, after which one step adds at most 0.24 m/s
STATE_BOUND = np.array([4.0, 4.0, 6.0, 6.0], np.float32)
GAZE_KEYS = ("waypoint", "path", "threat")
OUTCOMES = ("success", "crash", "timeout")


_OPEN: weakref.WeakSet = weakref.WeakSet()


@atexit.register
def _close_open_envs() -> None:
    # gymnasium's offscreen viewer frees its GL context in __del__, which at interpreter exit
    # runs after the OSMesa bindings are torn down and prints a traceback; closing the envs
    # still open while the interpreter is whole frees them cleanly
    for env in list(_OPEN):
        env.close()


class PointMazeCameraEnv(gym.Env):
    """Roll gymnasium-robotics' force-actuated ball to a goal in the medium maze, seen from
    above as a small image; touching a wall ends the episode.

    ## Description

    gymnasium-robotics' ``PointMaze`` on its ``MEDIUM_MAZE`` map (8 x 8 cells of 1 m; its
    MuJoCo model: a 0.1 m ball on two slide joints, force actuators of gear 100, velocity
    clipped to 5 m/s a joint), held inside this env (composition: its physics, maze, goal
    and start sampling unchanged), with ``continuing_task=False``. Three changes: one
    control step holds the action for ``FRAME_SKIP`` = 5 MuJoCo steps (20 Hz); a contact
    between the ball and a wall ends the episode as a crash (MuJoCo's contact list); and the
    observation holds a 64 x 64 RGB image of the maze rendered offscreen by MuJoCo from an
    orthographic camera straight above (OSMesa or EGL, whichever ``MUJOCO_GL`` names). A
    planning expert ships beside it (:class:`~maze_expert.MazeExpert`).

    ## Action Space

    ``Box(-1, 1, (2,), float32)``, gymnasium-robotics' actions:

    | index | name | effect |
    |---|---|---|
    | 0 | force_x | force on the ball along x, 100 N per unit (east) |
    | 1 | force_y | force on the ball along y, 100 N per unit (north) |

    Out-of-range values are clipped; a wrong shape or a non-finite value raises ``ValueError``.

    ## Observation Space

    ``Dict``:

    - ``"image"``: ``Box(0, 1, (3, 64, 64), float32)``, the map from above: 8 pixels a
      cell, north up; orange walls, a dark blue checkered floor, the ball as a green disc,
      the goal as a red disc (both 0.2 m in radius).
    - ``"state"``: ``Box(-STATE_BOUND, STATE_BOUND, (4,), float32)``, the ball's position
      (m, within +-4) and velocity (m/s, within +-6), ``STATE_KEYS`` = ``("x", "y", "vx",
      "vy")``, the map centred on the origin.

    The goal is not in the state: the pilot knows it, a guardian must see it in the image.
    Privileged pilots read it from ``info`` (``goal``, ``goal_cell``).

    ## Rewards

    gymnasium-robotics' sparse reward, given once: +1 on the step that reaches the goal;
    -1 on the step that touches a wall; 0 otherwise.

    ## Starting State

    gymnasium-robotics': a goal cell and a different start cell drawn among the free cells,
    each position jittered uniformly by up to 0.25 m on each axis; the ball at rest.
    ``options`` may name ``goal_cell`` and ``reset_cell`` (row, column) as theirs do.

    ## Episode End

    Exactly one of ``info["success"]``, ``info["crash"]``, ``info["timeout"]`` is true on
    the last step (all three false before):

    - success (termination): the ball within 0.45 m of the goal (gymnasium-robotics').
    - crash (termination): MuJoCo reports a contact between the ball and a wall block.
    - timeout (truncation): ``max_steps`` (300) control steps, 15 s.

    The MuJoCo steps of a control step stop at the first that ends the episode.

    ## Info

    | key | type, shape | meaning |
    |---|---|---|
    | ``success``, ``crash``, ``timeout`` | bool | the outcome, see Episode End |
    | ``contacts`` | int | ball-wall contacts MuJoCo lists after this step |
    | ``position``, ``velocity`` | float64 (2,) | the ball (m, m/s) |
    | ``goal`` | float64 (2,) | the goal (m) |
    | ``ball_cell``, ``goal_cell`` | tuple (row, column) | their cells of ``maze_map`` |
    | ``maze_map`` | tuple of tuples of int | the map (1 wall, 0 free) |
    | ``route_cells`` | int | cells on the shortest route from the ball's cell to the goal's, both counted |
    | ``steps`` | int | control steps taken |
    | ``gaze_targets`` | dict of float64 (2,) | normalized image ``(x, y)`` (origin top-left) of ``"waypoint"`` the goal, ``"path"`` the route's next corner (the goal on a straight run) and ``"threat"`` the ball |

    ## Arguments

    ```python
    gymnasium.make("point_maze_example/PointMazeCamera-v0", max_steps=300, render_mode=None)
    ```

    - ``max_steps``: control-step limit (the timeout).
    - ``render_mode``: ``None`` or ``"rgb_array"``: the observation's view at 256 x 256 as
      uint8 ``(H, W, 3)``.

    ## Version History

    - v0: initial version.

    ## Notes

    - Same seed and same actions give the same episode on one machine: the reset seed
      seeds this env's generator, which draws the seed of gymnasium-robotics' reset (goal,
      start and their jitter).
    - ``env.unwrapped.dt`` (0.05 s) and ``env.unwrapped.fov_deg`` (``(25.4, 25.4)``: the
      maze shown 27 cm wide, seen from 60 cm) are what the simulated human pilots read.
    - Rendering dominates a step's cost (one image per control step, not per MuJoCo step):
      ``guardian-policy bench env point_maze_camera:point_maze_example/PointMazeCamera-v0``
      measures it.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}
    dt = FRAME_SKIP * SIM_DT
    fov_deg = (2 * math.degrees(math.atan(13.5 / 60.0)),) * 2

    def __init__(self, max_steps: int = MAX_STEPS, render_mode: str | None = None) -> None:
        if isinstance(max_steps, bool) or not isinstance(max_steps, int | np.integer) or max_steps < 1:
            raise ValueError(f"max_steps must be a positive integer. Got {max_steps!r}.")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array'. Got {render_mode!r}.")
        self.max_steps, self.render_mode = int(max_steps), render_mode
        self.maze_env = PointMazeEnv(maze_map=[list(r) for r in MAZE_MAP], render_mode="rgb_array",
                                     continuing_task=False, width=IMAGE_SHAPE[2], height=IMAGE_SHAPE[1])
        self._camera(self.maze_env)
        self._big: PointMazeEnv | None = None
        model = self.maze_env.point_env.model
        self._ball_geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "particle_geom")
        self._wall_geoms = frozenset(g for g in range(model.ngeom) if model.geom(g).name.startswith("block_"))
        self.observation_space = spaces.Dict({
            "image": spaces.Box(0.0, 1.0, IMAGE_SHAPE, np.float32),
            "state": spaces.Box(-STATE_BOUND, STATE_BOUND, (4,), np.float32),
        })
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.steps = 0
        self._route: list[tuple[int, int]] = []
        _OPEN.add(self)

    @staticmethod
    def _camera(env: PointMazeEnv) -> None:
        # read by gymnasium's renderer when it builds its viewer, on the first render
        env.point_env.mujoco_renderer.default_cam_config = {
            "distance": CAMERA_DISTANCE, "elevation": -90.0, "azimuth": 90.0,
            "lookat": np.zeros(3), "orthographic": 1}

    # ---------------------------------------------------------------- episode

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        options = dict(options or {})
        unknown = sorted(set(options) - {"goal_cell", "reset_cell"})
        if unknown:
            raise ValueError(f"options may hold 'goal_cell' and 'reset_cell' only. Got keys {unknown}.")
        for name, cell in options.items():
            if cell is None:
                continue
            rc = np.asarray(cell)
            free = (rc.shape == (2,) and np.issubdtype(rc.dtype, np.integer)
                    and 0 <= rc[0] < len(MAZE_MAP) and 0 <= rc[1] < len(MAZE_MAP[0])
                    and MAZE_MAP[rc[0]][rc[1]] == 0)
            if not free:
                raise ValueError(f"options[{name!r}] must be a free (row, column) cell of the map. Got {cell!r}.")
            options[name] = rc.astype(int)
        super().reset(seed=seed)
        inner_seed = int(self.np_random.integers(2**31 - 1))
        self.maze_env.reset(seed=inner_seed, options=options or None)
        self.steps = 0
        self._route = route(MAZE_MAP, self._ball_cell(), self._goal_cell())
        return self._obs(), self._info(False, False, False, 0)

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,) (force_x, force_y). Got shape {a.shape}.")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite. Got {a.tolist()}.")
        a = np.clip(a, -1.0, 1.0)
        success = crash = False
        contacts = 0
        for _ in range(FRAME_SKIP):
            _, _, reached, _, inner = self.maze_env.step(a)
            contacts = self._wall_contacts()
            crash = contacts > 0
            success = bool(reached) and not crash
            if crash or success:
                break
        self.steps += 1
        cell = self._ball_cell()
        if cell != self._route[0]:
            self._route = route(MAZE_MAP, cell, self._goal_cell())
        reward = 1.0 if success else (-1.0 if crash else 0.0)
        terminated = crash or success
        truncated = not terminated and self.steps >= self.max_steps
        return self._obs(), reward, terminated, truncated, self._info(success, crash, truncated, contacts)

    def _wall_contacts(self) -> int:
        data = self.maze_env.point_env.data
        n = 0
        for i in range(data.ncon):
            g1, g2 = data.contact[i].geom1, data.contact[i].geom2
            if (g1 == self._ball_geom and g2 in self._wall_geoms) or (g2 == self._ball_geom and g1 in self._wall_geoms):
                n += 1
        return n

    # ---------------------------------------------------------------- what the pilot sees

    def _position(self) -> np.ndarray:
        return np.array(self.maze_env.point_env.data.qpos[:2], dtype=float)

    def _ball_cell(self) -> tuple[int, int]:
        return cell_of(MAZE_MAP, self._position())

    def _goal_cell(self) -> tuple[int, int]:
        return cell_of(MAZE_MAP, self.maze_env.goal)

    def _obs(self) -> dict[str, np.ndarray]:
        img = self.maze_env.render()
        data = self.maze_env.point_env.data
        state = np.concatenate([data.qpos[:2], data.qvel[:2]]).astype(np.float32)
        return {"image": np.ascontiguousarray(np.transpose(img, (2, 0, 1)), dtype=np.float32) / 255.0,
                "state": state}

    @staticmethod
    def normalize(xy: np.ndarray) -> np.ndarray:
        """Normalized image ``(x, y)`` (origin top-left, float64 (2,)) of the map point ``xy`` (m)."""
        return np.array([xy[0] / VIEW_M + 0.5, 0.5 - xy[1] / VIEW_M])

    def _next_corner(self) -> np.ndarray:
        """The centre of the route's first cell where it turns; the goal on a straight run."""
        cells = self._route
        for k in range(1, len(cells) - 1):
            before = (cells[k][0] - cells[k - 1][0], cells[k][1] - cells[k - 1][1])
            after = (cells[k + 1][0] - cells[k][0], cells[k + 1][1] - cells[k][1])
            if before != after:
                return cell_centre(MAZE_MAP, cells[k])
        return np.array(self.maze_env.goal, dtype=float)

    def _info(self, success: bool, crash: bool, timeout: bool, contacts: int) -> dict[str, Any]:
        data = self.maze_env.point_env.data
        position = self._position()
        goal = np.array(self.maze_env.goal, dtype=float)
        points = {"waypoint": goal, "path": self._next_corner(), "threat": position}
        return {
            "success": bool(success), "crash": bool(crash), "timeout": bool(timeout),
            "contacts": int(contacts),
            "position": position, "velocity": np.array(data.qvel[:2], dtype=float), "goal": goal,
            "ball_cell": self._ball_cell(), "goal_cell": self._goal_cell(), "maze_map": MAZE_MAP,
            "route_cells": len(self._route), "steps": self.steps,
            "gaze_targets": {name: self.normalize(points[name]) for name in GAZE_KEYS},
        }

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        if self._big is None:
            self._big = PointMazeEnv(maze_map=[list(r) for r in MAZE_MAP], render_mode="rgb_array",
                                     continuing_task=False, width=256, height=256)
            self._camera(self._big)
            self._big.reset(seed=0)
        src, dst = self.maze_env, self._big
        dst.point_env.model.site_pos[:] = src.point_env.model.site_pos
        dst.point_env.set_state(src.point_env.data.qpos, src.point_env.data.qvel)
        return dst.render()

    def close(self) -> None:
        self.maze_env.close()
        if self._big is not None:
            self._big.close()
            self._big = None
        _OPEN.discard(self)


def episode_fields(info: dict[str, Any]) -> dict[str, Any]:
    """The env's fields of an episode record (the EnvSpec's ``record_fields``), from the last
    step's info: the outcome beyond ``crash`` and where the goal was."""
    return {"success": bool(info["success"]), "timeout": bool(info["timeout"]),
            "goal_cell": list(info["goal_cell"])}


if ENV_ID not in gym.registry:
    gym.register(ENV_ID, entry_point=PointMazeCameraEnv)
SPEC = register_env(EnvSpec(
    env_id=ENV_ID, name="PointMazeCamera", image_key="image", action_names=("force_x", "force_y"),
    expert=MazeExpert, gaze_targets=GAZE_KEYS, default_control_rate=1.0 / PointMazeCameraEnv.dt,
    record_fields=episode_fields, figures=("success_rate",),
    task="Roll the ball to the red goal without touching a wall.",
    reserved_seeds=((10000, 10999, "expert tuning"), (20000, 20999, "expert demonstration"),
                    (21000, 21199, "validation"), (22000, 22999, "DAgger"),
                    (23000, 23999, "pilot demonstration")),
))
