"""LunarLanderPad: gymnasium's continuous Lunar Lander with the pad on a random chunk, seen
as a small image, registered with gymnasium and with guardian_policy from this module.

The shared-autonomy benchmark of Reddy et al. (2018, "Shared Autonomy via Deep
Reinforcement Learning") and Yoneda et al. (2023, "To the Noise and Back: Diffusion for
Shared Autonomy"): the pad moves to one of 9 places, the pilot knows where, the assistant
has to see it. Importing this module registers::

    gymnasium id   lunar_lander_example/LunarLanderPad-v0   (LunarLanderPadEnv)
    EnvSpec        the same id: image "image", actions ("main", "lateral"), PadExpert,
                   gaze targets waypoint / path / threat, 50 Hz, the record's fields
                   (success, floating, pad chunk), the experiment's success rate,
                   reserved seeds

The peers' noisy and laggy pilots are the package's ``peer_noisy`` and ``peer_laggy``
(``guardian_policy.pilots.PEER_PILOTS``), built around this EnvSpec's expert. The module
lives outside the package and uses only its public API (``guardian_policy.envs``'s
``EnvSpec`` and ``register_env``); put its folder on ``sys.path`` (a script beside it has
it) and import ``lunar_lander_pad``, or name the env in a recipe as
``lunar_lander_pad:lunar_lander_example/LunarLanderPad-v0`` with
``GUARDIAN_POLICY_ENV_MODULES=lunar_lander_pad``.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from Box2D.b2 import edgeShape
from gymnasium import spaces
from gymnasium.envs.box2d.lunar_lander import FPS, SCALE, VIEWPORT_H, VIEWPORT_W, LunarLander
from lander_expert import PadExpert
from lander_raster import BODY, LEG, LanderRaster

from guardian_policy.envs import EnvSpec, register_env

ENV_ID = "lunar_lander_example/LunarLanderPad-v0"

# the world box of gymnasium's viewport (m)
WORLD_W = VIEWPORT_W / SCALE  # 20 m
WORLD_H = VIEWPORT_H / SCALE  # 13.3 m
CHUNKS = 11  # terrain points 0..10, W / 10 apart
PAD_CHUNKS = tuple(range(1, CHUNKS - 1))  # the pad's centre point: one of the 9 inner ones
PAD_Y = WORLD_H / 4  # gymnasium's pad height: its state's y stays 0 at leg height on the pad
FLAG_HEIGHT = 50 / SCALE
FLAG_SIZE = (25 / SCALE, 10 / SCALE)
MAX_STEPS = 1000
# the state vector is clipped to gymnasium's observation bounds; y above them is out of bounds
STATE_LOW = np.array([-2.5, -2.5, -10.0, -10.0, -2 * math.pi, -10.0, 0.0, 0.0], np.float32)
STATE_HIGH = np.array([2.5, 2.5, 10.0, 10.0, 2 * math.pi, 10.0, 1.0, 1.0], np.float32)
STATE_KEYS = ("x", "y", "vx", "vy", "angle", "angular_velocity", "left_leg", "right_leg")
# the image: the viewport with a 1 m margin left and right and 10 % headroom above the
# start height, so the lander is whole in view from the first step
IMAGE_SHAPE = (3, 64, 96)
VIEW_X = (-1.0, WORLD_W + 1.0)
VIEW_Y = (0.0, (WORLD_W + 2.0) * IMAGE_SHAPE[1] / IMAGE_SHAPE[2])
GAZE_KEYS = ("waypoint", "path", "threat")
OUTCOMES = ("success", "crash", "floating")


def _powers(action: np.ndarray) -> tuple[float, float]:
    """Main and side engine power (0, or 0.5..1) of a clipped action, as gymnasium fires them."""
    main = (min(max(action[0], 0.0), 1.0) + 1.0) * 0.5 if action[0] > 0.0 else 0.0
    side = min(max(abs(action[1]), 0.5), 1.0) if abs(action[1]) > 0.5 else 0.0
    return float(main), float(side)


class LunarLanderPadEnv(gym.Env):
    """Land gymnasium's continuous Lunar Lander on a pad placed at random, seen as an image.

    ## Description

    gymnasium's ``LunarLander-v3`` with ``continuous=True`` (Box2D; gravity -10, no wind),
    held inside this env (composition: its physics, engines and legs unchanged), with three
    changes: after gymnasium's reset the terrain body is rebuilt with the pad, 4 m wide
    and flat, on one of 9 chunks of the ground chosen by the reset seed (gymnasium's pad is
    always in the middle); the episode ends only on the outcomes below, with a pad-relative
    reward; and the observation holds a small RGB image drawn from the Box2D bodies by
    :class:`~lander_raster.LanderRaster`. This is the variant of Reddy et al. (2018) and
    Yoneda et al. (2023). A pad-aware scripted expert ships beside it
    (:class:`~lander_expert.PadExpert`).

    ## Action Space

    ``Box(-1, 1, (2,), float32)``, gymnasium's continuous actions:

    | index | name | effect |
    |---|---|---|
    | 0 | main | <= 0: main engine off; (0, 1]: throttle 50 % .. 100 % |
    | 1 | lateral | [-0.5, 0.5]: off; < -0.5: left engine (pushes right, turns clockwise); > 0.5: right engine; power 50 % .. 100 % with abs(value) |

    Out-of-range values are clipped; a wrong shape or a non-finite value raises ``ValueError``.

    ## Observation Space

    ``Dict``:

    - ``"image"``: ``Box(0, 1, (3, 64, 96), float32)``, an orthographic side view of x in
      [-1, 21] m and y in [0, 14.7] m (square pixels of 0.23 m): dark sky, grey ground, the
      pad as a yellow strip with a white pole and a yellow flag at each end, the lander's
      body (purple) and legs (light purple).
    - ``"state"``: ``Box(low, high, (8,), float32)``, gymnasium's state, clipped to its
      observation bounds (``STATE_LOW``, ``STATE_HIGH``):

    | index | name (``STATE_KEYS``) | meaning |
    |---|---|---|
    | 0 | x | (x - 10 m) / 10 m: 0 at the viewport's centre, +-1 at its edges |
    | 1 | y | (y - pad height - leg height) / 6.67 m: 0 with the legs at the pad's height |
    | 2, 3 | vx, vy | velocity in those units per step (m/s x 10 / 50, x 6.67 / 50) |
    | 4 | angle | rad, counter-clockwise positive |
    | 5 | angular_velocity | 20 x rad/s / 50 |
    | 6, 7 | left_leg, right_leg | 1 while the leg touches the ground (see Notes) |

    The pad's position is not in the state: as in the peers' setting, the pilot knows the
    goal and an assistant must find it (here, in the image). Privileged pilots read it
    from ``info`` (``pad_x``).

    ## Rewards

    gymnasium's shaping, measured to the pad's centre instead of the viewport's: each step
    the change of ``-100 |(dx, y)| - 100 |(vx, vy)| - 100 |angle| + 10 left_leg + 10
    right_leg`` (state units, ``dx`` = horizontal offset from the pad / 10 m), minus 0.3 x
    main power and 0.03 x side power; the crash step gives -100, the landing +100.

    ## Starting State

    gymnasium's: the lander at the top centre with a random initial force; the terrain
    drawn from the reset seed with the pad's chunk.

    ## Episode End

    Exactly one of ``info["success"]``, ``info["crash"]``, ``info["floating"]`` is true
    on the last step (all three false before):

    - success (termination): both legs on the ground, the lander's centre above the pad
      (between the flags) and the lander at rest (Box2D put it to sleep), without a crash.
    - crash (termination): the lander's body touches the ground (``crash_cause``
      ``"ground"``), or it leaves the world: x outside the viewport (gymnasium's bound) or
      the state's y above its bound 2.5, about 20 m high (``"out_of_bounds"``).
    - floating (truncation): ``max_steps`` (1000) steps without either.

    A lander at rest off the pad is no end: the next engine impulse wakes it (pilots take
    off again), and if none comes the episode runs out as floating.

    ## Info

    | key | type, shape | meaning |
    |---|---|---|
    | ``success``, ``crash``, ``floating`` | bool | the outcome, see Episode End |
    | ``crash_cause`` | str | ``"ground"``, ``"out_of_bounds"``; ``""`` without a crash |
    | ``at_rest`` | bool | Box2D has put the lander to sleep (anywhere) |
    | ``pad_x``, ``pad_y`` | float | the pad's centre (m) |
    | ``pad_ends`` | float64 (2,) | the pad's left and right ends, the flags (m) |
    | ``pad_chunk`` | int | the pad's centre point, 1..9 of the terrain's 11 |
    | ``pad_offset`` | float | (lander x - pad x) / 10 m, state units |
    | ``position`` | float64 (2,) | the lander's centre (m) |
    | ``velocity`` | float64 (2,) | its velocity (m/s) |
    | ``angle``, ``angular_velocity`` | float | rad, rad/s |
    | ``terrain`` | float64 (11, 2) | the ground polyline's points (m) |
    | ``ground_below`` | float | the ground's height under the lander's centre (m) |
    | ``steps`` | int | steps taken |
    | ``gaze_targets`` | dict of float64 (2,) | normalized image ``(x, y)`` (origin top-left) of ``"waypoint"`` the pad's centre on its surface, ``"path"`` the lander's centre and ``"threat"`` the ground point below it, each present only while in view |

    ## Arguments

    ```python
    gymnasium.make("lunar_lander_example/LunarLanderPad-v0", max_steps=1000, render_mode=None)
    ```

    - ``max_steps``: step limit (the floating outcome).
    - ``render_mode``: ``None`` or ``"rgb_array"``: the image drawn at 6 x (384 x 576) as
      uint8 ``(H, W, 3)``.

    ## Version History

    - v0: initial version.

    ## Notes

    - Same seed and same actions give the same flight on one machine: the reset seed
      seeds this env's generator, which draws the seed of gymnasium's reset (its push and
      engine dispersion), then the pad's chunk and the terrain.
    - gymnasium's terrain body is replaced after its reset; gymnasium's first step (inside
      its reset) flies over the old one, 10 m above it, where it cannot be touched.
    - ``env.unwrapped.dt`` (1/50 s, gymnasium's 50 FPS) and ``env.unwrapped.fov_deg``
      (``(36, 24)``: the game window, 40 x 27 cm, seen from 60 cm) are what the
      simulated human pilots read.
    - The legs' contacts (state 6, 7) are read from Box2D's touching contacts, not from
      gymnasium's begin / end contact flags: those drop a leg that touches two ground edges
      at once (the pad's middle vertex) when it leaves one of them, and a lander at rest on
      its legs would read airborne.
    - Units: metres, seconds and radians in ``info``; gymnasium's scaled units in the state.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": FPS}
    dt = 1.0 / FPS
    fov_deg = (36.0, 24.0)

    def __init__(self, max_steps: int = MAX_STEPS, render_mode: str | None = None) -> None:
        if isinstance(max_steps, bool) or not isinstance(max_steps, int | np.integer) or max_steps < 1:
            raise ValueError(f"max_steps must be a positive integer. Got {max_steps!r}.")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array'. Got {render_mode!r}.")
        self.max_steps, self.render_mode = int(max_steps), render_mode
        # gymnasium's lander without its own rendering: this env draws the image
        self.lander_env = LunarLander(continuous=True)
        self.observation_space = spaces.Dict({
            "image": spaces.Box(0.0, 1.0, IMAGE_SHAPE, np.float32),
            "state": spaces.Box(STATE_LOW, STATE_HIGH, (8,), np.float32),
        })
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.raster = LanderRaster(IMAGE_SHAPE[1], IMAGE_SHAPE[2], VIEW_X, VIEW_Y)
        self._big_raster = LanderRaster(6 * IMAGE_SHAPE[1], 6 * IMAGE_SHAPE[2], VIEW_X, VIEW_Y)
        self.terrain = np.zeros((CHUNKS, 2))
        self.pad_chunk, self.steps, self._prev_shaping = 0, 0, None
        self._state = np.zeros(8, np.float32)

    # ---------------------------------------------------------------- episode

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        if options:
            raise ValueError(f"options must be None or empty: LunarLanderPad takes no reset options. "
                             f"Got keys {sorted(options)}.")
        super().reset(seed=seed)
        # gymnasium's generator is seeded from ours, so the seed decides its terrain and push too
        inner_seed = int(self.np_random.integers(2**31 - 1))
        state, _ = self.lander_env.reset(seed=inner_seed)
        self._build_terrain()
        self._state = self._clean_state(state)
        self.steps, self._prev_shaping = 0, None
        self._shaping_reward()  # the first shaping is the baseline, not a reward
        return self._obs(), self._info(False, False, "")

    def _build_terrain(self) -> None:
        """Replace gymnasium's ground body by one with the pad flat on the chosen chunk."""
        rng = self.np_random
        self.pad_chunk = int(rng.choice(PAD_CHUNKS))
        x = np.linspace(0.0, WORLD_W, CHUNKS)
        raw = rng.uniform(0.0, WORLD_H / 2, CHUNKS)
        # a 3-point mean (ends repeated) softens the ground as gymnasium's does; the pad's
        # three points are then set flat, so its neighbours still slope into it
        padded = np.concatenate([raw[:1], raw, raw[-1:]])
        height = (padded[:-2] + padded[1:-1] + padded[2:]) / 3.0
        c = self.pad_chunk
        height[c - 1:c + 2] = PAD_Y
        self.terrain = np.stack([x, height], axis=1)
        inner = self.lander_env
        inner.world.DestroyBody(inner.moon)
        moon = inner.world.CreateStaticBody(shapes=edgeShape(vertices=[(0, 0), (WORLD_W, 0)]))
        for p1, p2 in zip(self.terrain[:-1], self.terrain[1:], strict=True):
            moon.CreateEdgeFixture(vertices=[tuple(p1), tuple(p2)], density=0, friction=0.1)
        # gymnasium's own render reads these; its contact listener treats any body as ground
        inner.moon = moon
        inner.helipad_x1, inner.helipad_x2, inner.helipad_y = float(x[c - 1]), float(x[c + 1]), PAD_Y
        inner.sky_polys = [[tuple(p1), tuple(p2), (p2[0], WORLD_H), (p1[0], WORLD_H)]
                           for p1, p2 in zip(self.terrain[:-1], self.terrain[1:], strict=True)]
        pad = (inner.helipad_x1, inner.helipad_x2, PAD_Y)
        self._background = self.raster.background(self.terrain, pad, FLAG_HEIGHT, FLAG_SIZE)
        self._big_background = None  # drawn on the first render

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,) (main, lateral). Got shape {a.shape}.")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite. Got {a.tolist()}.")
        a = np.clip(a, -1.0, 1.0)
        # gymnasium's own termination is ignored: this env judges the outcome (at rest off
        # the pad is no end here)
        state, _, _, _, _ = self.lander_env.step(a)
        self.steps += 1
        self._state = self._clean_state(state)
        inner = self.lander_env
        lander = inner.lander
        crash_cause = ""
        if inner.game_over:
            crash_cause = "ground"
        elif abs(state[0]) >= 1.0 or state[1] > STATE_HIGH[1]:
            crash_cause = "out_of_bounds"
        both_legs = bool(self._state[6] and self._state[7])
        on_pad = inner.helipad_x1 <= lander.position.x <= inner.helipad_x2
        success = not crash_cause and both_legs and on_pad and not lander.awake
        main, side = _powers(a)
        reward = self._shaping_reward() - 0.3 * main - 0.03 * side
        if crash_cause:
            reward = -100.0
        elif success:
            reward = 100.0
        terminated = bool(crash_cause) or success
        truncated = not terminated and self.steps >= self.max_steps
        return self._obs(), float(reward), terminated, truncated, self._info(success, truncated, crash_cause)

    def _clean_state(self, state: np.ndarray) -> np.ndarray:
        """gymnasium's state with the legs' contacts read from Box2D, clipped to its bounds."""
        state = np.array(state, dtype=np.float32)
        # gymnasium's leg flags follow begin / end contact events, so a leg touching two
        # ground edges at once (the pad's middle vertex) reads "off" when it leaves one of
        # them: read whether any of the leg's contacts is touching instead
        for i, leg in enumerate(self.lander_env.legs):
            state[6 + i] = float(any(edge.contact.touching for edge in leg.contacts))
        return np.clip(state, STATE_LOW, STATE_HIGH)

    def _shaping_reward(self) -> float:
        """The change of gymnasium's shaping, measured to the pad (see Rewards)."""
        s = self._state
        dx = (self.lander_env.lander.position.x - self.pad_x) / (WORLD_W / 2)
        shaping = (-100.0 * math.hypot(dx, s[1]) - 100.0 * math.hypot(s[2], s[3]) - 100.0 * abs(s[4])
                   + 10.0 * s[6] + 10.0 * s[7])
        reward = 0.0 if self._prev_shaping is None else shaping - self._prev_shaping
        self._prev_shaping = shaping
        return float(reward)

    # ---------------------------------------------------------------- what the pilot sees

    @property
    def pad_x(self) -> float:
        """The pad's centre (m)."""
        return float(self.terrain[self.pad_chunk, 0])

    def _bodies(self) -> list[tuple[np.ndarray, tuple[float, float, float]]]:
        inner = self.lander_env
        out = []
        for body, colour in ((inner.legs[0], LEG), (inner.legs[1], LEG), (inner.lander, BODY)):
            shape = body.fixtures[0].shape
            out.append((np.array([tuple(body.transform * v) for v in shape.vertices]), colour))
        return out

    def _obs(self) -> dict[str, np.ndarray]:
        return {"image": self.raster.draw(self._background, self._bodies()), "state": self._state.copy()}

    def _ground_at(self, x: float) -> float:
        return float(np.interp(x, self.terrain[:, 0], self.terrain[:, 1]))

    def _info(self, success: bool, floating: bool, crash_cause: str) -> dict[str, Any]:
        inner = self.lander_env
        lander = inner.lander
        x, y = float(lander.position.x), float(lander.position.y)
        ground = self._ground_at(x)
        points = {"waypoint": (self.pad_x, PAD_Y), "path": (x, y), "threat": (x, ground)}
        targets = {}
        for name in GAZE_KEYS:
            xy = self.raster.normalize(*points[name])
            if xy is not None:  # out of view: left out (NaN would break check_env's allclose)
                targets[name] = xy
        return {
            "success": bool(success), "crash": bool(crash_cause), "floating": bool(floating),
            "crash_cause": crash_cause, "at_rest": not lander.awake,
            "pad_x": self.pad_x, "pad_y": PAD_Y,
            "pad_ends": np.array([inner.helipad_x1, inner.helipad_x2]), "pad_chunk": self.pad_chunk,
            "pad_offset": (x - self.pad_x) / (WORLD_W / 2),
            "position": np.array([x, y]),
            "velocity": np.array([lander.linearVelocity.x, lander.linearVelocity.y], dtype=float),
            "angle": float(lander.angle), "angular_velocity": float(lander.angularVelocity),
            "terrain": self.terrain.copy(), "ground_below": ground, "steps": self.steps,
            "gaze_targets": targets,
        }

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        if self._big_background is None:
            pad = (self.lander_env.helipad_x1, self.lander_env.helipad_x2, PAD_Y)
            self._big_background = self._big_raster.background(self.terrain, pad, FLAG_HEIGHT, FLAG_SIZE)
        img = self._big_raster.draw(self._big_background, self._bodies())
        return (np.transpose(img, (1, 2, 0)) * 255.0 + 0.5).astype(np.uint8)

    def close(self) -> None:
        self.lander_env.close()


def episode_fields(info: dict[str, Any]) -> dict[str, Any]:
    """The env's fields of an episode record (the EnvSpec's ``record_fields``), from the last
    step's info: the outcome beyond ``crash`` and where the pad was."""
    return {"success": bool(info["success"]), "floating": bool(info["floating"]),
            "pad_chunk": int(info["pad_chunk"])}


if ENV_ID not in gym.registry:
    gym.register(ENV_ID, entry_point=LunarLanderPadEnv)
SPEC = register_env(EnvSpec(
    env_id=ENV_ID, name="LunarLanderPad", image_key="image", action_names=("main", "lateral"),
    expert=PadExpert, gaze_targets=GAZE_KEYS, default_control_rate=float(FPS), record_fields=episode_fields,
    figures=("success_rate",),
    task="Land the lander on the pad between the flags.",
    reserved_seeds=((10000, 10999, "expert tuning"), (20000, 20999, "expert demonstration"),
                    (21000, 21199, "validation"), (22000, 22999, "DAgger"),
                    (23000, 23999, "pilot demonstration")),
))
