"""ForestTarget benchmark: camera frames per second at two resolutions, env steps per second.

    .venv/bin/python -m guardian_policy.bench.forest --steps 300

In one process, side by side: the forward camera alone (``Camera.render``: one Embree
query of ``rows x cols`` primary rays, the gather of the per-face lit colours and the fog
blend) at 144x256 and 72x128, interleaved over the same poses of an expert flight
(:func:`~guardian_policy.bench.timing.time_calls`); then ``env.step`` with the expert
flying at both resolutions (the pilot's own time excluded), split into RotorPy with the
flight controller, the camera and the rest (collision tests, rewards, info); and the
cost of ``reset`` for a new forest (world, meshes, Embree scene) and for another start
of the same one; and the guardian's control step with the drone preset (forward,
+ VisualBackProp, + the cooperative QP) at both resolutions.

One thread: BLAS is limited to one thread when this module is the first to import
numpy (``python -m``), and embreex casts the rays of a query on the calling thread.
Every rate is given in wall-clock time and in this thread's CPU time
(``cpu_over_wall`` near 1 confirms one thread); on a machine shared with other jobs the
CPU-time figure is the fairer per-core number. Target: at least 50 frames per CPU-second
at 144x256.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402
from typing import Any  # noqa: E402

import torch  # noqa: E402

from guardian_policy.bench.timing import format_table, time_calls, time_expert_steps  # noqa: E402
from guardian_policy.coop.qp_layer import CooperativeQP  # noqa: E402
from guardian_policy.envs.forest.expert import ForestExpert  # noqa: E402
from guardian_policy.envs.forest.forest_target import ForestTargetEnv  # noqa: E402
from guardian_policy.policies import GuardianConfig, GuardianPolicy  # noqa: E402
from guardian_policy.utils.files import write_json  # noqa: E402

RESOLUTIONS = ((144, 256), (72, 128))
TARGET_FPS = 50.0  # frames per CPU-second at 144x256


def _poses(seed: int, n: int) -> list[tuple[Any, Any]]:
    """``n`` camera poses (position, rotation) along an expert flight of forest ``seed``."""
    env = ForestTargetEnv(resolution=(9, 16))
    expert = ForestExpert()
    obs, info = env.reset(seed=seed, options={"start": 0})
    poses = []
    while len(poses) < n:
        poses.append((env.drone.position.copy(), env._cam_rot.copy()))
        obs, _, term, trunc, info = env.step(expert.act(obs, info))
        if term or trunc:
            obs, info = env.reset(seed=seed, options={"start": (len(poses) // 50 + 1) % 4})
    env.close()
    return poses


def bench_frames(seed: int = 0, repeats: int = 7, n_poses: int = 40) -> dict[str, Any]:
    """Camera frames per second at :data:`RESOLUTIONS`, interleaved over the same poses."""
    poses = _poses(seed, n_poses)
    cams, fns = {}, {}
    for rows, cols in RESOLUTIONS:
        env = ForestTargetEnv(resolution=(rows, cols))
        env.reset(seed=seed, options={"start": 0})
        cams[f"{rows}x{cols}"] = env.camera
    for name, cam in cams.items():
        state = {"i": 0}

        def frame(cam=cam, state=state) -> None:
            p, r = poses[state["i"] % len(poses)]
            state["i"] += 1
            cam.render(p, r)

        fns[name] = frame
    wall = time_calls(fns, repeats=repeats, min_time=0.1)
    out = {}
    for name, fn in fns.items():
        n = 3 * len(poses)
        c0, t0 = time.thread_time(), time.perf_counter()
        for _ in range(n):
            fn()
        cpu, el = (time.thread_time() - c0) / n, (time.perf_counter() - t0) / n
        out[name] = {"frame_ms": 1e3 * wall[name], "frames_per_s": 1.0 / wall[name],
                     "frame_cpu_ms": 1e3 * cpu, "frames_per_cpu_s": 1.0 / cpu,
                     "cpu_over_wall": cpu / el, "rays": cams[name].rows * cams[name].cols,
                     "faces": int(cams[name]._lit.shape[1] - 1)}
    return out


def bench_steps(resolution: tuple[int, int], steps: int = 300, seed: int = 0,
                resets: int = 3) -> dict[str, Any]:
    """``env.step`` rate with the expert flying at ``resolution``; reset costs."""
    if steps < 1 or resets < 1:
        raise ValueError(f"steps and resets must be positive. Got steps={steps}, "
                         f"resets={resets}.")
    env = ForestTargetEnv(resolution=resolution)
    expert = ForestExpert()
    env.reset(seed=seed + 1000)  # first reset excluded (imports, first Embree device)
    t0 = time.perf_counter()
    for k in range(resets):
        env.reset(seed=seed + 1001 + k, options={"start": 0})
    reset_new_ms = (time.perf_counter() - t0) / resets * 1e3
    t0 = time.perf_counter()
    for k in range(resets):
        env.reset(seed=seed + 1000 + resets, options={"start": (k + 1) % 4})
    reset_same_ms = (time.perf_counter() - t0) / resets * 1e3

    obs, info = env.reset(seed=seed, options={"start": 0})
    expert.reset(seed)

    def next_episode(k: int):
        # the four start points in turn, a new forest every four flights
        reset = env.reset(seed=seed + k // 4, options={"start": k % 4})
        expert.reset(seed)
        return reset

    t = time_expert_steps(env, expert, obs, info, steps, ("dynamics", "camera"), next_episode)
    n, t_step, cpu_step = t["steps"], t["wall_s"], t["cpu_s"]
    env.close()
    step_ms = 1e3 * t_step / n
    dyn_ms, cam_ms = 1e3 * t["dynamics"] / n, 1e3 * t["camera"] / n
    return {
        "resolution": f"{resolution[0]}x{resolution[1]}", "steps": n, "episodes": t["episodes"],
        "steps_per_s": 1e3 / step_ms, "steps_per_cpu_s": n / cpu_step, "step_ms": step_ms,
        "dynamics_ms": dyn_ms, "camera_ms": cam_ms, "rest_ms": step_ms - dyn_ms - cam_ms,
        "rotorpy_steps_per_step": env.n_sub, "control_rate_hz": 1.0 / env.dt,
        "reset_new_forest_ms": reset_new_ms, "reset_same_forest_ms": reset_same_ms,
    }


def bench_control_step(repeats: int) -> dict[str, dict[str, float]]:
    """The guardian's control step with the drone preset at both resolutions, side by side:
    conv forward alone, forward + VisualBackProp, and forward + VBP + the cooperative QP
    (model-free, 4 commands), one flight (batch 1), one thread."""
    torch.set_num_threads(1)
    qp = CooperativeQP(10, Q_h=torch.ones(4), Q_G=50 * torch.ones(4), u_min=-torch.ones(4), u_max=torch.ones(4))
    fns, keys = {}, []
    for rows, cols in RESOLUTIONS:
        cfg = GuardianConfig(preset="drone", image_shape=(3, rows, cols), action_dim=4,
                             action_low=[-1.0] * 4, action_high=[1.0] * 4)
        torch.manual_seed(0)
        plain = GuardianPolicy(cfg, write_saliency=False).eval()
        vbp = GuardianPolicy(cfg, write_saliency=True).eval()
        vbp.load_state_dict(plain.state_dict())
        obs = torch.rand(1, 1, 3, rows, cols)
        u_R, one = torch.zeros(1, 4), torch.ones(1)
        k = f"{rows}x{cols}"
        keys.append(k)

        @torch.no_grad()
        def forward(p=plain, o=obs):
            return p.run(o)

        @torch.no_grad()
        def saliency(p=vbp, o=obs):
            return p.run(o)

        @torch.no_grad()
        def control(p=vbp, o=obs, u=u_R, i=one):
            return qp(u, p.run(o)[0][:, 0], i)

        fns |= {f"{k} forward": forward, f"{k} forward+VBP": saliency, f"{k} forward+VBP+QP": control}
    t = time_calls(fns, repeats=repeats)
    return {k: {"forward_ms": 1e3 * t[f"{k} forward"], "forward_vbp_ms": 1e3 * t[f"{k} forward+VBP"],
                "control_step_ms": 1e3 * t[f"{k} forward+VBP+QP"]} for k in keys}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the ForestTarget benchmark, print tables, return the figures."""
    ap = argparse.ArgumentParser(prog="guardian-policy bench forest", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=300, help="env steps to time per resolution")
    ap.add_argument("--seed", type=int, default=0, help="forest seed")
    ap.add_argument("--repeats", type=int, default=7, help="interleaved frame repeats")
    ap.add_argument("--json", default=None, help="also write the figures to this file")
    args = ap.parse_args(argv)
    frames = bench_frames(args.seed, args.repeats)
    steps = [bench_steps(r, args.steps, args.seed) for r in RESOLUTIONS]
    big, small = (f"{r}x{c}" for r, c in RESOLUTIONS)
    rows = [{"resolution": k, **{m: (f"{v:.2f}" if isinstance(v, float) else v)
                                 for m, v in f.items()}} for k, f in frames.items()]
    print("ForestTarget-v0 camera (1 thread)")
    print(format_table(rows, ["resolution", "rays", "faces", "frame_ms", "frames_per_s",
                              "frame_cpu_ms", "frames_per_cpu_s", "cpu_over_wall"]))
    srows = [{k: (f"{v:.2f}" if isinstance(v, float) else v) for k, v in s.items()}
             for s in steps]
    print("\nForestTarget-v0 env.step with the expert flying (10 Hz control, RotorPy 50 Hz)")
    print(format_table(srows, ["resolution", "steps_per_s", "steps_per_cpu_s", "step_ms",
                               "dynamics_ms", "camera_ms", "rest_ms", "reset_new_forest_ms",
                               "reset_same_forest_ms"]))
    control = bench_control_step(args.repeats)
    crow = [{"resolution": k, **{m: f"{v:.2f}" for m, v in f.items()}} for k, f in control.items()]
    print("\nGuardian control step, drone preset, batch 1, 1 thread (forward / + VBP / + VBP + QP)")
    print(format_table(crow, ["resolution", "forward_ms", "forward_vbp_ms", "control_step_ms"]))
    ratio = frames[small]["frames_per_cpu_s"] / frames[big]["frames_per_cpu_s"]
    met = frames[big]["frames_per_cpu_s"] >= TARGET_FPS
    print(f"\n{small} renders {ratio:.2f}x as many frames as {big}; target >= "
          f"{TARGET_FPS:.0f} frames per CPU-second at {big}: {'met' if met else 'NOT met'}")
    result = {"frames": frames, "steps": steps, "control_step": control, "small_over_big_frames": ratio,
              "target_frames_per_cpu_s": TARGET_FPS, "target_met": met}
    if args.json:
        write_json(args.json, result)
    return result


if __name__ == "__main__":
    main()
