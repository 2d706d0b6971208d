"""CooperativeQP against closed forms, an independent solver (quadprog) and finite differences."""

import numpy as np
import pytest
import qpsolvers
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from guardian_policy.coop import CooperativeQP, double_integrator, simulate
from guardian_policy.coop.qp_layer import PATH_NAMES
from guardian_policy.coop.solver import batch as batch_qp
from guardian_policy.coop.solver import core as qp_core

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


def _step_args(rng, held):
    u = rng.uniform(-1.5, 1.5, (1, M) if held else (1, H, M))
    return (torch.from_numpy(u), torch.from_numpy(rng.uniform(-1.5, 1.5, (1, M))),
            torch.tensor([float(rng.integers(0, 2))], dtype=torch.float64),
            torch.from_numpy(rng.uniform(-0.3, 0.3, (1, 4))))


def test_single_step_path_matches_general_path():
    """B = 1 without gradients takes the lean control-loop step; an override (here the
    layer's own y_min) sends the same problem down the general path: same ProxQP solve."""
    layer = CooperativeQP.from_model(MODEL, H, 1.0, 4.0, -torch.ones(M), torch.ones(M),
                                     y_min=-0.3, y_max=0.3)
    rng = np.random.default_rng(9)
    n_hard = 0
    solves = []
    real_solve = layer._single.solve_one
    layer._single.solve_one = lambda *a: solves.append(a[-1]) or real_solve(*a)
    for k in range(12):
        args = _step_args(rng, held=k % 2 == 0)
        solves.clear()
        fast = layer(*args, return_plan=True, return_status=True)
        # one ProxQP solve per problem form: an unsolved hard problem is not solved twice
        assert solves == ([layer.hard_settings] if not fast.status.soft else
                          [layer.hard_settings, layer.soft_settings])
        slow = layer(*args, return_plan=True, return_status=True, y_min=layer.y_min)
        torch.testing.assert_close(fast.plan, slow.plan, atol=1e-12, rtol=0)
        for name, a, b in zip(fast.status._fields, fast.status, slow.status, strict=True):
            torch.testing.assert_close(a, b, atol=1e-12, rtol=0, msg=name)
        if int(fast.status.path) != PATH_NAMES.index("proxqp"):  # infeasible: soft
            assert int(fast.status.path) == PATH_NAMES.index("proxqp_soft")
            continue
        n_hard += 1
        ref = _reference(args[0].expand(1, H, M)[0].numpy(), args[1].expand(H, M).numpy(),
                         float(args[2]), np.eye(M), 4 * np.eye(M), -np.ones(M), np.ones(M),
                         args[3][0].numpy(), -0.3 * np.ones(2), 0.3 * np.ones(2))
        np.testing.assert_allclose(fast.plan[0].numpy(), ref, atol=1e-6)
    assert n_hard >= 6
    # float32 in, float32 out; the checks still name the argument
    out = layer(*(a.float() for a in args))
    assert out.dtype == torch.float32 and out.shape == (1, M)
    u, uG, I, x0 = args
    with pytest.raises(ValueError, match="u_pilot"):
        layer(torch.full_like(u, float("nan")), uG, I, x0)
    with pytest.raises(ValueError, match="intervention"):
        layer(u, uG, torch.tensor([1.5], dtype=torch.float64), x0)
    with pytest.raises(ValueError, match="x0"):
        layer(u, uG, I)


