"""examples/point_maze: a gymnasium-robotics task through the public API.

The example lives outside the package: gymnasium-robotics' PointMaze (the medium maze) seen
from above by a small MuJoCo camera, a planning expert on the maze's map, the peers' pilots
and a script that flies pilots or guardians alone. These tests check the env against
gymnasium's checker and against gymnasium-robotics' own geometry and renderer, the planner
against a brute-force shortest path, the outcomes, the EnvSpec registration, and that the
example imports only public names.
"""

from __future__ import annotations

import itertools
import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from public_api import private_imports

from guardian_policy.envs import env_spec
from guardian_policy.pilots import PEER_PILOTS, make_expert, make_pilot

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "point_maze"
pytest.importorskip("gymnasium_robotics")
if str(EXAMPLE) not in sys.path:
    sys.path.insert(0, str(EXAMPLE))

import fly_maze  # noqa: E402
import point_maze_camera as maze  # noqa: E402
from maze_expert import MazeExpert, cell_centre, cell_of, route  # noqa: E402

FREE = [(r, c) for r, row in enumerate(maze.MAZE_MAP) for c, v in enumerate(row) if v == 0]


@pytest.fixture(scope="module")
def env():
    e = maze.PointMazeCameraEnv()
    yield e
    e.close()


# ---------------------------------------------------------------- the env


def test_the_env_passes_gymnasiums_checker(env):
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=3)
    assert obs["image"].shape == (3, 64, 64) and obs["image"].dtype == np.float32
    assert 0.0 <= obs["image"].min() and obs["image"].max() <= 1.0
    assert obs["state"].shape == (4,)
    np.testing.assert_allclose(obs["state"][:2], info["position"], atol=1e-6)
    assert env.dt == pytest.approx(0.05) and len(env.fov_deg) == 2


def test_bad_arguments_are_named(env):
    with pytest.raises(ValueError, match="max_steps must be a positive integer"):
        maze.PointMazeCameraEnv(max_steps=0)
    with pytest.raises(ValueError, match="render_mode must be None or 'rgb_array'"):
        maze.PointMazeCameraEnv(render_mode="human")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(2,\)"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="action must be finite"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="may hold 'goal_cell' and 'reset_cell' only"):
        env.reset(seed=0, options={"goal": (1, 1)})
    with pytest.raises(ValueError, match=r"options\['goal_cell'\] must be a free"):
        env.reset(seed=0, options={"goal_cell": (0, 0)})
    for bad in [(1,), (1.5, 1), (9, 1)]:  # a wrong shape, not integers, off the map
        with pytest.raises(ValueError, match=r"options\['reset_cell'\] must be a free"):
            env.reset(seed=0, options={"reset_cell": bad})


def test_cells_agree_with_gymnasium_robotics_own_geometry(env):
    # the env's maze object is gymnasium-robotics': its conversions are the reference
    ref = env.maze_env.maze
    for cell in FREE:
        np.testing.assert_allclose(cell_centre(maze.MAZE_MAP, cell), ref.cell_rowcol_to_xy(np.array(cell)))
        xy = cell_centre(maze.MAZE_MAP, cell) + np.array([0.3, -0.4])
        assert cell_of(maze.MAZE_MAP, xy) == tuple(int(v) for v in ref.cell_xy_to_rowcol(xy))


def test_reset_options_place_goal_and_ball_in_the_named_cells(env):
    for goal, start in [((1, 1), (6, 6)), ((4, 4), (1, 5))]:
        _, info = env.reset(seed=5, options={"goal_cell": goal, "reset_cell": start})
        assert info["goal_cell"] == goal and info["ball_cell"] == start
        # gymnasium-robotics' jitter: at most 0.25 m from the cell's centre on each axis
        assert np.abs(info["goal"] - cell_centre(maze.MAZE_MAP, goal)).max() <= 0.25 + 1e-9


