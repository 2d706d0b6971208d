"""CooperativeQP against closed forms, an independent solver (quadprog) and finite differences."""

import numpy as np
import pytest
import qpsolvers
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from guardian_policy.coop import CooperativeQP, batch_qp, double_integrator, qp_core, simulate
from guardian_policy.coop.qp_layer import PATH_NAMES

H, M, DT = 6, 2, 0.1
MODEL = double_integrator(DT, 2)


def _spd(rng, m, low=0.5):
    S = rng.normal(size=(m, m))
    return S @ S.T + low * np.eye(m)


def _np_condensed(A, B, C, horizon):
    """Prediction matrices by explicit powers (independent of guardian_policy.condensing)."""
    n, m = B.shape
    p = C.shape[0]
    Phi = np.vstack([C @ np.linalg.matrix_power(A, i + 1) for i in range(horizon)])
    Gam = np.zeros((horizon * p, horizon * m))
    for i in range(horizon):
        for j in range(i + 1):
            Gam[i * p:(i + 1) * p, j * m:(j + 1) * m] = C @ np.linalg.matrix_power(A, i - j) @ B
    return Phi, Gam


def _reference(uR, uG, I, Qh, QG, umin, umax, x0=None, ymin=None, ymax=None):
    """The hard QP of one element solved by quadprog through qpsolvers."""
    W = Qh + I * QG
    P = np.kron(np.eye(H), W)
    q = -np.concatenate([Qh @ uR[i] + I * QG @ uG[i] for i in range(H)])
    G = h = None
    if x0 is not None:
        Phi, Gam = _np_condensed(*(t.numpy() for t in (MODEL.A, MODEL.B, MODEL.C)), H)
        f = Phi @ x0
        G = np.vstack([Gam, -Gam])
        h = np.concatenate([np.tile(ymax, H) - f, f - np.tile(ymin, H)])
    x = qpsolvers.solve_qp(P, q, G, h, lb=np.tile(umin, H), ub=np.tile(umax, H),
                           solver="quadprog")
    return None if x is None else x.reshape(H, -1)


def test_closed_form_without_active_constraints():
    rng = np.random.default_rng(0)
    B = 5
    Qh = np.stack([_spd(rng, M) for _ in range(B)])
    QG = np.stack([_spd(rng, M, 0.0) for _ in range(B)])
    uR, uG = rng.uniform(-1, 1, (B, H, M)), rng.uniform(-1, 1, (B, H, M))
    I = rng.uniform(0, 1, B)
    layer = CooperativeQP(H, torch.eye(M), torch.eye(M), -100.0 * torch.ones(M),
                          100.0 * torch.ones(M))
    t = torch.from_numpy
    res = layer(t(uR), t(uG), t(I), Q_h=t(Qh), Q_G=t(QG), return_plan=True)
    for b in range(B):
        W = Qh[b] + I[b] * QG[b]
        expect = np.linalg.solve(W, (Qh[b] @ uR[b].T + I[b] * QG[b] @ uG[b].T)).T
        np.testing.assert_allclose(res.plan[b].numpy(), expect, atol=1e-10)
    np.testing.assert_allclose(res.action.numpy(), res.plan[:, 0].numpy())


def test_no_intervention_returns_pilot_projected():
    rng = np.random.default_rng(1)
    uR = torch.from_numpy(rng.uniform(-2, 2, (7, M)))
    uG = torch.from_numpy(rng.uniform(-2, 2, (7, M)))
    layer = CooperativeQP(H, torch.tensor([1.0, 3.0]), 5.0 * torch.ones(M), -torch.ones(M),
                          torch.ones(M))
    out = layer(uR, uG, torch.zeros(7))
    torch.testing.assert_close(out, uR.clamp(-1, 1), atol=1e-10, rtol=0)
    # with a model and a pilot that already keeps the outputs in bounds, u_R is untouched
    layer = CooperativeQP.from_model(MODEL, H, 1.0, 5.0, -torch.ones(M), torch.ones(M),
                                     y_min=-10.0, y_max=10.0)
    out = layer(uR.clamp(-1, 1), uG, torch.zeros(7), torch.zeros(7, 4))
    torch.testing.assert_close(out, uR.clamp(-1, 1), atol=1e-10, rtol=0)