def test_single_step_without_model_is_the_general_closed_form():
    """Without a model and with diagonal weights the B = 1 step answers by the closed form
    itself, bit for bit what the general path answers (an override sends the same problem
    there), and each plan entry is its parabola's vertex (Q_h u_R + I Q_G u_G) / (Q_h + I Q_G)
    clamped to the box; non-diagonal weights leave the step to ProxQP."""
    qh, qg = np.array([1.0, 2.5]), np.array([4.0, 0.5])
    layer = CooperativeQP(H, torch.diag(torch.from_numpy(qh)), torch.diag(torch.from_numpy(qg)),
                          -torch.ones(M), torch.ones(M))
    rng = np.random.default_rng(11)
    built = []  # the general path builds the batch problem; the step does not
    real_build = layer._np_problem.build
    layer._np_problem.build = lambda *a: built.append(1) or real_build(*a)
    for k in range(16):
        uR, uG, _, _ = _step_args(rng, held=k % 2 == 0)
        I = torch.tensor([rng.uniform(0, 1) if k % 3 else float(k % 2)], dtype=torch.float64)
        fast = layer(uR, uG, I, return_plan=True, return_status=True)
        assert not built
        slow = layer(uR, uG, I, return_plan=True, return_status=True, Q_h=layer.Q_h)
        assert built == [1], built
        built.clear()
        assert torch.equal(fast.plan, slow.plan)
        for name, a, b in zip(fast.status._fields, fast.status, slow.status, strict=True):
            assert torch.equal(a, b), name
        assert int(fast.status.path) == PATH_NAMES.index("closed_form")
        i = float(I)
        vertex = (qh * uR.expand(1, H, M)[0].numpy() + i * qg * uG.numpy()) / (qh + i * qg)
        np.testing.assert_allclose(fast.plan[0].numpy(), np.clip(vertex, -1, 1), rtol=0, atol=1e-12)
        f32 = (uR.float(), uG.float(), I.float())  # float32 in, float32 out, on either path
        assert torch.equal(layer(*f32), layer(*f32, Q_h=layer.Q_h)) and layer(*f32).dtype == torch.float32
        built.clear()
    dense = CooperativeQP(H, torch.tensor([[2.0, 0.5], [0.5, 1.0]]), 4.0 * torch.eye(M),
                          -torch.ones(M), torch.ones(M))
    uR, uG, I, _ = _step_args(rng, held=True)
    out = dense(uR, uG, I, return_plan=True, return_status=True)
    assert int(out.status.path) == PATH_NAMES.index("proxqp")
    ref = _reference(uR.expand(H, M).numpy(), uG.expand(H, M).numpy(), float(I),
                     np.array([[2.0, 0.5], [0.5, 1.0]]), 4 * np.eye(M), -np.ones(M), np.ones(M))
    np.testing.assert_allclose(out.plan[0].numpy(), ref, atol=1e-6)


def test_cached_problem_follows_edits_and_new_values():
    """The condensed problem and the persistent ProxQP problem are cached: in-place edits
    of the layer's model and weights, and per-batch overrides that change between calls,
    must give the new answer on every path (B = 1 step, batch, with gradients)."""
    rng = np.random.default_rng(10)
    t = torch.from_numpy
    layer = CooperativeQP.from_model(MODEL, H, 1.0, 4.0, -torch.ones(M), torch.ones(M),
                                     y_min=-0.3, y_max=0.3)
    args = [t(a) for a in (rng.uniform(-1.5, 1.5, (6, H, M)), rng.uniform(-1.5, 1.5, (6, M)),
                           np.array([0.0, 1.0, 1.0, 0.0, 1.0, 0.4]),
                           rng.uniform(-0.3, 0.3, (6, 4)))]

    def every_path(layer, **kw):  # per-batch overrides: sliced for the B = 1 calls
        plans = [layer(*(a[b:b + 1] for a in args), return_plan=True,
                       **{k: v[b:b + 1] for k, v in kw.items()}).plan for b in range(6)]
        leaves = [a.clone().requires_grad_() for a in args]
        return (torch.cat(plans), layer(*args, return_plan=True, **kw).plan,
                layer(*leaves, return_plan=True, **kw).plan.detach())

    before = every_path(layer)
    A2, B2 = 0.9 * MODEL.A, 1.3 * MODEL.B
    layer.A.copy_(A2)
    layer.B.copy_(B2)
    layer.Q_G.mul_(0.25)
    layer.y_max.fill_(0.2)
    edited = every_path(layer)
    fresh = CooperativeQP(H, 1.0, 1.0, -torch.ones(M), torch.ones(M), A2, B2, MODEL.C,
                          y_min=-0.3, y_max=0.2)
    for got, want in zip(edited, every_path(fresh), strict=True):
        torch.testing.assert_close(got, want, atol=1e-7, rtol=0)
    assert (edited[1] - before[1]).abs().max() > 1e-3
    # per-batch model and weights as overrides, changed between calls and changed back
    layer = CooperativeQP.from_model(MODEL, H, 1.0, 4.0, -torch.ones(M), torch.ones(M),
                                     y_min=-0.3, y_max=0.3)
    A_b = MODEL.A * t(rng.uniform(0.8, 1.0, (6, 1, 1)))
    Q_b = t(np.stack([_spd(rng, M) for _ in range(6)]))
    first = every_path(layer, A=A_b, Q_G=Q_b)
    other = every_path(layer, A=A_b.flip(0), Q_G=Q_b.flip(0))
    again = every_path(layer, A=A_b, Q_G=Q_b)
    for b in range(6):
        one = CooperativeQP(H, 1.0, Q_b[b], -torch.ones(M), torch.ones(M), A_b[b], MODEL.B,
                            MODEL.C, y_min=-0.3, y_max=0.3)
        want = one(*(a[b:b + 1] for a in args), return_plan=True).plan
        for plans in (first, again):
            for plan in plans:
                torch.testing.assert_close(plan[b:b + 1], want, atol=1e-7, rtol=0)
    assert (other[1] - first[1]).abs().max() > 1e-3


