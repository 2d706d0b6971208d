"""The QP benchmark's OSQP baseline: same answer, no solver chatter on stdout."""

import warnings

import numpy as np

from guardian_policy.bench.qp import solve_osqp


def test_osqp_baseline_prints_nothing(capfd):
    # the optimum lies inside the box: no active set, the case where OSQP 1.x prints
    # "Polishing not needed" whatever its verbose setting
    P, q = np.diag([2.0, 4.0]), np.array([0.2, -0.4])
    G, lo, hi = np.eye(2), -np.ones(2), np.ones(2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # qpsolvers' dense-to-sparse conversion notice
        x = solve_osqp(P, q, G, lo, hi)
    np.testing.assert_allclose(x, -np.linalg.solve(P, q), atol=1e-8)
    assert capfd.readouterr().out == ""