def test_large_guardian_weight_follows_guardian():
    rng = np.random.default_rng(2)
    uR = torch.from_numpy(rng.uniform(-1, 1, (4, H, M)))
    uG = torch.from_numpy(rng.uniform(-0.9, 0.9, (4, H, M)))
    layer = CooperativeQP(H, torch.ones(M), 1e6 * torch.ones(M), -torch.ones(M), torch.ones(M))
    plan = layer(uR, uG, torch.ones(4), return_plan=True).plan
    torch.testing.assert_close(plan, uG, atol=1e-5, rtol=0)


def _random_batch(rng, B, feasible):
    """Random model-constrained problems; feasible ones by construction around a plan."""
    umin = -rng.uniform(0.5, 2.0, M)
    umax = rng.uniform(0.5, 2.0, M)
    x0 = rng.uniform(-1, 1, (B, 4))
    U_feas = rng.uniform(umin, umax, (B, H, M))
    Y = simulate(MODEL.A, MODEL.B, MODEL.C, torch.from_numpy(x0), torch.from_numpy(U_feas))
    Y = Y.numpy()
    margin = rng.uniform(0.0, 0.05, (B, 2))
    if feasible:
        ymin, ymax = Y.min(1) - margin, Y.max(1) + margin
    else:  # bounds tighter than the free response can reach: mostly infeasible
        c = Y.mean(1)
        ymin, ymax = c - margin - 0.2, c + margin - 0.2
        x0[:, 2:] += 3.0  # fast initial velocity pushes the outputs out
    uR = rng.uniform(-3, 3, (B, H, M))
    uG = rng.uniform(-3, 3, (B, H, M))
    I = rng.uniform(0, 1, B) * (rng.uniform(size=B) > 0.3)
    return dict(uR=uR, uG=uG, I=I, x0=x0, umin=umin, umax=umax, ymin=ymin, ymax=ymax)


def _layer_for(pb, Qh=1.0, QG=4.0):
    t = torch.from_numpy
    return CooperativeQP.from_model(MODEL, H, Qh, QG, t(pb["umin"]), t(pb["umax"]),
                                    y_min=t(pb["ymin"]), y_max=t(pb["ymax"]))


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1))
def test_random_problems_stay_in_bounds(seed):
    # 10 examples x 2 x 50 problems = 1,000 random problems, half of them infeasible
    rng = np.random.default_rng(seed)
    for feasible in (True, False):
        pb = _random_batch(rng, 50, feasible)
        t = torch.from_numpy
        res = _layer_for(pb)(t(pb["uR"]), t(pb["uG"]), t(pb["I"]), t(pb["x0"]),
                             return_plan=True, return_status=True)
        plan = res.plan.numpy()
        assert np.isfinite(plan).all()
        assert (plan >= pb["umin"]).all() and (plan <= pb["umax"]).all()
        Y = simulate(MODEL.A, MODEL.B, MODEL.C, t(pb["x0"]), res.plan).numpy()
        viol = np.maximum(Y - pb["ymax"][:, None], pb["ymin"][:, None] - Y).clip(min=0).max((1, 2))
        np.testing.assert_allclose(res.status.output_violation.numpy(), viol, atol=1e-9)
        if feasible:
            assert viol.max() <= 1e-6
            assert not res.status.slack_used.any()
        else:
            assert res.status.soft.any()


def test_agrees_with_quadprog():
    rng = np.random.default_rng(3)
    pb = _random_batch(rng, 40, feasible=True)
    Qh, QG = _spd(rng, M), _spd(rng, M, 0.0)
    t = torch.from_numpy
    layer = _layer_for(pb, t(Qh), t(QG))
    plan = layer(t(pb["uR"]), t(pb["uG"]), t(pb["I"]), t(pb["x0"]), return_plan=True).plan
    n_active = 0
    for b in range(40):
        ref = _reference(pb["uR"][b], pb["uG"][b], pb["I"][b], Qh, QG, pb["umin"], pb["umax"],
                         pb["x0"][b], pb["ymin"][b], pb["ymax"][b])
        np.testing.assert_allclose(plan[b].numpy(), ref, atol=1e-6)
        n_active += int(np.isclose(ref, pb["umin"]).any() or np.isclose(ref, pb["umax"]).any())
    assert n_active > 10  # the comparison exercised active constraints


