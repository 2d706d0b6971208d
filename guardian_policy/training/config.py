"""The training config: draccus dataclasses that YAML recipes and ``--a.b=value`` fill.

``guardian-policy train recipes/guardian_forest_cfc.yaml --optim.lr=1e-3 --steps=500``

Seeds used by training and evaluation (all disjoint within an env; the two envs' worlds
differ, so CanyonRun 3000..3099 and ForestTarget 3000..3191 do not meet):

=================  ==============================================================
seeds              used for
=================  ==============================================================
0 .. 99            held-out test seeds (the model cards' figures, the paper experiments'
                   flights; ForestTarget's expert was evaluated on 0..19); never trained on
1000 .. 1087       CanyonRun expert demonstration (``recipes/record_canyon_expert.yaml``)
1200 .. 1999       CanyonRun DAgger (``recipes/record_canyon_dagger.yaml``; round r of the
                   shipped pipeline: 1200 + 100 (r - 1) ..; 1900 .. the learner-only probes
                   of docs/model_card_log.md)
2000 .. 2049       CanyonRun pilot demonstration (``recipes/record_canyon_pilot.yaml``)
3000 .. 3099       CanyonRun threshold tuning of the paper experiment (``recipes/experiment_canyon.yaml``)
3000 .. 3191       ForestTarget expert demonstration (``recipes/record_forest_expert.yaml``)
3200 .. 3247       ForestTarget pilot demonstration (``recipes/record_forest_pilot.yaml``)
4000 .. 4999       ForestTarget DAgger (``recipes/dagger_forest.yaml``; round r: 4000 + 100 (r - 1) ..)
5000 .. 5099       CanyonRun validation during training (``eval.first_seed``)
5100 .. 5199       ForestTarget validation during training
                   (``recipes/guardian_forest_cfc.yaml``; ``eval.reset_options`` cycles the
                   4 start points x 3 seasons over the episodes)
6000 .. 6099       ForestTarget threshold tuning of the real-drone protocol in simulation
                   (``recipes/experiment_forest.yaml``)
10000 .. 19999     CanyonRun expert tuning (the expert's gains were tuned here)
10000 .. 29999     ForestTarget expert tuning
20000 .. 20999     CanyonRun model identification: flights identifying the QP's fixed-wing
                   model (``python -m guardian_policy.sysid.fixed_wing``)
30000 .. 30099     ForestTarget model identification: flights identifying the QP's
                   quadrotor model (``python -m guardian_policy.sysid.quadrotor``)
100000 .. 199999   CanyonRun fine-tuning: the flights closed-loop fine-tuning learns from
                   (``recipes/finetune_canyon_cfc.yaml``, ``collect.first_seed``)
=================  ==============================================================

The experiment refuses evaluation or tuning seeds that meet a reserved range of its env
(``EnvSpec.reserved_seeds``, :mod:`guardian_policy.envs.spec`, whose ranges a test checks
against this table).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from guardian_policy.envs.canyon.spec import CANYON_RUN_ID
from guardian_policy.envs.spec import env_spec
from guardian_policy.policies.configuration_guardian import GuardianConfig
from guardian_policy.utils.recipes import parse_recipe

TEST_SEEDS = range(0, 100)
EXPERT_TUNING_SEEDS_FROM = 10_000
#: Closed-loop figures that can pick the best checkpoint (``eval.metric``), with their
#: direction: +1 higher is better, -1 lower is better. Which of them an evaluation reports
#: depends on the env (:data:`guardian_policy.training.evaluation.FIGURES`): CanyonRun has
#: ``waypoint_fraction``, ForestTarget ``success_rate`` and ``max_deviation``.
METRICS: dict[str, int] = {
    "reward": 1,
    "waypoint_fraction": 1,
    "crash_rate": -1,
    "success_rate": 1,
    "max_deviation": -1,
}


@dataclass
class DataConfig:
    """Which demonstrations, cut how."""

    root: str = "datasets/canyon_expert_small"
    """Local LeRobot v3.0 dataset root (nothing is fetched)."""
    extra_roots: list[str] = field(default_factory=list)
    """Further datasets with the same features (e.g. DAgger rounds, ``augment.mode=policy``):
    their episodes join ``root``'s in the episode split."""
    image_name: str | None = None
    """Image name in the dataset: its float copy (``complementary_info.<name>_float``, or
    ``observation.<name>`` in older recordings), else ``observation.images.<name>``; None:
    the dataset's one image (the env observation it was recorded from: CanyonRun
    ``raycast``, ForestTarget ``image``)."""
    seq_len: int = 32
    """T: frames per training window (truncated BPTT length; state starts at zero)."""
    stride: int = 16
    """Frames between window starts (< seq_len: overlapping windows)."""
    burn_in: int = 4
    """Leading frames of each window left out of the loss, so the state warms up first."""
    val_fraction: float = 0.1
    """Fraction of episodes held out for the validation loss (split by episode)."""
    split_seed: int = 0
    """Seed of the episode split."""
    num_workers: int = 0
    """DataLoader worker processes (0: load in the training process)."""

    def __post_init__(self) -> None:
        for name in ("seq_len", "stride"):
            if getattr(self, name) < 1:
                raise ValueError(f"data.{name} must be a positive integer. Got {getattr(self, name)}.")
        if not 0 <= self.burn_in < self.seq_len:
            raise ValueError(
                f"data.burn_in must be in [0, data.seq_len={self.seq_len}). Got {self.burn_in}."
            )
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"data.val_fraction must be in [0, 1). Got {self.val_fraction}.")
        if self.num_workers < 0:
            raise ValueError(f"data.num_workers must be >= 0. Got {self.num_workers}.")


