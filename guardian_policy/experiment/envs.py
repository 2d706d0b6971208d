"""What the experiment needs to know about an env: one small description per env.

The runner, the summary, the report and the plots name no env; what differs between
CanyonRun (the paper's simulation experiment) and ForestTarget (its real-drone protocol,
simulated) is an :class:`ExperimentEnv`, looked up by the recipe's ``env_id``
(:func:`experiment_env`):

======================  ==============================  ===================================
field                   CanyonRun                       ForestTarget
======================  ==============================  ===================================
``image_key``           ``"raycast"`` (3 x 19 x 33)     ``"image"`` (3 x 144 x 256 RGB)
``default_control_rate``  20 Hz                         10 Hz
episode-record fields   ``distance``, ``caught``,       ``success``, ``max_deviation``,
                        ``total``                       ``max_speed``, ``distance_to_target``,
                                                        ``time``, ``start``, ``season``
``figures``             none beyond the common ones     ``success_rate``, ``max_deviation``,
                                                        ``max_speed`` (+ p-values)
``paper``               :data:`~.summary.PAPER`         :data:`~.summary.PAPER_FIELD`
``reset_options(seed)``  None (the seed decides)        the start point and season schedule
``ttc``                 ray-image depth                 the info's nearest trees
``action_names``        roll, pitch                     forward, right, up, yaw rate
attention analysis      CfC vs LSTM on waypoints        none (no LSTM, no waypoint mask)
video                   ray image x16                   RGB x2
======================  ==============================  ===================================

ForestTarget's schedule (:func:`forest_reset_options`) is a function of the seed alone, so
a seed flies the same start and season in every condition and every profile (paired
flights, as in the canyon) and in any split of the seed range (merging stays exact).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from guardian_policy.experiment.summary import FIELD_FIGURES, PAPER, PAPER_FIELD

FOREST_SEASONS = ("spring", "autumn", "winter")
"""ForestTarget's seasons (``guardian_policy.envs.forest.world.SEASONS``, not imported: the
experiment layer does not load an env to describe it)."""
FOREST_STARTS = 4


def canyon_record_fields(info: Mapping[str, Any]) -> dict[str, Any]:
    """CanyonRun's fields of an episode record (from the last step's info)."""
    return {
        "distance": float(info.get("distance", 0.0)),
        "caught": int(info.get("waypoints_caught", 0)),
        "total": int(info.get("waypoints_total", 0)),
    }


def info_record_fields(info: Mapping[str, Any]) -> dict[str, Any]:
    """The :data:`guardian_policy.pilots.flight.INFO_FIELDS` the info reports (what the
    evaluation's records hold): ForestTarget's ``success``, ``max_deviation``, ...."""
    from guardian_policy.pilots.flight import info_figures

    return info_figures(info)


def forest_reset_options(seed: int) -> dict[str, Any]:
    """ForestTarget's start point and season for ``seed``: the paper's four start points.

    ``start = seed % 4`` and ``season = SEASONS[(seed + seed // 4) % 3]``: any 4
    consecutive seeds fly the four start points once each, and any 12 consecutive seeds
    fly each (start, season) pair once. The paper's 8 flights per condition (seeds 0..7)
    fly every start twice, in spring/autumn/winter 3/2/3 times.
    """
    s = int(seed)
    return {"start": s % FOREST_STARTS, "season": FOREST_SEASONS[(s + s // FOREST_STARTS) % 3]}


def _no_options(seed: int) -> None:
    return None


@dataclass(frozen=True)
class ExperimentEnv:
    """The env-specific parts of the experiment (see the module docstring)."""

    env_id: str
    name: str
    """Short name for titles (``"CanyonRun"``)."""
    image_key: str
    """The entry of the env's Dict observation the guardian sees."""
    default_control_rate: float
    """The env's control rate (Hz) when ``env_kwargs`` sets no ``control_rate``."""
    record_fields: Callable[[Mapping[str, Any]], dict[str, Any]]
    """Last info -> the env's fields of the episode record (in record order)."""
    figures: tuple[str, ...] = ()
    """:data:`~.summary.FIELD_FIGURES` summarized per condition (with their tests)."""
    paper: Mapping[str, Any] = field(default_factory=lambda: PAPER)
    """The paper's numbers shown beside the results (``results.json["paper"]``)."""
    reset_options: Callable[[int], dict[str, Any] | None] = _no_options
    """Seed -> ``env.reset`` options (None: the seed alone decides)."""
    ttc: str | None = "raycast"
    """``risk_filter``'s time to collision: ``"raycast"`` (the ray image's depth channel,
    :class:`~guardian_policy.coop.gates.TimeToCollisionGate`), ``"obstacles"`` (the info's
    nearest obstacles, :class:`~guardian_policy.coop.gates.ObstacleTimeToCollisionGate`)
    or None (no ``risk_filter``)."""
    action_names: tuple[str, ...] = ("roll", "pitch")
    """Action components, as the timeline plot labels them."""
    attention_analysis: bool = True
    """Whether the CfC-vs-LSTM saliency analysis applies (ray images with a waypoint mask)."""
    video_image: str = "raycast"
    """How the flight video draws the observation (:func:`guardian_policy.apps.video.compose_frame`)."""
    video_scale: int = 16
    """Display pixels per observation pixel in the video."""
    reserved_seeds: tuple[tuple[int, int, str], ...] = ()
    """``(first, last, use)`` seed ranges of training, validation and identification
    (:mod:`guardian_policy.training.config`'s table): no experiment flight may use them."""

    def __post_init__(self) -> None:
        unknown = [f for f in self.figures if f not in FIELD_FIGURES]
        if unknown:
            raise ValueError(f"figures must be among {list(FIELD_FIGURES)}. Got {unknown}.")
        if self.ttc not in (None, "raycast", "obstacles"):
            raise ValueError(f"ttc must be 'raycast', 'obstacles' or None. Got {self.ttc!r}.")

    def check_seeds(self, seeds: range, what: str) -> None:
        """Raise ValueError when ``seeds`` meet a reserved range."""
        for first, last, use in self.reserved_seeds:
            if seeds.start <= last and first < seeds.stop:
                raise ValueError(f"{what} seeds {seeds.start}..{seeds.stop - 1} overlap {self.name}'s "
                                 f"{use} seeds {first}..{last}; see the seeds table of "
                                 "guardian_policy.training.config.")


CANYON = ExperimentEnv(
    env_id="guardian_policy/CanyonRun-v0", name="CanyonRun", image_key="raycast",
    default_control_rate=20.0, record_fields=canyon_record_fields,
    reserved_seeds=((1000, 1087, "expert demonstration"), (1200, 1999, "DAgger"),
                    (2000, 2049, "pilot demonstration"), (5000, 5099, "validation"),
                    (10_000, 19_999, "expert tuning"), (20_000, 20_999, "model identification")),
)

FOREST = ExperimentEnv(
    env_id="guardian_policy/ForestTarget-v0", name="ForestTarget", image_key="image",
    default_control_rate=10.0, record_fields=info_record_fields,
    figures=("max_deviation", "max_speed", "success_rate"), paper=PAPER_FIELD,
    reset_options=forest_reset_options, ttc="obstacles",
    action_names=("forward", "right", "up", "yaw rate"), attention_analysis=False,
    video_image="rgb", video_scale=2,
    reserved_seeds=((3000, 3095, "expert demonstration"), (3200, 3247, "pilot demonstration"),
                    (5100, 5199, "validation"),
                    (10_000, 29_999, "expert tuning"), (30_000, 30_099, "model identification")),
)

ENVS: dict[str, ExperimentEnv] = {e.env_id: e for e in (CANYON, FOREST)}
"""The envs the experiment knows, by gymnasium id."""


def experiment_env(env_id: str) -> ExperimentEnv:
    """The description of ``env_id``; ValueError naming the known ones otherwise."""
    if env_id not in ENVS:
        raise ValueError(f"env_id must be one of {sorted(ENVS)} (guardian_policy.experiment.envs.ENVS "
                         f"describes each). Got {env_id!r}.")
    return ENVS[env_id]
