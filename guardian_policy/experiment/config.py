"""Configuration of the paper experiments: the simulation one (``recipes/experiment_canyon.yaml``)
and the real-drone protocol in simulation (``recipes/experiment_forest.yaml``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from guardian_policy.envs.canyon.spec import CANYON_RUN_ID
from guardian_policy.experiment.envs import experiment_env
from guardian_policy.experiment.summary import CONDITIONS
from guardian_policy.pilots import pilot_names


@dataclass
class GatingConfig:
    """How each condition decides the authority; the values the tuning step chose.

    ``None`` means "not chosen yet": the run tunes it on ``TuningConfig`` seeds first.
    """

    d_f: float | None = None
    """Attention-distance threshold of the paper's switch (normalized image units)."""
    d_f_saliency: float | None = None
    """The same threshold for ``attention_gated_saliency``: ``f_R``'s saliency centers spread
    differently from gaze, so it is tuned on its own."""
    d_off_ratio: float = 0.8
    """Hysteresis: leave guardian control below ``d_off_ratio * d_f``."""
    min_dwell_s: float = 0.5
    """Shortest time an authority decision is held (s): no chattering between pilot and guardian."""
    max_stale_s: float = 0.3
    """Gaze dropouts shorter than this hold the last decision; longer ones hand over (s)."""
    ttc_threshold_s: float | None = None
    """``risk_filter``: intervene when the time to collision falls under this (s): from the
    ray image on CanyonRun, from the nearest trees on ForestTarget (the env's ``ttc``)."""
    blend_alpha: float | None = None
    """``linear_blend``: fixed guardian share ``alpha`` of ``u = (1 - alpha) u_R + alpha u_G``."""
    random_rate: dict[str, float] = field(default_factory=dict)
    """``random_gating``: per profile, ``attention_gated_gaze``'s intervention rate on the tuning seeds."""
    random_mean_duration_s: float | None = None
    """``random_gating``: mean intervention length, ``attention_gated_gaze``'s on the tuning seeds (s).
    ``null`` re-derives it and every profile's ``random_rate`` (the tuning's gaze flights)."""
    guardian_weight: float = 50.0
    """``Q_G / Q_h`` of the cooperative QP: with ``I = 1`` the guardian holds ~98% of the authority."""
    horizon: int = 10
    """Cooperative QP horizon (steps)."""

    def __post_init__(self) -> None:
        for name in ("d_f", "d_f_saliency", "ttc_threshold_s", "random_mean_duration_s"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"gating.{name} must be positive or null (tune it). Got {v}.")
        if self.blend_alpha is not None and not 0.0 <= self.blend_alpha < 1.0:
            raise ValueError(f"gating.blend_alpha must be in [0, 1) or null. Got {self.blend_alpha}.")
        if not 0.0 < self.d_off_ratio <= 1.0:
            raise ValueError(f"gating.d_off_ratio must be in (0, 1]. Got {self.d_off_ratio}.")
        for name, rate in self.random_rate.items():
            if not 0.0 <= rate < 1.0:
                raise ValueError(f"gating.random_rate[{name!r}] must be in [0, 1). Got {rate}.")

    def tuned(self) -> bool:
        """Whether every tunable value is set."""
        return None not in (self.d_f, self.d_f_saliency, self.ttc_threshold_s, self.blend_alpha,
                            self.random_mean_duration_s)


@dataclass
class TuningConfig:
    """Threshold tuning on seeds no evaluation, training or validation uses.

    Each gate's value minimizes ``risk + intervention_cost * intervention_rate`` over the
    profiles on these seeds: a crash costs as much as ``1 / intervention_cost`` flights under
    full guardian control, so no gate wins by simply taking the stick all the time.
    """

    first_seed: int = 3000
    rounds: int = 5
    d_f: list[float] = field(default_factory=lambda: [0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7])
    d_f_saliency: list[float] = field(default_factory=lambda: [0.025, 0.05, 0.075, 0.1, 0.15, 0.2, 0.3])
    """``f_R``'s switch: its saliency center stays nearer the guardian's than gaze does (both
    networks look at the same features), so its grid reaches lower than ``d_f``'s."""
    ttc_threshold_s: list[float] = field(default_factory=lambda: [1.0, 1.5, 2.5, 3.5, 5.0])
    blend_alpha: list[float] = field(default_factory=lambda: [0.25, 0.5, 0.75])
    intervention_cost: float = 0.5


@dataclass
class SweepConfig:
    """The ``d_f`` trade-off of the paper's discussion: risk against intervention rate."""

    d_f: list[float] = field(default_factory=lambda: [0.05, 0.1, 0.15, 0.2, 0.3, 0.5])
    rounds: int = 10
    """Seeds ``first_seed .. first_seed + rounds - 1`` of the evaluation (0: no sweep)."""


@dataclass
class AnalysisConfig:
    """CfC-vs-LSTM saliency analysis (the paper's "robustness of the visual attention maps")."""

    seeds: list[int] = field(default_factory=lambda: [0, 1])
    """Expert flights whose frames with a visible waypoint are analysed."""
    every: int = 5
    """Take every this many frames."""
    max_waypoint_px: int = 60
    """Frames where the waypoint covers more pixels (about 10% of the 19x33 image: the aircraft
    is about to fly through it) are left out: any map would score near 1 on them."""
    radius_px: float = 3.0
    """Saliency mass counted within this many pixels of the waypoint's pixels."""
    noise_std: float = 0.05
    """Observation noise for the stability (SSIM) measure."""
    noise_draws: int = 4
    examples: int = 4
    """Frames shown side by side in ``saliency_cfc_vs_lstm.png``."""