@dataclass
class AugmentConfig:
    """Image augmentation applied to training batches (never to validation)."""

    noise_std: float = 0.02
    """Std of Gaussian noise added to the image, then clamped to [0, 1] (raycast depth)."""
    brightness: float = 0.0
    """RGB only: brightness factor drawn from [1 - b, 1 + b] per sequence."""
    contrast: float = 0.0
    """RGB only: contrast factor drawn from [1 - c, 1 + c] per sequence."""
    saturation: float = 0.0
    """RGB only: saturation factor drawn from [1 - s, 1 + s] per sequence."""

    def __post_init__(self) -> None:
        for name in ("noise_std", "brightness", "contrast", "saturation"):
            v = getattr(self, name)
            if not 0.0 <= v <= (1.0 if name != "noise_std" else 10.0):
                raise ValueError(f"augment.{name} must be in [0, 1]. Got {v}.")


@dataclass
class OptimConfig:
    """AdamW with linear warmup then cosine decay, and gradient-norm clipping."""

    lr: float = 1e-3
    """Peak learning rate."""
    weight_decay: float = 1e-4
    betas: tuple[float, float] = (0.9, 0.999)
    warmup_steps: int = 50
    """Linear warmup from 0 to ``lr`` over these steps."""
    min_lr_ratio: float = 0.05
    """The cosine ends at ``lr * min_lr_ratio``."""
    grad_clip: float = 1.0
    """Max global gradient norm (0: no clipping)."""
    ema_decay: float = 0.0
    """Exponential moving average of the weights, ``ema <- decay * ema + (1 - decay) * w`` after
    every optimizer step (Polyak averaging). When on, the EMA is what the run evaluates, picks
    the best checkpoint by and writes as each checkpoint's ``model.safetensors`` (what
    ``from_pretrained``, DAgger and export load); the training weights travel in the
    checkpoint's state for ``--resume``. Training itself is unchanged by it. 0: off."""
    label_magnitude_weight: float = 0.0
    """Each frame's loss weight is ``1 + label_magnitude_weight * m``, ``m`` the label's largest
    component in units of the action half-range (0 at mid-range, 1 at a bound); the loss is the
    weighted mean. 0: every frame counts alike. The expert's hard manoeuvres (full stick around
    an obstacle) are a few percent of the frames, and a plain mean fits them shrunk."""

    def __post_init__(self) -> None:
        self.betas = tuple(float(b) for b in self.betas)
        if not self.lr > 0:
            raise ValueError(f"optim.lr must be positive. Got {self.lr}.")
        if self.warmup_steps < 0:
            raise ValueError(f"optim.warmup_steps must be >= 0. Got {self.warmup_steps}.")
        if not 0.0 <= self.min_lr_ratio <= 1.0:
            raise ValueError(f"optim.min_lr_ratio must be in [0, 1]. Got {self.min_lr_ratio}.")
        if self.grad_clip < 0:
            raise ValueError(f"optim.grad_clip must be >= 0. Got {self.grad_clip}.")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"optim.ema_decay must be in [0, 1). Got {self.ema_decay}.")
        if not self.label_magnitude_weight >= 0:
            raise ValueError(f"optim.label_magnitude_weight must be >= 0. Got {self.label_magnitude_weight}.")


