"""Offline system identification of the cooperative QP's linear models.

Each module flies its env under random piecewise-constant commands, fits the model by
least squares and checks it on held-out flights, then writes it to
``guardian_policy/coop/models/<name>.json`` (:data:`guardian_policy.coop.linear_models.MODELS_DIR`),
where the QP reads it at run time:

=======================================  =====================================================
module                                   model
=======================================  =====================================================
:mod:`~guardian_policy.sysid.fixed_wing`  CanyonRun's F-16, stick to bank, height and their rates
:mod:`~guardian_policy.sysid.quadrotor`   ForestTarget's Hummingbird, velocity commands to position
:mod:`~guardian_policy.sysid.identification`  the parts both share (logging, fitting, validation)
=======================================  =====================================================

Run one with ``python -m guardian_policy.sysid.fixed_wing`` (``--help`` lists its options).
It builds envs and experts, so it sits above the runtime layers and nothing at run time
imports it.
"""