def test_kkt_factor_against_dense_kkt_and_reuse():
    """The compacted Schur-complement solve against the full KKT system of the same active
    set, block-diagonal and dense Hessians, shared and per-element G; the adjoint on the
    forward's factorization equals a fresh one; ADMM's shared-inverse path gives the same
    active-set guess as the per-element one."""
    from guardian_policy.coop.solver import active_set as aset

    rng = np.random.default_rng(11)
    Bsz, nb, k, r = 16, 5, 2, 8
    n = nb * k
    W = np.stack([_spd(rng, k) for _ in range(Bsz)])
    P_blk = np.stack([np.kron(np.eye(nb), w) for w in W])
    P_dense = np.stack([_spd(rng, n) for _ in range(Bsz)])
    q, lb, ub = rng.normal(size=(Bsz, n)), -rng.uniform(0.2, 1, (Bsz, n)), rng.uniform(0.2, 1, (Bsz, n))
    l, u = -rng.uniform(0.1, 1, (Bsz, r)), rng.uniform(0.1, 1, (Bsz, r))
    s_box = rng.choice(np.array([-1, 0, 0, 0, 1], np.int8), (Bsz, n))
    s_row = rng.choice(np.array([-1, 0, 0, 0, 0, 0, 1], np.int8), (Bsz, r))
    s_row[0] = 0  # no active row at all in one element
    for P, block in ((P_blk, k), (P_dense, 0)):
        for G in (rng.normal(size=(1, r, n)), rng.normal(size=(Bsz, r, n))):
            pt = aset.kkt_solve(P, q, lb, ub, G, l, u, s_box, s_row, block)
            for b in range(Bsz):
                fx, ar = np.flatnonzero(s_box[b]), np.flatnonzero(s_row[b])
                Gb = G[0] if G.shape[0] == 1 else G[b]
                E = np.vstack([np.eye(n)[fx], Gb[ar]])
                e = np.concatenate([np.where(s_box[b, fx] > 0, ub[b, fx], lb[b, fx]),
                                    np.where(s_row[b, ar] > 0, u[b, ar], l[b, ar])])
                K = np.block([[P[b], E.T], [E, np.zeros((len(e), len(e)))]])
                sol = np.linalg.solve(K, np.concatenate([-q[b], e]))
                np.testing.assert_allclose(pt.x[b], sol[:n], atol=1e-9)
                np.testing.assert_allclose(pt.mu[b, fx], sol[n:n + len(fx)], atol=1e-9)
                np.testing.assert_allclose(pt.lam[b, ar], sol[n + len(fx):], atol=1e-9)
                assert not pt.lam[b, np.flatnonzero(s_row[b] == 0)].any()
            gx = rng.normal(size=(Bsz, n))
            fac = aset.kkt_factor(P, G, s_box, s_row, block)
            reused = aset.kkt_adjoint(P, G, s_box, s_row, pt, gx, block, factor=fac)
            fresh = aset.kkt_adjoint(P, G, s_box, s_row, pt, gx, block)
            for name, v in fresh.items():
                np.testing.assert_allclose(reused[name], v, atol=1e-12, err_msg=name)
            some = aset.kkt_adjoint(P, G, s_box, s_row, pt, gx, block, want=frozenset({"q"}))
            assert some["P"] is None and np.array_equal(some["q"], fresh["q"])
    # ADMM: two distinct Hessians in the batch (the shared inverse) vs per-element G
    P2 = np.stack([P_blk[0], P_blk[1]] * (Bsz // 2))
    G = rng.normal(size=(1, r, n))
    shared = aset.admm_signs(P2, q, lb, ub, G, l, u)
    per_element = aset.admm_signs(P2, q, lb, ub, np.repeat(G, Bsz, 0), l, u)
    for a, b in zip(shared, per_element, strict=True):
        np.testing.assert_array_equal(a, b)
