"""The identified ForestTarget quadrotor model: structure, fresh flights, the QP on it."""

import pytest
import torch

from guardian_policy.coop import CooperativeQP, quadrotor_velocity_model, simulate
from guardian_policy.sysid.quadrotor import (
    FIRST_SEED,
    INTEGRATORS,
    STATE_NAMES,
    frozen_frame_states,
    log_flights,
    quadrotor_state,
    validate,
)


def test_model_structure_and_dt():
    model = quadrotor_velocity_model(0.1)
    assert (model.n, model.m, model.p, model.dt) == (9, 4, 3, 0.1)
    torch.testing.assert_close(model.C, torch.eye(9, dtype=torch.float64)[:3], atol=1e-9, rtol=0)
    # offsets, height and yaw offset only integrate; everything else decays
    eye = torch.eye(9, dtype=torch.float64)
    torch.testing.assert_close(model.A[:, INTEGRATORS], eye[:, INTEGRATORS])
    mags = torch.linalg.eigvals(model.A).abs().sort().values
    assert bool((mags[:-4] < 0.95).all()) and torch.allclose(mags[-4:], torch.ones(4, dtype=torch.float64))
    # a held full-forward command reaches about the commanded 3 m/s
    x = torch.zeros(1, 9, dtype=torch.float64)
    y = simulate(model.A[None], model.B[None], eye[None], x, torch.tensor([[[1.0, 0, 0, 0]] * 30],
                 dtype=torch.float64))[0]
    assert 2.5 < float(y[-1, 3]) < 3.5 and abs(float(y[-1, 4])) < 0.3
    with pytest.raises(ValueError, match="dt must be 0.1"):
        quadrotor_velocity_model(0.05)


@pytest.fixture(scope="module")
def fresh_flights():
    """Two RotorPy flights under random commands on seeds nothing was fitted on (~2 s)."""
    return log_flights([FIRST_SEED + 98, FIRST_SEED + 99])["flights"]


def test_identified_model_predicts_fresh_flights(fresh_flights):
    report = validate(quadrotor_velocity_model(), fresh_flights)
    r2, rmse = report["one_step_r2"], report["rmse_over_10_steps"]
    # measured on these flights: >= 0.97 (offsets .. yaw), 0.84 roll, 0.95 pitch
    assert min(r2[k] for k in STATE_NAMES[:7]) > 0.93, r2
    assert r2["roll_rad"] > 0.7 and r2["pitch_rad"] > 0.85, r2
    # 1 s open loop, measured 0.07 m forward, 0.05 m right, 0.09 m height
    assert rmse["forward_m"] < 0.15 and rmse["right_m"] < 0.15 and rmse["height_m"] < 0.2, rmse


def test_x0_from_an_observation_is_the_frozen_frame_state():
    import gymnasium as gym
    import numpy as np

    import guardian_policy.envs  # noqa: F401

    env = gym.make("guardian_policy/ForestTarget-v0", resolution=(2, 2))
    obs, info = env.reset(seed=FIRST_SEED + 97)
    for _ in range(8):  # forward, right, up and turning right
        obs, *_, info = env.step(np.array([0.8, 0.6, 0.3, 0.5], dtype=np.float32))
    env.close()
    flight = {k: info[k][None] for k in ("position", "velocity", "attitude")}
    x0 = quadrotor_state(obs)
    np.testing.assert_allclose(x0, frozen_frame_states(flight, 0, 0)[0], atol=1e-5)
    assert x0[3] > 0.5 and x0[4] > 0.3 and x0[5] > 0.1 and x0[7] > 0.0 and x0[8] < 0.0


def test_qp_on_the_model_keeps_the_predicted_outputs_inside_the_bounds():
    model = quadrotor_velocity_model()
    # flying forward at 1 m/s, drifting right, 2 m up; a tree 1.5 m ahead, a 2 m wide gap,
    # ground and ceiling bounds: the pilot pushes full forward and right
    x0 = torch.tensor([[0.0, 0.0, 2.0, 1.0, 0.2, 0.0, 0.0, 0.0, 0.0]], dtype=torch.float64)
    y_min = torch.tensor([-10.0, -1.0, 1.0], dtype=torch.float64)
    y_max = torch.tensor([1.5, 1.0, 4.0], dtype=torch.float64)
    qp = CooperativeQP.from_model(model, 10, Q_h=torch.ones(4), Q_G=torch.ones(4),
                                  u_min=-torch.ones(4), u_max=torch.ones(4), y_min=y_min, y_max=y_max)
    out = qp(torch.tensor([[1.0, 1.0, 0.0, 0.0]]), torch.zeros(1, 4), torch.zeros(1), x0,
             return_plan=True, return_status=True)
    assert torch.isfinite(out.plan).all() and float(out.plan.abs().max()) <= 1.0 + 1e-9
    assert not bool(out.status.slack_used[0]) and float(out.status.output_violation[0]) < 1e-6
    y = simulate(model.A[None], model.B[None], model.C[None], x0, out.plan.double())[0]  # (H, 3)
    assert bool((y >= y_min - 1e-6).all() and (y <= y_max + 1e-6).all()), y
    assert float(y[:, 0].max()) > 1.4 and float(y[:, 1].max()) > 0.9  # up to the bounds
    assert float(out.action[0, 0]) < 1.0  # the applied command is below the pilot's