def _pixels(img: np.ndarray, colour: str) -> np.ndarray:
    r, g, b = (img[k].astype(float) for k in range(3))
    mask = (r > g + 0.25) & (r > b + 0.25) if colour == "red" else (g > r + 0.15) & (g > b + 0.15)
    ys, xs = np.nonzero(mask)
    return np.array([xs.mean() + 0.5, ys.mean() + 0.5]) / img.shape[1]


def test_the_gaze_targets_are_where_mujoco_draws_ball_and_goal(env):
    # MuJoCo's renderer is the independent reference: the goal's red disc and the ball's
    # green one sit where the env's normalized gaze targets say (within 1.5 pixels)
    for seed in range(4):
        obs, info = env.reset(seed=seed)
        targets = info["gaze_targets"]
        assert set(targets) == set(maze.GAZE_KEYS)
        np.testing.assert_allclose(_pixels(obs["image"], "red"), targets["waypoint"], atol=1.5 / 64)
        np.testing.assert_allclose(_pixels(obs["image"], "green"), targets["threat"], atol=1.5 / 64)


def test_touching_a_wall_ends_the_episode_as_a_crash(env):
    obs, info = env.reset(seed=0, options={"goal_cell": (6, 6), "reset_cell": (1, 1)})
    # full force north: the top wall of cell (1, 1) is 0.5 m away (+- 0.25 of jitter)
    for _ in range(40):
        obs, reward, terminated, truncated, info = env.step(np.array([0.0, 1.0], np.float32))
        if terminated:
            break
    assert terminated and info["crash"] and not info["success"] and info["contacts"] > 0
    assert reward == -1.0
    # the geometry agrees: the ball (radius 0.1) touches the wall row's lower face, y = 3.0
    assert info["position"][1] + 0.1 == pytest.approx(3.0, abs=0.02)


def test_reaching_the_goal_is_a_success(env):
    expert = MazeExpert()
    expert.reset(0)
    obs, info = env.reset(seed=1, options={"goal_cell": (1, 2), "reset_cell": (1, 1)})
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(expert.act(obs, info))
        total += reward
        done = terminated or truncated
    assert info["success"] and not info["crash"] and not info["timeout"] and total == 1.0
    assert np.linalg.norm(info["position"] - info["goal"]) <= maze.GOAL_RADIUS


def test_an_episode_times_out_after_max_steps():
    env = maze.PointMazeCameraEnv(max_steps=3)
    env.reset(seed=0, options={"goal_cell": (6, 6), "reset_cell": (1, 1)})
    for _ in range(3):
        _, _, terminated, truncated, info = env.step(np.zeros(2, np.float32))
    env.close()
    assert truncated and not terminated and info["timeout"] and info["steps"] == 3


# ---------------------------------------------------------------- the planner and the expert


def _brute_force_distances() -> dict[tuple, dict[tuple, int]]:
    """All-pairs shortest route lengths (in steps) by Floyd-Warshall over the free cells."""
    inf = 10**6
    d = {a: {b: (0 if a == b else (1 if abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1 else inf)) for b in FREE}
         for a in FREE}
    for k, i, j in itertools.product(FREE, FREE, FREE):
        if d[i][k] + d[k][j] < d[i][j]:
            d[i][j] = d[i][k] + d[k][j]
    return d


def test_route_is_a_shortest_path_of_adjacent_free_cells():
    d = _brute_force_distances()
    for a, b in itertools.product(FREE, FREE):
        cells = route(maze.MAZE_MAP, a, b)
        assert cells[0] == a and cells[-1] == b and len(cells) - 1 == d[a][b]
        for p, q in zip(cells[:-1], cells[1:], strict=True):
            assert abs(p[0] - q[0]) + abs(p[1] - q[1]) == 1 and maze.MAZE_MAP[q[0]][q[1]] == 0
    with pytest.raises(ValueError, match="start cell"):
        route(maze.MAZE_MAP, (0, 0), (1, 1))
    with pytest.raises(ValueError, match="no route"):
        route(((0, 1, 0),), (0, 0), (0, 2))