@dataclass
class AuxConfig:
    """An auxiliary loss of training only: where the flight goes next.

    From its recurrent state the policy predicts how entries of the env's state vector change
    over the next seconds, ``state[t + h] - state[t]`` for each entry of ``state_indices`` and
    each ``h`` of ``horizons_s``: in CanyonRun entries 1 and 5 (height over the canyon's depth,
    lateral offset over its half-width), the passage the demonstrator chose 500-700 m ahead,
    which the image shows only coarsely and the policy never reads as an input. A linear head
    on the recurrent states (B, T, S) -> (B, T, len(state_indices) * len(horizons_s)); its
    targets are divided by their standard deviation over the training episodes and missing
    where ``t + h`` lies past the episode's end; its masked MSE times ``weight`` joins the
    action loss (``aux_loss`` in ``metrics.jsonl``). The head is trained and checkpointed
    beside the policy, not saved in it: the policy's weights load and fly as without it, and a
    run started ``init_from`` another starts a new head."""

    weight: float = 0.0
    """Weight of the auxiliary MSE against the action loss; 0: off."""
    state_indices: list[int] = field(default_factory=list)
    """Entries of the dataset's ``observation.state`` whose future change is predicted."""
    horizons_s: list[float] = field(default_factory=lambda: [1.0, 2.0, 3.0, 4.0])
    """How far ahead (s), each rounded to whole frames at the dataset's fps."""

    def __post_init__(self) -> None:
        if not self.weight >= 0:
            raise ValueError(f"aux.weight must be >= 0. Got {self.weight}.")
        if self.weight > 0 and not self.state_indices:
            raise ValueError("aux.state_indices must name at least one state entry when aux.weight > 0. Got [].")
        if any(int(i) != i or i < 0 for i in self.state_indices):
            raise ValueError(f"aux.state_indices must be non-negative integers. Got {self.state_indices}.")
        if not self.horizons_s or not all(h > 0 for h in self.horizons_s):
            raise ValueError(f"aux.horizons_s must be positive seconds, at least one. Got {self.horizons_s}.")
        self.state_indices = [int(i) for i in self.state_indices]
        self.horizons_s = [float(h) for h in self.horizons_s]


@dataclass
class EvalConfig:
    """Closed-loop evaluation: the policy flies the env alone on fixed validation seeds."""

    every: int = 500
    """Evaluate every this many steps (and at the end); 0: only at the end."""
    episodes: int = 4
    """Validation seeds ``first_seed .. first_seed + episodes - 1``."""
    first_seed: int = 5000
    """CanyonRun 5000..5099, ForestTarget 5100..5199 (the seeds table above): disjoint from the
    test seeds 0..99, the demonstrations and the experts' tuning. Seeds must lie in 100..9999
    or inside a ``validation`` row of the env's ``EnvSpec.reserved_seeds`` (a user's env
    reserves its own)."""
    env_id: str = CANYON_RUN_ID
    env_kwargs: dict[str, Any] = field(
        default_factory=lambda: {"mode": "regular", "aircraft": "f16", "control_rate": 20.0}
    )
    """Keyword arguments of ``gymnasium.make`` (``max_steps`` shortens episodes)."""
    observation_key: str | None = None
    """Image entry of the env's Dict observation the policy reads; None: the dataset's image
    name (``data.image_name``: the recorder names the dataset's image after the env's entry,
    CanyonRun ``raycast``, ForestTarget ``image``)."""
    reset_options: list[dict[str, Any]] = field(default_factory=list)
    """``env.reset`` options of the validation episodes, episode ``i`` taking entry
    ``i mod len`` (as the recorder's ``env.reset_options``); empty: none (CanyonRun).
    ForestTarget recipes cycle its 4 start points x 3 seasons."""
    metric: str = "reward"
    """Closed-loop figure that picks the best checkpoint: one of ``METRICS`` the env reports
    (reward and crash_rate always; waypoint_fraction for CanyonRun; success_rate and
    max_deviation for ForestTarget). Checked against the env before training."""
    val_batches: int = 20
    """Validation-loss batches per evaluation (0: all)."""

    def _validation_rows(self) -> list[tuple[int, int]]:
        """The ``validation`` rows of the env's registered EnvSpec (a user's env reserves its
        own); none where the env has no record or its module is not trusted."""
        try:
            spec = env_spec(self.env_id)
        except (ValueError, ImportError):
            return []
        return [(lo, hi) for lo, hi, use in spec.reserved_seeds if use == "validation"]

    def __post_init__(self) -> None:
        if self.every < 0:
            raise ValueError(f"eval.every must be >= 0. Got {self.every}.")
        if self.episodes < 0:
            raise ValueError(f"eval.episodes must be >= 0. Got {self.episodes}.")
        if self.metric not in METRICS:
            raise ValueError(f"eval.metric must be one of {tuple(METRICS)}. Got {self.metric!r}.")
        if not isinstance(self.reset_options, list) or not all(
            isinstance(o, dict) for o in self.reset_options
        ):
            raise ValueError(f"eval.reset_options must be a list of dicts (env.reset options). "
                             f"Got {self.reset_options!r}.")
        last = self.first_seed + self.episodes - 1
        rows = self._validation_rows()
        inside_row = any(lo <= self.first_seed and last <= hi for lo, hi in rows)
        if self.episodes and not inside_row and (
            self.first_seed < TEST_SEEDS.stop or last >= EXPERT_TUNING_SEEDS_FROM
        ):
            named = "".join(f", or inside the env's validation seeds {lo}..{hi}" for lo, hi in rows)
            raise ValueError(
                f"eval.first_seed must keep validation seeds in [{TEST_SEEDS.stop}, "
                f"{EXPERT_TUNING_SEEDS_FROM}) (test seeds are 0..99, expert tuning >= 10000){named}. "
                f"Got seeds {self.first_seed}..{last}."
            )
        if self.val_batches < 0:
            raise ValueError(f"eval.val_batches must be >= 0. Got {self.val_batches}.")


