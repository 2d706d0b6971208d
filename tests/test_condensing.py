"""Condensed prediction matrices against step-by-step simulation; model identification."""

import pytest
import torch

from guardian_policy.coop import (
    double_integrator,
    fit_linear_model,
    fixed_wing_model,
    prediction_matrices,
    simulate,
)


def test_condensed_matches_simulation_batched():
    g = torch.Generator().manual_seed(0)
    B, n, m, p, H = 3, 4, 2, 3, 7
    A = torch.randn(B, n, n, generator=g, dtype=torch.float64) * 0.5
    Bm = torch.randn(n, m, generator=g, dtype=torch.float64)
    C = torch.randn(p, n, generator=g, dtype=torch.float64)
    x0 = torch.randn(B, n, generator=g, dtype=torch.float64)
    U = torch.randn(B, H, m, generator=g, dtype=torch.float64)
    Phi, Gamma = prediction_matrices(A, Bm, C, H)
    assert Phi.shape == (B, H * p, n) and Gamma.shape == (B, H * p, H * m)
    Y = (Phi @ x0.unsqueeze(-1) + Gamma @ U.reshape(B, -1, 1)).reshape(B, H, p)
    Y_sim = torch.stack([simulate(A[b], Bm, C, x0[b], U[b]) for b in range(B)])
    torch.testing.assert_close(Y, Y_sim)


def test_double_integrator_and_identification():
    mdl = double_integrator(0.1, 2)
    assert (mdl.n, mdl.m, mdl.p) == (4, 2, 2)
    # one step of constant acceleration 1 from rest: p = dt^2 / 2, v = dt
    x1 = mdl.A @ torch.zeros(4, dtype=torch.float64) + mdl.B @ torch.tensor([1.0, 0.0],
                                                                             dtype=torch.float64)
    torch.testing.assert_close(x1, torch.tensor([0.005, 0.0, 0.1, 0.0], dtype=torch.float64))
    g = torch.Generator().manual_seed(1)
    x = torch.randn(50, 4, generator=g, dtype=torch.float64)
    u = torch.randn(50, 2, generator=g, dtype=torch.float64)
    fit = fit_linear_model(x, u, x @ mdl.A.T + u @ mdl.B.T, x @ mdl.C.T, dt=0.1)
    for a, b in ((fit.A, mdl.A), (fit.B, mdl.B), (fit.C, mdl.C)):
        torch.testing.assert_close(a, b)


def test_bad_arguments_and_hooks():
    with pytest.raises(ValueError, match="horizon"):
        prediction_matrices(torch.eye(2), torch.ones(2, 1), torch.ones(1, 2), 0)
    with pytest.raises(ValueError, match="dt"):
        double_integrator(0.0)
    with pytest.raises(ValueError, match="dt must be 0.05"):
        fixed_wing_model(0.1)


def test_identified_fixed_wing_model_predicts_a_fresh_flight():
    """The shipped model against JSBSim on a flight it was not fitted on."""
    from guardian_policy.coop import CooperativeQP
    from guardian_policy.sysid.fixed_wing import FIRST_SEED, log_transitions, validate

    model = fixed_wing_model(0.05)
    assert model.A.shape == (4, 4) and model.B.shape == (4, 2) and model.C.shape == (2, 4)
    fresh = log_transitions([FIRST_SEED + 99], env_kwargs={"flight_distance": 1500.0})
    report = validate(model, fresh["episodes"])
    assert min(report["one_step_r2"].values()) > 0.9
    assert report["rmse_over_10_steps"]["height_m"] < 5.0
    # and the QP built on it keeps the predicted bank and height inside their bounds
    qp = CooperativeQP.from_model(model, 10, Q_h=torch.ones(2), Q_G=torch.ones(2),
                                  u_min=-torch.ones(2), u_max=torch.ones(2),
                                  y_min=torch.tensor([-1.0, 20.0]), y_max=torch.tensor([1.0, 200.0]))
    x0 = torch.as_tensor(fresh["x"][:1])
    out = qp(torch.tensor([[1.0, -1.0]]), torch.zeros(1, 2), torch.zeros(1), x0.double(), return_status=True)
    assert torch.isfinite(out.action).all() and float(out.status.output_violation[0]) < 1e-6