def test_expert_reaches_the_goal_without_touching_a_wall(env):
    # a closed-loop statistic: 60 of 60 on the tuning seeds here (README); 8 seeds of the
    # tuning range must all succeed
    expert = MazeExpert()
    for seed in range(10000, 10008):
        obs, info = env.reset(seed=seed)
        expert.reset(seed)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(expert.act(obs, info))
            done = terminated or truncated
        assert info["success"], (seed, info["position"], info["goal"])
    with pytest.raises(ValueError, match="MazeExpert max_speed must be a positive finite number"):
        MazeExpert(max_speed=0.0)


# ---------------------------------------------------------------- the registration


def test_the_env_spec_and_pilots_are_registered():
    spec = env_spec(maze.ENV_ID)
    assert spec is maze.SPEC and spec.image_key == "image" and spec.gaze_targets == maze.GAZE_KEYS
    assert spec.default_control_rate == pytest.approx(20.0)
    with pytest.raises(ValueError, match="overlap PointMazeCamera's validation seeds"):
        spec.check_seeds(range(21000, 21010), "evaluation")
    spec.check_seeds(range(0, 300), "evaluation")
    env = gym.make(maze.ENV_ID)
    assert isinstance(make_expert(env), MazeExpert)
    assert make_pilot("peer_noisy", env).eps == 0.3
    assert make_pilot("peer_laggy", env).p_repeat == 0.85
    assert make_pilot("peer_noisy", env, eps=0.1).eps == 0.1  # a caller's keyword wins
    pilot = make_pilot("veteran", env)
    obs, info = env.reset(seed=0)
    pilot.reset(0)
    action = pilot.act(obs, info)
    assert action.shape == (2,) and np.isfinite(action).all()
    env.close()
    assert maze.episode_fields({"success": True, "timeout": False, "goal_cell": (1, 2)}) == {
        "success": True, "timeout": False, "goal_cell": [1, 2]}


def test_fly_maze_tables_outcomes_with_wilson_intervals():
    records = [{"outcome": "success", "steps": 40}, {"outcome": "success", "steps": 60},
               {"outcome": "crash", "steps": 5}, {"outcome": "timeout", "steps": 200}]
    row = fly_maze.summarize("p", records, dt=0.05)
    assert row["success"][0] == 0.5 and row["crash"][0] == 0.25
    assert row["time_to_goal_s"] == pytest.approx(2.5)
    # Wilson at 2 of 4: centre (0.5 + z^2/8) / (1 + z^2/4) = 0.5, half-width 0.3802
    assert row["success"][1:] == pytest.approx((0.1500, 0.8500), abs=1e-4)
    assert "| p | 4 | 50.0 [15.0, 85.0]" in fly_maze.table([row])
    with pytest.raises(ValueError, match="validation seeds must lie in 21000..21199"):
        fly_maze.check_seeds(range(21190, 21210))
    with pytest.raises(ValueError, match="overlap PointMazeCamera's expert demonstration"):
        fly_maze.check_seeds(range(20000, 20005))


def test_the_example_imports_only_the_public_api():
    files = sorted(EXAMPLE.glob("*.py"))
    assert {f.name for f in files} >= {"point_maze_camera.py", "maze_expert.py", "fly_maze.py"}
    found = {f.name: private_imports(f.read_text()) for f in files}
    assert all(not v for v in found.values()), found


# ---------------------------------------------------------------- recipes, guardian, experiment

RECIPES = EXAMPLE / "recipes"
SHIPPED_GUARDIAN = EXAMPLE / "guardian_maze_cfc"
SHIPPED_PILOT_MODEL = EXAMPLE / "maze_pilot_veteran"


