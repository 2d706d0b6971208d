"""Benchmark: the cooperative QP layer against a bare ProxQP solve, OSQP and ``QPFunction``.

``guardian-policy bench qp [--threads N] [--batch 256] [--repeats 5] [--json PATH]``
(for now ``python -m guardian_policy.bench.qp``).

Problem: H = 10, m = 2, n = 4 (planar double integrator, outputs the positions), random
pilot/guardian plans, ``I`` in {0, 1}, box and output bounds that the optimum touches.
Side by side in one run:

- B = 1, per-step latency: ``CooperativeQP`` forward (everything: checks, condensing, solve,
  refinement) vs a bare ``proxsuite.proxqp.dense.QP`` init + solve of the same prebuilt
  matrices vs ``qpsolvers`` with OSQP (tight tolerances, polishing on);
- B = 256, forward and forward + backward: ``CooperativeQP`` vs
  ``proxsuite.torch.qplayer.QPFunction`` on the same QP (both build it from the same leaf
  tensors, so both backward passes reach ``u_R, u_G, I, x0``).

Targets: B = 256 forward + backward >= 5x faster than ``QPFunction`` with answers
equal to 1e-6; B = 1 at most 2x a bare ProxQP solve. The figures are what was measured.
Answers are also compared with quadprog (an exact active-set solver) on the first 32
problems of the batch. ``OMP_WAIT_POLICY`` defaults to ``PASSIVE`` here (see below).
"""

from __future__ import annotations

import os

# torch and proxsuite each run an OpenMP pool; with the default (spinning) wait policy the
# idle pool of one burns the cores the other needs. Must be set before either loads.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import io  # noqa: E402

import numpy as np  # noqa: E402
import proxsuite  # noqa: E402
import qpsolvers  # noqa: E402
import torch  # noqa: E402

from guardian_policy.bench.timing import format_table, time_calls  # noqa: E402
from guardian_policy.coop import CooperativeQP, double_integrator  # noqa: E402
from guardian_policy.coop.solver.core import PATH_NAMES  # noqa: E402
from guardian_policy.utils.files import write_json

H, M, N = 10, 2, 4
Y_BOUND = 0.3