def test_soft_problem_agrees_with_quadprog():
    rng = np.random.default_rng(4)
    pb = _random_batch(rng, 10, feasible=False)
    layer = _layer_for(pb)
    t = torch.from_numpy
    res = layer(t(pb["uR"]), t(pb["uG"]), t(pb["I"]), t(pb["x0"]), return_plan=True,
                return_status=True)
    assert res.status.slack_used.all()
    Phi, Gam = _np_condensed(*(x.numpy() for x in (MODEL.A, MODEL.B, MODEL.C)), H)
    r = H * 2
    w1, w2 = layer.slack_weight, layer.slack_weight_sq
    for b in range(10):
        W = 1.0 * np.eye(M) + pb["I"][b] * 4.0 * np.eye(M)
        P = np.block([[np.kron(np.eye(H), W), np.zeros((H * M, r))],
                      [np.zeros((r, H * M)), w2 * np.eye(r)]])
        q = np.concatenate([-(pb["uR"][b] + 4.0 * pb["I"][b] * pb["uG"][b]).ravel(),
                            w1 * np.ones(r)])
        f = Phi @ pb["x0"][b]
        G = np.block([[Gam, -np.eye(r)], [-Gam, -np.eye(r)]])
        h = np.concatenate([np.tile(pb["ymax"][b], H) - f, f - np.tile(pb["ymin"][b], H)])
        lb = np.concatenate([np.tile(pb["umin"], H), np.zeros(r)])
        ub = np.concatenate([np.tile(pb["umax"], H), np.full(r, np.inf)])
        ref = qpsolvers.solve_qp(P, q, G, h, lb=lb, ub=ub, solver="quadprog")
        np.testing.assert_allclose(res.plan[b].numpy().ravel(), ref[:H * M], atol=1e-6)


def _grad_problem():
    g = torch.Generator().manual_seed(5)
    B = 3
    uR = (torch.rand(B, H, M, generator=g, dtype=torch.float64) * 3 - 1.5)
    uG = (torch.rand(B, M, generator=g, dtype=torch.float64) * 3 - 1.5)
    I = torch.tensor([0.3, 0.7, 0.95], dtype=torch.float64)
    x0 = torch.tensor([[0.2, -0.1, 0.3, -0.2], [0.0, 0.1, -0.4, 0.3], [-0.2, 0.0, 0.4, 0.5]],
                      dtype=torch.float64)
    return uR, uG, I, x0


@pytest.mark.parametrize("y_bound", [0.3, 0.02])  # feasible, then infeasible (soft path)
def test_gradcheck(y_bound):
    layer = CooperativeQP.from_model(MODEL, H, 1.0, 2.0, -torch.ones(M), torch.ones(M),
                                     y_min=-y_bound, y_max=y_bound)
    uR, uG, I, x0 = _grad_problem()
    qh = torch.tensor([1.0, 2.0], dtype=torch.float64)
    S = torch.tensor([[1.0, 0.2], [0.1, 0.8]], dtype=torch.float64)
    inputs = [t.clone().requires_grad_() for t in (uR, uG, I, x0, qh, S)]

    def f(uR, uG, I, x0, qh, S):
        res = layer(uR, uG, I, x0, Q_h=qh, Q_G=S @ S.T, return_plan=True, return_status=True)
        return res.plan

    status = layer(inputs[0], uG, I, x0, return_status=True).status
    assert status.refined.all()  # gradients come from the certified active set
    assert bool(status.soft.any()) == (y_bound < 0.1)
    plan = f(*inputs)
    active = ((plan - 1).abs() < 1e-9) | ((plan + 1).abs() < 1e-9)
    assert active.any() and not active.all()
    if y_bound > 0.1:  # some output bound is active too
        Y = simulate(MODEL.A, MODEL.B, MODEL.C, x0, plan.detach())
        assert ((Y.abs() - y_bound).abs() < 1e-8).any()
    assert torch.autograd.gradcheck(f, inputs, eps=1e-6, atol=1e-6, rtol=1e-4)