def _within(seeds: range, use: str) -> bool:
    first, last = next((a, b) for a, b, u in maze.SPEC.reserved_seeds if u == use)
    return first <= seeds.start and seeds.stop - 1 <= last


def test_the_recipes_use_the_envspecs_seeds_and_one_architecture():
    from guardian_policy.experiment.config import ExperimentConfig
    from guardian_policy.recording.record import parse_config as parse_record
    from guardian_policy.training.config import parse_config as parse_train
    from guardian_policy.training.dagger import parse_config as parse_dagger
    from guardian_policy.training.dagger import plan
    from guardian_policy.utils.recipes import parse_recipe

    rec = parse_record([str(RECIPES / "record_maze_expert.yaml")])
    assert rec.env.id == f"point_maze_camera:{maze.ENV_ID}" and rec.pilot.name == "expert"
    assert tuple(rec.env.state_names) == maze.STATE_KEYS and rec.env.fps == 20
    assert _within(range(rec.seed, rec.seed + rec.episodes), "expert demonstration")
    dagger = parse_dagger([str(RECIPES / "dagger_maze.yaml")])
    train = dagger.train
    assert train.data.root == rec.dataset.root and tuple(train.policy.image_shape) == maze.IMAGE_SHAPE
    assert train.eval.metric == "success_rate"
    assert _within(range(train.eval.first_seed, train.eval.first_seed + train.eval.episodes), "validation")
    for r in plan(dagger)[1:]:
        assert _within(range(r.record.seed, r.record.seed + r.record.episodes), "DAgger")
        # the learner flies whole episodes and the expert labels every frame
        assert r.record.augment.mode == "policy" and r.record.augment.min_steps >= maze.MAX_STEPS

    pilot = parse_record([str(RECIPES / "record_maze_pilot.yaml")])
    assert pilot.pilot.name == "profile" and not pilot.augment.enabled
    assert _within(range(pilot.seed, pilot.seed + pilot.episodes), "pilot demonstration")
    f_r = parse_train([str(RECIPES / "pilot_imitation_maze.yaml")])
    assert f_r.data.root == pilot.dataset.root
    # f_R is the guardian's architecture, so their saliency maps compare
    assert f_r.policy == train.policy

    exp = parse_recipe(ExperimentConfig, [str(RECIPES / "experiment_maze.yaml")])
    assert exp.env_id == rec.env.id and set(PEER_PILOTS) <= set(exp.profiles)
    assert pilot.pilot.profile in exp.profiles
    maze.SPEC.check_seeds(range(exp.seeds[0], exp.seeds[-1] + 1), "experiment")
    maze.SPEC.check_seeds(range(exp.tuning.first_seed, exp.tuning.first_seed + exp.tuning.rounds), "tuning")
    table = json.loads((EXAMPLE.parents[1] / exp.tuning_table).read_text())
    chosen, g = table["chosen"], exp.gating
    assert (g.d_f, g.d_f_saliency, g.blend_alpha) == (chosen["d_f"], chosen["d_f_saliency"], chosen["blend_alpha"])
    assert g.random_rate == pytest.approx(chosen["random_rate"], abs=5e-5)
    for grid in table["grids"].values():
        values = [row["value"] for row in grid["rows"]]
        assert values == getattr(exp.tuning, grid["parameter"]), grid["parameter"]


def test_the_shipped_guardian_reaches_the_first_held_out_goals():
    """Closed loop, compared statistically (an episode is chaotic across CPUs): the shipped
    guardian reached the goal in 91.7 % of seeds 0..299 alone (README; 11 of seeds 0..11
    here); at that rate 8 or more of 12 succeed with probability 0.998."""
    import torch

    from guardian_policy.pilots import NetworkPilot, fly
    from guardian_policy.policies import GuardianPolicy

    torch.set_num_threads(1)
    policy = GuardianPolicy.from_pretrained(str(SHIPPED_GUARDIAN), write_saliency=False).eval()
    assert tuple(policy.config.image_shape) == maze.IMAGE_SHAPE
    assert (SHIPPED_GUARDIAN / "model.safetensors").stat().st_size < 2_000_000
    pilot = NetworkPilot(policy, dt=1.0 / policy.config.fps)
    env = gym.make(maze.ENV_ID)
    with torch.no_grad():
        records = [fly(pilot, env, seed)[0] for seed in range(12)]
    env.close()
    assert sum(r["success"] for r in records) >= 8, records