def _problem(batch: int, seed: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    f64 = torch.float64
    return dict(
        u_R=torch.rand(batch, H, M, generator=g, dtype=f64) * 3 - 1.5,
        u_G=torch.rand(batch, M, generator=g, dtype=f64) * 3 - 1.5,
        I=(torch.rand(batch, generator=g, dtype=f64) > 0.5).to(f64),
        x0=torch.cat([torch.rand(batch, 2, generator=g, dtype=f64) * 0.4 - 0.2,
                      torch.rand(batch, 2, generator=g, dtype=f64) * 0.6 - 0.3], 1),
    )


def _layer(threads: int) -> CooperativeQP:
    return CooperativeQP.from_model(double_integrator(0.1, 2), H, torch.ones(M), 4 * torch.ones(M),
                                    -torch.ones(M), torch.ones(M), y_min=-Y_BOUND, y_max=Y_BOUND,
                                    num_threads=threads)


def _dense_qp(layer: CooperativeQP, pb: dict[str, torch.Tensor]) -> tuple[torch.Tensor, ...]:
    """The same hard QP as plain torch tensors: ``P, q, G, l, u`` with G = [I; Gamma]."""
    Bsz = pb["u_R"].shape[0]
    Qh, QG, I = layer.Q_h[0], layer.Q_G[0], pb["I"]
    W = Qh + I.view(-1, 1, 1) * QG
    P = torch.einsum("hk,bij->bhikj", torch.eye(H, dtype=W.dtype), W).reshape(Bsz, H * M, H * M)
    u_G = pb["u_G"].unsqueeze(1).expand(-1, H, -1)
    q = -(pb["u_R"] @ Qh.T + I.view(-1, 1, 1) * (u_G @ QG.T)).reshape(Bsz, -1)
    f = (layer._Phi @ pb["x0"].unsqueeze(-1)).squeeze(-1)
    G = torch.cat([torch.eye(H * M, dtype=W.dtype), layer._Gamma[0]], 0).expand(Bsz, -1, -1)
    lo = torch.cat([layer.u_min.repeat(1, H).expand(Bsz, -1), -Y_BOUND - f], 1)
    hi = torch.cat([layer.u_max.repeat(1, H).expand(Bsz, -1), Y_BOUND - f], 1)
    return P, q, G, lo, hi


def solve_osqp(P: np.ndarray, q: np.ndarray, G: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``argmin 1/2 x'Px + q'x`` s.t. ``lo <= G x <= hi`` by OSQP through qpsolvers (tight
    tolerances, polishing on), printing nothing.

    OSQP 1.x prints "Polishing not needed - no active set detected at optimal point" on
    every solve whose optimum touches no constraint, whatever ``verbose`` says (the line is
    not guarded by it). Its Python extension writes it through ``sys.stdout``, so redirecting
    that silences it without touching the solve; the redirect (printing included) costs ~1 us against ~1.1 ms
    for the whole call (measured on this 2-core machine at n = 20, k = 40).

    Args:
        P: (n, n) symmetric positive semidefinite cost.
        q: (n,) linear cost.
        G: (k, n) constraint matrix.
        lo, hi: (k,) bounds of ``G x``.

    Returns:
        (n,) the solution (None where OSQP finds none, as qpsolvers returns).
    """
    with contextlib.redirect_stdout(io.StringIO()):  # a fresh buffer a call, dropped after it
        return qpsolvers.solve_qp(P, q, np.vstack([G, -G]), np.concatenate([hi, -lo]),
                                  solver="osqp", eps_abs=1e-9, eps_rel=1e-9,
                                  max_iter=100000, polish=True, verbose=False)


def _closed_loop(layer: CooperativeQP, steps: int, seed: int) -> list[dict[str, torch.Tensor]]:
    """A control-loop sequence of B = 1 problems: ``x0`` follows the model under the
    layer's own action, the pilot's plan drifts smoothly, ``I`` toggles every 25 steps."""
    g = torch.Generator().manual_seed(seed)
    f64 = torch.float64
    A, Bm = layer.A[0], layer.B[0]
    x = torch.tensor([[0.1, -0.1, 0.2, 0.0]], dtype=f64)
    out = []
    for t in range(steps):
        k = torch.arange(H, dtype=f64) * 0.05 + 0.05 * t
        u_R = torch.stack([1.4 * torch.sin(k), 1.4 * torch.cos(1.3 * k)], -1)[None]
        u_R = u_R + 0.05 * torch.randn(1, H, M, generator=g, dtype=f64)
        pb = dict(u_R=u_R, u_G=-3.0 * x[:, :2], x0=x.clone(),
                  I=torch.full((1,), float((t // 25) % 2), dtype=f64))
        out.append(pb)
        with torch.no_grad():
            u = layer(pb["u_R"], pb["u_G"], pb["I"], pb["x0"])
        x = x @ A.T + u @ Bm.T
    return out


def bench_single(layer: CooperativeQP, repeats: int) -> dict:
    """B = 1 latency over two sequences of distinct problems (so that no solver sees the
    same problem twice in a row): 32 independent random problems, and a closed loop."""
    seqs = {"random": [{k: v[i:i + 1] for k, v in _problem(32, seed=1).items()}
                       for i in range(32)],
            "closed_loop": _closed_loop(layer, 100, seed=3)}
    return {name: _bench_sequence(layer, seq, repeats) for name, seq in seqs.items()}


def _bench_sequence(layer: CooperativeQP, seq: list[dict[str, torch.Tensor]],
                    repeats: int) -> dict:
    """Latency of ours, bare ProxQP and OSQP, each stepping through ``seq`` in order."""
    mats = [tuple(t[0].detach().numpy().copy() for t in _dense_qp(layer, pb)) for pb in seq]
    n, n_in = mats[0][0].shape[0], mats[0][2].shape[0]
    it = {"ours": 0, "bare": 0, "osqp": 0}

    def step(key: str) -> int:
        i = it[key] = (it[key] + 1) % len(seq)
        return i

    def ours(i: int | None = None) -> np.ndarray:
        pb = seq[step("ours") if i is None else i]
        with torch.no_grad():
            return layer(pb["u_R"], pb["u_G"], pb["I"], pb["x0"],
                         return_plan=True).plan.reshape(-1).numpy()

    def bare(i: int | None = None) -> np.ndarray:
        P, q, G, lo, hi = mats[step("bare") if i is None else i]
        qp = proxsuite.proxqp.dense.QP(n, 0, n_in)
        qp.settings.eps_abs, qp.settings.eps_rel = layer.hard_settings.eps_abs, 0.0
        qp.settings.eps_primal_inf = qp.settings.eps_dual_inf = 1e-8
        qp.init(P, q, None, None, G, lo, hi, compute_preconditioner=False)
        qp.solve()
        return qp.results.x

    def osqp(i: int | None = None) -> np.ndarray:
        return solve_osqp(*mats[step("osqp") if i is None else i])

    t = time_calls({"ours": ours, "proxqp_bare": bare, "osqp": osqp}, repeats=repeats)
    x_ours = np.stack([ours(i) for i in range(len(seq))])
    ref = {k: np.stack([f(i) for i in range(len(seq))]) for k, f in (("bare", bare),
                                                                      ("osqp", osqp))}
    return dict(
        latency_us={k: v * 1e6 for k, v in t.items()},
        ours_over_bare=t["ours"] / t["proxqp_bare"],
        max_abs_diff_vs_bare=float(np.abs(x_ours - ref["bare"]).max()),
        max_abs_diff_vs_osqp=float(np.abs(x_ours - ref["osqp"]).max()),
    )


def bench_batch(layer: CooperativeQP, batch: int, repeats: int) -> dict:
    from proxsuite.torch.qplayer import QPFunction  # noqa: PLC0415 (optional baseline)

    pb = _problem(batch, seed=2)
    empty = torch.empty(0, dtype=torch.float64)

    def leaves():
        return {k: v.clone().requires_grad_() for k, v in pb.items()}

    def ours(backward: bool):
        lv = leaves() if backward else pb
        plan = layer(lv["u_R"], lv["u_G"], lv["I"], lv["x0"], return_plan=True).plan
        if backward:
            plan.sum().backward()
        return plan.reshape(batch, -1)

    def theirs(backward: bool):
        lv = leaves() if backward else pb
        P, q, G, lo, hi = _dense_qp(layer, lv)
        x = QPFunction()(P, q, empty, empty, G, lo, hi)[0]
        if backward:
            x.sum().backward()
        return x

    with torch.no_grad():
        fwd = time_calls({"ours": lambda: ours(False), "QPFunction": lambda: theirs(False)},
                         repeats=repeats, min_time=0.2, warmup=1)
    both = time_calls({"ours": lambda: ours(True), "QPFunction": lambda: theirs(True)},
                      repeats=repeats, min_time=0.2, warmup=1)
    # gradients with respect to the same leaves; the reference is a central difference of
    # quadprog's answers along a random direction per leaf (the loss is separable per problem)
    lv1, lv2 = leaves(), leaves()
    res = layer(lv1["u_R"], lv1["u_G"], lv1["I"], lv1["x0"], return_plan=True,
                return_status=True)
    res.plan.sum().backward()
    P, q, G, lo, hi = _dense_qp(layer, lv2)
    QPFunction()(P, q, empty, empty, G, lo, hi)[0].sum().backward()
    grad_diff = max(float((lv1[k].grad - lv2[k].grad).abs().max()) for k in pb)
    n_ref = min(32, batch)
    g = torch.Generator().manual_seed(4)
    dirs = {k: torch.randn(v.shape, generator=g, dtype=v.dtype) for k, v in pb.items()}
    dirs["I"] = torch.zeros_like(pb["I"])  # I is 0/1 here: a one-sided kink-free direction
    h = 1e-6
    plus = _quadprog({k: v + h * dirs[k] for k, v in pb.items()}, layer, n_ref)
    minus = _quadprog({k: v - h * dirs[k] for k, v in pb.items()}, layer, n_ref)
    fd = (plus.sum(1) - minus.sum(1)) / (2 * h)

    def directional(lv: dict) -> np.ndarray:
        return sum((lv[k].grad * dirs[k]).reshape(batch, -1).sum(1) for k in pb)[:n_ref].numpy()

    with torch.no_grad():
        x_ours, x_theirs = ours(False), theirs(False)
        ref = _quadprog(pb, layer, batch)
    paths = np.bincount(res.status.path.numpy(), minlength=len(PATH_NAMES))
    return dict(
        batch=batch,
        forward_ms={k: v * 1e3 for k, v in fwd.items()},
        forward_backward_ms={k: v * 1e3 for k, v in both.items()},
        speedup_forward=fwd["QPFunction"] / fwd["ours"],
        speedup_forward_backward=both["QPFunction"] / both["ours"],
        max_abs_diff=float((x_ours - x_theirs).abs().max()),
        max_abs_diff_ours_vs_quadprog=float(np.abs(x_ours.numpy() - ref).max()),
        max_abs_diff_QPFunction_vs_quadprog=float(np.abs(x_theirs.numpy() - ref).max()),
        max_abs_grad_diff=grad_diff,
        max_abs_dirgrad_err_ours=float(np.abs(directional(lv1) - fd).max()),
        max_abs_dirgrad_err_QPFunction=float(np.abs(directional(lv2) - fd).max()),
        paths={name: int(c) for name, c in zip(PATH_NAMES, paths, strict=True)},
    )


def _quadprog(pb: dict[str, torch.Tensor], layer: CooperativeQP, count: int) -> np.ndarray:
    """Reference answers ``(count, H m)``: quadprog (exact active-set) via qpsolvers."""
    P, q, G, lo, hi = (t.detach().numpy() for t in _dense_qp(layer, pb))
    k = P.shape[1]
    return np.stack([qpsolvers.solve_qp(P[b], q[b], np.vstack([G[b, k:], -G[b, k:]]),
                                        np.concatenate([hi[b, k:], -lo[b, k:]]),
                                        lb=lo[b, :k], ub=hi[b, :k], solver="quadprog")
                     for b in range(count)])


def main(argv: list[str] | None = None) -> dict:
    """Run the QP benchmark, print a table and return the figures."""
    parser = argparse.ArgumentParser(prog="guardian-policy bench qp", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 1,
                        help="torch and ProxQP (OpenMP) threads")
    parser.add_argument("--batch", type=int, default=256, help="batch size of the batched part")
    parser.add_argument("--repeats", type=int, default=5, help="interleaved timing repeats")
    parser.add_argument("--json", type=str, default=None, help="also write the figures here")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    layer = _layer(args.threads)
    single = bench_single(layer, args.repeats)
    batched = bench_batch(layer, args.batch, args.repeats)
    result = dict(threads=args.threads, horizon=H, m=M, n=N, single=single, batched=batched)
    rows = []
    for name, sg in single.items():
        lat = sg["latency_us"]
        rows.append(dict(case=f"B=1 {name} (us)", ours=f"{lat['ours']:.0f}",
                         baseline=f"bare ProxQP {lat['proxqp_bare']:.0f} | OSQP {lat['osqp']:.0f}",
                         ratio=f"ours/bare {sg['ours_over_bare']:.2f} (target <= 2)",
                         max_abs_diff=f"vs bare {sg['max_abs_diff_vs_bare']:.1e} | "
                                      f"vs OSQP {sg['max_abs_diff_vs_osqp']:.1e}"))
    rows += [
        dict(case=f"B={args.batch} forward (ms)", ours=f"{batched['forward_ms']['ours']:.1f}",
             baseline=f"QPFunction {batched['forward_ms']['QPFunction']:.1f}",
             ratio=f"speedup {batched['speedup_forward']:.2f}",
             max_abs_diff=f"{batched['max_abs_diff']:.1e} (vs quadprog: ours "
                          f"{batched['max_abs_diff_ours_vs_quadprog']:.1e}, QPFunction "
                          f"{batched['max_abs_diff_QPFunction_vs_quadprog']:.1e})"),
        dict(case=f"B={args.batch} fwd+bwd (ms)",
             ours=f"{batched['forward_backward_ms']['ours']:.1f}",
             baseline=f"QPFunction {batched['forward_backward_ms']['QPFunction']:.1f}",
             ratio=f"speedup {batched['speedup_forward_backward']:.2f} (target >= 5)",
             max_abs_diff=f"grad {batched['max_abs_grad_diff']:.1e} (vs central diff. of "
                          f"quadprog: ours {batched['max_abs_dirgrad_err_ours']:.1e}, "
                          f"QPFunction {batched['max_abs_dirgrad_err_QPFunction']:.1e})"),
    ]
    print(f"cooperative QP, H={H} m={M} n={N}, threads={args.threads}, "
          f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY')}")
    print(format_table(rows, ["case", "ours", "baseline", "ratio", "max_abs_diff"]))
    print("B={} paths (QPStatus.path): {}".format(args.batch, ", ".join(
        f"{k} {v}" for k, v in batched["paths"].items())))
    if args.json:
        write_json(args.json, result)
    return result


if __name__ == "__main__":
    main()
