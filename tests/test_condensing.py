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
    with pytest.raises(NotImplementedError, match="CanyonRun"):
        fixed_wing_model(0.05)