def test_the_experiment_flies_the_shipped_guardian_and_pilot_model_from_outside_the_package(tmp_path, monkeypatch):
    """``guardian-policy experiment`` on the example's recipe at test size: the peers' laggy
    pilot, f_R's saliency gating and the blend, every record carrying the env's own fields."""
    from guardian_policy.experiment.run import main as experiment_main

    monkeypatch.setenv("GUARDIAN_POLICY_ENV_MODULES", "point_maze_camera")
    monkeypatch.chdir(EXAMPLE.parents[1])  # the recipe's policy folders are relative to the repository
    out = tmp_path / "run"
    assert experiment_main([str(RECIPES / "experiment_maze.yaml"), f"--out={out}", "--rounds=2",
                            "--paper_rounds=2", "--profiles=[peer_laggy]", "--sweep.d_f=[]",
                            "--conditions=[pilot_alone,attention_gated_saliency,linear_blend]",
                            "--workers=1", "--progress=false", "--plots=false"]) == 0
    records = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert sorted((r["condition"], r["seed"]) for r in records) == sorted(
        (c, s) for c in ("pilot_alone", "attention_gated_saliency", "linear_blend") for s in (0, 1))
    assert all({"success", "timeout", "goal_cell"} <= set(r) and r["profile"] == "peer_laggy" for r in records)
    results = json.loads((out / "results.json").read_text())
    assert 0.0 <= results["conditions"]["linear_blend"]["success_rate"] <= 1.0
    assert results["conditions"]["pilot_alone"]["intervention_rate"] == 0.0


def test_bench_env_times_a_users_env_with_its_experts_flying(monkeypatch, capsys):
    from guardian_policy.bench.env import bench_registered
    from guardian_policy.bench.env import main as bench_main

    monkeypatch.setenv("GUARDIAN_POLICY_ENV_MODULES", "point_maze_camera")
    env_id = f"point_maze_camera:{maze.ENV_ID}"
    res = bench_registered(env_id, steps=80, resets=2)
    # the expert's episodes last 2-5 s (40-100 steps): 80 steps end at least one on most seeds
    assert res["steps"] == 80 and res["episodes"] >= 1
    assert res["steps_per_s"] == pytest.approx(1e6 / res["step_us"])
    assert res["steps_per_cpu_s"] > 0 and res["reset_ms"] > 0
    out = bench_main([env_id, "--steps", "20", "--resets", "1"])
    assert out["steps"] == 20 and "its EnvSpec's expert flying" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        bench_main([env_id, "--batch", "8"])
    assert "--batch is CanyonRun's" in capsys.readouterr().err
    monkeypatch.delenv("GUARDIAN_POLICY_ENV_MODULES")
    with pytest.raises(ValueError, match="point_maze_camera"):
        bench_registered(env_id, steps=5)


def test_render_draws_the_observations_view_larger():
    env = maze.PointMazeCameraEnv(render_mode="rgb_array")
    obs, info = env.reset(seed=2)
    frame = env.render()
    env.close()
    assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8
    big = np.transpose(frame, (2, 0, 1)).astype(np.float32) / 255.0
    # the same camera at 4x the pixels: the goal's disc where the observation has it
    np.testing.assert_allclose(_pixels(big, "red"), _pixels(obs["image"], "red"), atol=1.5 / 64)
    assert maze.PointMazeCameraEnv().render() is None
