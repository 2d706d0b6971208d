"""Behaviour cloning of guardian policies on LeRobot datasets, closed-loop fine-tuning,
checkpoints, pretrained export.

==========================  ===========================================================
module                      does
==========================  ===========================================================
:mod:`.config`              ``TrainConfig`` (draccus dataclasses; YAML recipes in recipes/)
:mod:`.train`               ``guardian-policy train RECIPE [--a.b=value ...] [--resume]``
:mod:`.dagger`              ``guardian-policy dagger RECIPE [--rounds=N]``: cloning, then DAgger rounds
:mod:`.loop`                the training loop (``train(cfg) -> final metrics``)
:mod:`.finetune`            ``guardian-policy finetune RECIPE [--resume]``: PPO in closed loop
                            (TorchRL), asymmetric critic, teacher guidance (``finetune.finetune(cfg)``)
:mod:`.finetune_config`     ``FinetuneConfig`` (``recipes/finetune_canyon_cfc.yaml``)
:mod:`.finetune_env`        ``TeacherFlights``: teacher labels, privileged state, seed stream
:mod:`.finetune_modules`    the guardian as ``ProbabilisticActor``, the critic, the teacher loss
:mod:`.sampling`            batch order as a function of (seed, step): exact resumes
:mod:`.augment`             raycast noise; brightness / contrast / saturation for RGB
:mod:`.evaluation`          closed-loop flights on fixed seeds, with confidence intervals
:mod:`.checkpoint`          atomic checkpoints, RNG states, dataset fingerprint
:mod:`.export`              ``export_pretrained(run_dir, name)`` -> guardian_policy/pretrained/
==========================  ===========================================================

Entry points: ``guardian_policy.training.train.main(argv)`` (the CLI) and
``guardian_policy.training.loop.train(cfg)``. Heavy imports (torch, accelerate, lerobot)
happen when the functions run.
"""

import os

# OpenMP pools spin while idle and steal the other process's core on a shared 2-core CPU
# (as guardian_policy.cli says); this must be set before torch loads.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from guardian_policy.training.config import (  # noqa: E402
    AugmentConfig,
    DataConfig,
    EvalConfig,
    OptimConfig,
    TrainConfig,
)

__all__ = [
    "AugmentConfig",
    "DataConfig",
    "EvalConfig",
    "OptimConfig",
    "TrainConfig",
    "FinetuneConfig",
    "evaluate_policy",
    "export_pretrained",
]


def __getattr__(name: str):
    if name == "export_pretrained":
        # the training namespace loads its envs and policies on use
        from guardian_policy.training.export import export_pretrained

        return export_pretrained
    if name == "FinetuneConfig":
        from guardian_policy.training.finetune_config import FinetuneConfig

        return FinetuneConfig
    if name == "evaluate_policy":
        # the training namespace loads its envs and policies on use
        from guardian_policy.training.evaluation import evaluate_policy

        return evaluate_policy
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