def test_dtype_device_and_no_nan_fallback(monkeypatch):
    layer = CooperativeQP(H, 1.0 * torch.ones(M), 1.0, -torch.ones(M), torch.ones(M))
    uR = torch.full((2, M), 3.0)
    out = layer(uR, -uR, torch.ones(2))
    assert out.dtype == torch.float32 and out.device == uR.device
    # ProxQP's answer made unusable: non-diagonal Q_G (no closed form) and refine="never"
    # (no shortcut), so every element goes to the patched solver
    QG = torch.tensor([[1.0, 0.5], [0.5, 1.0]])
    layer = CooperativeQP(H, 1.0 * torch.ones(M), QG, -torch.ones(M), torch.ones(M),
                          refine="never")
    real = batch_qp.solve_batch

    def broken(*args):
        sol = real(*args)
        sol.x[:] = np.nan
        sol.z_box[:] = np.nan
        sol.solved[:] = False
        return sol

    monkeypatch.setattr(batch_qp, "solve_batch", broken)
    res = layer(uR, uR * 0.1, torch.ones(2), return_status=True)
    assert torch.isfinite(res.action).all() and (res.action.abs() <= 1).all()
    assert res.status.fallback.all() and not res.status.solved.any()
    assert (res.status.path == PATH_NAMES.index("fallback")).all()
    torch.testing.assert_close(res.action, torch.ones(2, M))


def test_uncertified_shortcut_falls_back_to_proxqp(monkeypatch):
    rng = np.random.default_rng(6)
    pb = _random_batch(rng, 8, feasible=True)
    t = torch.from_numpy
    args = (t(pb["uR"]), t(pb["uG"]), t(pb["I"]), t(pb["x0"]))
    good = _layer_for(pb)(*args, return_plan=True, return_status=True)
    assert (good.status.path == PATH_NAMES.index("active_set")).sum() >= 6
    real = qp_core.solve_active_set

    def garbage(*a, **k):  # a wrong active set that claims nothing: must not be trusted
        res = real(*a, **k)
        res.point.x[:] += 1.0
        return res._replace(ok=np.zeros_like(res.ok))

    monkeypatch.setattr(qp_core, "solve_active_set", garbage)
    res = _layer_for(pb)(*args, return_plan=True, return_status=True)
    assert (res.status.path == PATH_NAMES.index("proxqp")).all() and res.status.solved.all()
    torch.testing.assert_close(res.plan, good.plan, atol=1e-7, rtol=0)


def test_closed_form_path_is_exact():
    rng = np.random.default_rng(7)
    B = 30
    qh, qg = rng.uniform(0.5, 2.0, M), rng.uniform(0.0, 5.0, M)
    uR, uG = rng.uniform(-3, 3, (B, H, M)), rng.uniform(-3, 3, (B, H, M))
    I = rng.uniform(0, 1, B) * (rng.uniform(size=B) > 0.3)
    t = torch.from_numpy
    layer = CooperativeQP(H, t(qh), t(qg), -torch.ones(M), 0.5 * torch.ones(M))
    general = CooperativeQP(H, t(qh), t(qg), -torch.ones(M), 0.5 * torch.ones(M),
                            refine="never")
    for Bsz in (1, B):  # the control loop and a batch
        args = (t(uR[:Bsz]), t(uG[:Bsz]), t(I[:Bsz]))
        res = layer(*args, return_plan=True, return_status=True)
        assert (res.status.path == PATH_NAMES.index("closed_form")).all()
        assert (general(*args, return_status=True).status.path == PATH_NAMES.index("proxqp")).all()
        torch.testing.assert_close(res.plan, general(*args, return_plan=True).plan,
                                   atol=1e-7, rtol=0)
        for b in range(Bsz):
            ref = _reference(uR[b], uG[b], I[b], np.diag(qh), np.diag(qg), -np.ones(M),
                             0.5 * np.ones(M))
            np.testing.assert_allclose(res.plan[b].numpy(), ref, atol=1e-9)
    inputs = [x.clone().requires_grad_() for x in (t(uR[:3]), t(uG[:3]), t(I[:3] * 0.9 + 0.05))]
    assert torch.autograd.gradcheck(lambda *a: layer(*a, return_plan=True).plan, inputs,
                                    eps=1e-6, atol=1e-6, rtol=1e-4)


