"""``guardian-policy play canyon``: a person flies with the guardian in the loop.

Arrow keys (or a joystick) fly; the mouse pointer over the observation stands in for gaze
unless an eye tracker streams over LSL (``--gaze lsl``). ``Esc`` or closing the window
ends the flight. ``--record DIR`` writes the flight as a LeRobot dataset. Headless runs
(``SDL_VIDEODRIVER=dummy``) take a scripted key sequence (``script``), for tests.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym

from guardian_policy.apps.hud import HUD
from guardian_policy.coop.gym_wrapper import SharedAutonomyWrapper
from guardian_policy.envs.canyon.spec import CANYON_RUN_ID, IMAGE_KEY
from guardian_policy.pilots.flight import FlightStopped, Transition, fly
from guardian_policy.pilots.human_input import JoystickPilot, KeyboardPilot
from guardian_policy.pilots.live_gaze import LSLGazeSource, MouseGaze
from guardian_policy.policies import GuardianPolicy
from guardian_policy.recording.live_recording import FlightRecorder

ENVS = {"canyon": CANYON_RUN_ID}
KEYS = {"left", "right", "up", "down"}


def play(env_name: str = "canyon", guardian: str | None = None, *, gaze: str = "mouse",
         input_device: str = "keyboard", seed: int = 0, max_steps: int | None = None,
         scale: int = 16, chase: bool = True, realtime: bool = True, record: str | None = None,
         script: Callable[[int], set[str]] | None = None, env_kwargs: dict | None = None) -> dict:
    """Fly one episode; returns ``{"steps", "reward", "intervention_rate", "crash", ...}``.

    Args:
        env_name: ``"canyon"``.
        guardian: a shipped policy name or a folder saved by ``save_pretrained``.
        gaze: ``"mouse"``, ``"lsl"`` (an eye tracker's LSL stream of type Gaze) or ``"none"``.
        input_device: ``"keyboard"`` or ``"joystick"``.
        seed: the world's seed.
        max_steps: stop after this many steps (default: the episode's end).
        scale: display pixels per observation pixel.
        chase: show the chase view beside the HUD.
        realtime: pace the loop at the control rate.
        record: write the flight as a LeRobot dataset under this folder.
        script: for headless tests: ``step -> pressed keys``; replaces the keyboard.
    """
    # a window and input devices load only when someone flies by hand
    import pygame

    if env_name not in ENVS:
        raise ValueError(f"env_name must be one of {sorted(ENVS)}. Got {env_name!r}.")
    if gaze not in ("mouse", "lsl", "none"):
        raise ValueError(f"gaze must be 'mouse', 'lsl' or 'none'. Got {gaze!r}.")
    if input_device not in ("keyboard", "joystick"):
        raise ValueError(f"input_device must be 'keyboard' or 'joystick'. Got {input_device!r}.")
    if guardian is None:
        raise ValueError("guardian must name a shipped policy or a saved policy folder. Got None.")
    policy = GuardianPolicy.from_pretrained(guardian)
    env = gym.make(ENVS[env_name], render_mode="rgb_array" if chase else None, **(env_kwargs or {}))
    dt = float(env.unwrapped.dt)

    pygame.init()
    obs_hw = env.observation_space[IMAGE_KEY].shape[1:]
    hud = HUD(obs_hw, scale=scale, chase_size=(480, 360) if chase else None)
    screen = pygame.display.set_mode(hud.size)
    pygame.display.set_caption("guardian-policy play")
    clock_start = time.perf_counter()
    pressed: set[str] = set()
    step_index = [0]

    def keys() -> set[str]:
        return script(step_index[0]) if script is not None else pressed

    source = None
    if gaze == "mouse":
        source = MouseGaze(pygame.mouse.get_pos, hud.obs_rect, lambda: step_index[0] * dt)
    elif gaze == "lsl":
        source = LSLGazeSource()
    if input_device == "joystick":
        pygame.joystick.init()
        if pygame.joystick.get_count() == 0:
            raise RuntimeError("input_device='joystick' but pygame sees no joystick.")
        stick = pygame.joystick.Joystick(0)
        pilot = JoystickPilot(lambda: [stick.get_axis(i) for i in range(stick.get_numaxes())], gaze=source)
    else:
        pilot = KeyboardPilot(keys, dt=dt, gaze=source)
    wrapped = SharedAutonomyWrapper(env, policy, pilot)
    recorder = None
    if record is not None:
        recorder = FlightRecorder(Path(record), env, fps=round(1.0 / dt), pilot_name="human")
        recorder.start_episode(seed)
    flown = {"steps": 0, "reward": 0.0, "interventions": 0, "info": {}}
    names = {pygame.K_LEFT: "left", pygame.K_RIGHT: "right", pygame.K_UP: "up", pygame.K_DOWN: "down"}

    def quit_requested() -> bool:
        for event in pygame.event.get():
            if event.type == pygame.QUIT or (event.type == pygame.KEYDOWN and event.key == pygame.K_ESCAPE):
                return True
            if event.type in (pygame.KEYDOWN, pygame.KEYUP) and event.key in names:
                (pressed.add if event.type == pygame.KEYDOWN else pressed.discard)(names[event.key])
        return False

    def show(t: Transition) -> None:
        sa = t.next_info["shared_autonomy"]
        if recorder is not None:
            recorder.add_frame(t.observation, sa["applied_action"], t.next_info, pilot_action=sa["pilot_action"],
                               gaze=pilot.gaze(t.step * dt), intervention=sa["intervention"], reward=t.reward)
        steps = t.step + 1
        flown["reward"] += t.reward
        flown["interventions"] += sa["intervention"] > 0.5
        flown["steps"], flown["info"] = steps, t.next_info
        step_index[0] = steps
        text = (f"t {steps * dt:5.1f}s  reward {flown['reward']:.4f}  "
                f"waypoints {t.next_info.get('waypoints_caught', 0)}  d {sa['attention_distance']:.2f}")
        hud.draw(screen, t.observation[IMAGE_KEY], sa, text, env.render() if chase else None)
        pygame.display.flip()
        if realtime:
            wait = steps * dt - (time.perf_counter() - clock_start)
            if wait > 0:
                time.sleep(wait)

    try:
        if max_steps is None or max_steps > 0:
            try:
                fly(pilot, wrapped, seed, max_steps=max_steps, should_stop=quit_requested, on_step=show)
            except FlightStopped:
                pass  # the pilot closed the window: the flight so far is the result
    finally:
        if recorder is not None:
            recorder.finish(keep=flown["steps"] > 0)
        pygame.quit()
        env.close()
    info, steps = flown["info"], flown["steps"]
    return {"steps": steps, "reward": flown["reward"], "intervention_rate": flown["interventions"] / max(steps, 1),
            "crash": bool(info.get("crash", False)), "crash_cause": info.get("crash_cause", ""),
            "waypoints_caught": int(info.get("waypoints_caught", 0))}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("env", choices=sorted(ENVS), help="environment to fly")
    parser.add_argument("--guardian", required=True, help="shipped policy name or saved folder")
    parser.add_argument("--gaze", default="mouse", choices=["mouse", "lsl", "none"],
                        help="pilot attention source (default: mouse)")
    parser.add_argument("--input", dest="input_device", default="keyboard", choices=["keyboard", "joystick"])
    parser.add_argument("--seed", type=int, default=0, help="world seed (default 0)")
    parser.add_argument("--max-steps", type=int, default=None, help="stop after N steps")
    parser.add_argument("--scale", type=int, default=16, help="pixels per observation pixel (default 16)")
    parser.add_argument("--no-chase", dest="chase", action="store_false", help="hide the chase view")
    parser.add_argument("--record", default=None, help="write the flight as a LeRobot dataset here")


def run(args: argparse.Namespace) -> dict:
    if os.environ.get("SDL_VIDEODRIVER") == "dummy":
        print("SDL_VIDEODRIVER=dummy: no window will show")
    return play(args.env, args.guardian, gaze=args.gaze, input_device=args.input_device, seed=args.seed,
                max_steps=args.max_steps, scale=args.scale, chase=args.chase, record=args.record)