@dataclass
class TrainConfig:
    """``guardian-policy train RECIPE [--a.b=value ...]``: behaviour cloning of a guardian policy."""

    policy: GuardianConfig = field(default_factory=GuardianConfig)
    data: DataConfig = field(default_factory=DataConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    aux: AuxConfig = field(default_factory=AuxConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)

    output_dir: str = "runs/guardian"
    """Run folder: config, dataset fingerprint, checkpoints, TensorBoard logs, final metrics."""
    steps: int = 1000
    """Optimizer steps."""
    batch_size: int = 32
    """Sequences per step, summed over all processes (each takes batch_size / world_size)."""
    seed: int = 0
    """Seeds model init, batch order and augmentation; same seed -> same loss curve."""
    log_every: int = 10
    """Log training scalars every this many steps."""
    save_every: int = 200
    """Write a resumable checkpoint every this many steps (and at the end)."""
    keep_last: int = 2
    """Periodic checkpoints kept (the best one is kept besides)."""
    num_threads: int = 1
    """torch intra-op threads per process (0: cores / processes). 1 by default: for these small
    convs on a shared 2-core CPU, 1 thread measured 3x faster than 2 (guardian-policy bench train)."""
    progress: bool = True
    """Show a tqdm progress bar."""
    init_from: str | None = None
    """Start from this saved policy's weights (a folder or shipped name; same architecture),
    e.g. the previous DAgger round. None: random initialization from ``seed``."""
    resume: bool = False
    """Continue the run in ``output_dir`` from its last checkpoint."""
    overwrite: bool = False
    """Delete an existing ``output_dir`` first (otherwise a non-empty one is an error unless resuming)."""

    def __post_init__(self) -> None:
        for name in ("steps", "batch_size", "log_every", "save_every", "keep_last"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be a positive integer. Got {getattr(self, name)}.")
        if self.num_threads < 0:
            raise ValueError(f"num_threads must be >= 0. Got {self.num_threads}.")
        if self.resume and self.overwrite:
            raise ValueError("resume and overwrite must not both be true. Got both.")


def parse_config(argv: list[str]) -> TrainConfig:
    """TrainConfig from ``[RECIPE, --overrides...]``; a bare ``--resume`` means ``--resume=true``.

    Raises:
        FileNotFoundError: ``RECIPE`` is not a file.
        RecipeError: naming the unknown or invalid field (and the recipe).
    """
    return parse_recipe(TrainConfig, argv, flags=("resume",))
