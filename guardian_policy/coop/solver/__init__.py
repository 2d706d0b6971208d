"""The cooperative QP's solver, private to :class:`~guardian_policy.coop.CooperativeQP`.

==============================================  =============================================
module                                          part
==============================================  =============================================
:mod:`~guardian_policy.coop.solver.condensing`  condensed prediction matrices of a linear model
                                                over the horizon
:mod:`~guardian_policy.coop.solver.args`        the QP's weights, bounds and model matrices,
                                                normalized and checked
:mod:`~guardian_policy.coop.solver.batch`       batched dense QPs solved by ProxQP
:mod:`~guardian_policy.coop.solver.fast`        the gradient-free path: a persistent ProxQP
                                                problem at batch 1
:mod:`~guardian_policy.coop.solver.active_set`  batched active-set KKT solves with an
                                                optimality certificate
:mod:`~guardian_policy.coop.solver.soft`        the softened QP (output bounds with a slack)
:mod:`~guardian_policy.coop.solver.core`        which solver answers which batch element, and
                                                the differentiable wrapper around it
==============================================  =============================================
"""