@dataclass
class VideoConfig:
    """One flight filmed: observation with saliency, gaze, intervention flag and chase view."""

    enabled: bool = True
    profile: str = "intermediate_busy"
    condition: str = "attention_gated_gaze"
    seed: int | None = None
    """None: the first evaluation seed."""
    path: str = "flight.mp4"
    chase_view: bool = True


@dataclass
class ExperimentConfig:
    """The paper's simulation experiment and the baselines it did not run.

    Evaluation seeds are ``first_seed .. first_seed + rounds - 1`` for every profile and
    condition (paired flights: the same canyons and the same pilot noise with and without
    the guardian). Seeds ``paper_first_seed ..`` (``paper_rounds`` of them) are the paper's
    protocol (10 rounds).
    """

    env_id: str = CANYON_RUN_ID
    env_kwargs: dict[str, Any] = field(
        default_factory=lambda: {"mode": "regular", "aircraft": "f16", "control_rate": 20.0}
    )
    guardian: str = "canyon_cfc"
    """The guardian ``f_G``: a shipped policy name or a saved-policy folder."""
    guardian_lstm: str | None = "canyon_lstm"
    """The LSTM baseline (attention analysis only; null: none, the analysis is skipped)."""
    pilot_model: str | None = "canyon_pilot_intermediate"
    """The pilot-imitation network ``f_R`` of ``attention_gated_saliency`` (null: none; then
    that condition cannot be flown)."""
    profiles: list[str] = field(default_factory=lambda: [
        "novice_overloaded", "novice", "intermediate_busy", "intermediate", "proficient", "veteran"])
    conditions: list[str] = field(default_factory=lambda: list(CONDITIONS))
    first_seed: int = 0
    rounds: int = 50
    paper_rounds: int = 10
    paper_first_seed: int = 0
    """The paper's protocol is seeds ``paper_first_seed .. + paper_rounds - 1`` (fixed, so a run
    split by seed ranges and merged reports the same protocol table as one run)."""
    gating: GatingConfig = field(default_factory=GatingConfig)
    tuning: TuningConfig = field(default_factory=TuningConfig)
    sweep: SweepConfig = field(default_factory=SweepConfig)
    analysis: AnalysisConfig = field(default_factory=AnalysisConfig)
    video: VideoConfig = field(default_factory=VideoConfig)
    tuning_table: str | None = None
    """The ``tuning.json`` that chose the recipe's gating values, copied into the results."""
    out: str = "outputs/experiment"
    workers: int = 1
    """Processes flying cells (condition x profile) in parallel."""
    plots: bool = True
    progress: bool = True
    tune_only: bool = False
    """Stop after writing ``tuning.json`` (how the recipe's gating values were chosen)."""

    def __post_init__(self) -> None:
        unknown = [c for c in self.conditions if c not in CONDITIONS]
        if unknown:
            raise ValueError(f"conditions must be among {list(CONDITIONS)}. Got unknown {unknown}.")
        env = experiment_env(self.env_id)
        if "attention_gated_saliency" in self.conditions and not self.pilot_model:
            raise ValueError("conditions: attention_gated_saliency needs pilot_model (the pilot-imitation "
                             f"network f_R, a shipped name or a saved-policy folder); {env.name} has none set. "
                             "Set --pilot_model=... or leave the condition out.")
        if "risk_filter" in self.conditions and env.ttc is None:
            raise ValueError(f"conditions: risk_filter needs a time to collision, which {env.name} does not "
                             "provide; leave the condition out.")
        if "random_gating" in self.conditions and "attention_gated_gaze" not in self.conditions \
                and not self.gating.random_rate:
            raise ValueError("conditions: random_gating matches attention_gated_gaze's rate; include "
                             "attention_gated_gaze or set gating.random_rate.")
        if self.rounds < 1:
            raise ValueError(f"rounds must be >= 1. Got {self.rounds}.")
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1. Got {self.workers}.")
        if not self.profiles:
            raise ValueError("profiles must name at least one pilot profile.")
        known = pilot_names()
        unknown_profiles = [p for p in self.profiles if p not in known]
        if unknown_profiles:
            raise ValueError(f"profiles must be pilot names of guardian_policy.pilots {known}. "
                             f"Got unknown {unknown_profiles}.")
        lo, hi = self.first_seed, self.first_seed + self.rounds
        t_lo, t_hi = self.tuning.first_seed, self.tuning.first_seed + self.tuning.rounds
        if lo < t_hi and t_lo < hi:
            raise ValueError(f"evaluation seeds {lo}..{hi - 1} overlap the tuning seeds {t_lo}..{t_hi - 1}.")
        env.check_seeds(range(lo, hi), "evaluation")
        env.check_seeds(range(t_lo, t_hi), "tuning")

    @property
    def seeds(self) -> list[int]:
        return list(range(self.first_seed, self.first_seed + self.rounds))

    @property
    def control_rate(self) -> float:
        """Control steps per second (Hz): ``env_kwargs["control_rate"]`` or the env's default."""
        return float(self.env_kwargs.get("control_rate", experiment_env(self.env_id).default_control_rate))