def test_all_paths_agree_with_quadprog():
    """Batch without gradients (shortcut), with gradients (shortcut + backward), B = 1 on
    the persistent ProxQP problem, and refine="never" (ProxQP for all)."""
    rng = np.random.default_rng(8)
    pb = _random_batch(rng, 24, feasible=True)
    Qh, QG = _spd(rng, M), _spd(rng, M, 0.0)
    t = torch.from_numpy
    refs = [_reference(pb["uR"][b], pb["uG"][b], pb["I"][b], Qh, QG, pb["umin"], pb["umax"],
                       pb["x0"][b], pb["ymin"][b], pb["ymax"][b]) for b in range(24)]
    layer = _layer_for(pb, t(Qh), t(QG))
    args = [t(pb[k]) for k in ("uR", "uG", "I", "x0")]
    plans = {"batch": layer(*args, return_plan=True).plan}
    leaves = [a.clone().requires_grad_() for a in args]
    plans["grad"] = layer(*leaves, return_plan=True).plan.detach()
    plans["never"] = CooperativeQP.from_model(
        MODEL, H, t(Qh), t(QG), t(pb["umin"]), t(pb["umax"]), y_min=t(pb["ymin"]),
        y_max=t(pb["ymax"]), refine="never")(*args, return_plan=True).plan
    single = [layer(*(a[b:b + 1] for a in args), return_plan=True, return_status=True,
                    y_min=t(pb["ymin"][b]), y_max=t(pb["ymax"][b])) for b in range(24)]
    assert all(int(r.status.path) == PATH_NAMES.index("proxqp") for r in single)
    plans["single"] = torch.cat([r.plan for r in single])
    for name, plan in plans.items():
        assert torch.isfinite(plan).all(), name
        for b in range(24):
            np.testing.assert_allclose(plan[b].numpy(), refs[b], atol=1e-6, err_msg=name)


def test_single_step_cache_follows_parameter_changes():
    layer = CooperativeQP.from_model(MODEL, H, 1.0, 4.0, -torch.ones(M), torch.ones(M),
                                     y_min=-0.3, y_max=0.3)
    u, x0 = torch.full((1, M), 0.9, dtype=torch.float64), torch.zeros(1, 4, dtype=torch.float64)
    first = layer(u, u, torch.ones(1), x0)
    torch.testing.assert_close(first, u, atol=1e-7, rtol=0)
    layer.u_max.fill_(0.5)  # in place: the cached condensed problem must notice
    assert float(layer(u, u, torch.ones(1), x0).max()) <= 0.5 + 1e-12
    # infeasible output bounds at B = 1: the soft problem, still within the input box
    res = layer(u, u, torch.ones(1), torch.tensor([[0.0, 0.0, 5.0, 5.0]], dtype=torch.float64),
                return_status=True, return_plan=True)
    assert bool(res.status.soft) and torch.isfinite(res.plan).all()
    assert float(res.plan.max()) <= 0.5 + 1e-12 and float(res.plan.min()) >= -1 - 1e-12


@pytest.mark.parametrize("kwargs, match, exc", [
    (dict(horizon=0), "horizon", ValueError),
    (dict(Q_h=-torch.ones(M)), "Q_h", ValueError),
    (dict(Q_G=torch.tensor([[1.0, 2.0], [0.0, 1.0]])), "Q_G", ValueError),
    (dict(u_min=torch.ones(M), u_max=-torch.ones(M)), "u_min", ValueError),
    (dict(u_min="low"), "u_min", TypeError),
    (dict(y_min=-1.0), "y_min", ValueError),
])
def test_bad_constructor_arguments(kwargs, match, exc):
    base = dict(horizon=H, Q_h=torch.ones(M), Q_G=torch.ones(M), u_min=-torch.ones(M),
                u_max=torch.ones(M))
    base.update(kwargs)
    with pytest.raises(exc, match=match):
        CooperativeQP(**base)


def test_bad_forward_arguments():
    layer = CooperativeQP.from_model(MODEL, H, 1.0, 1.0, -torch.ones(M), torch.ones(M),
                                     y_min=-1.0, y_max=1.0)
    u, x0 = torch.zeros(2, M), torch.zeros(2, 4)
    with pytest.raises(ValueError, match="intervention"):
        layer(u, u, torch.tensor([0.5, 1.5]), x0)
    with pytest.raises(ValueError, match="u_guardian"):
        layer(u, torch.zeros(3, M), torch.ones(2), x0)
    with pytest.raises(ValueError, match="u_pilot"):
        layer(torch.full((2, M), float("nan")), u, torch.ones(2), x0)
    with pytest.raises(ValueError, match="x0"):
        layer(u, u, torch.ones(2))
    with pytest.raises(TypeError, match="x0"):
        layer(u, u, torch.ones(2), [0.0] * 4)
    with pytest.raises(ValueError, match="u_pilot"):
        layer(torch.zeros(2, H + 1, M), u, torch.ones(2), x0)
    with pytest.raises(TypeError, match="overrides"):
        layer(u, u, torch.ones(2), x0, R=torch.eye(2))
