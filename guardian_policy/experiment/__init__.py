"""The paper experiment (``guardian-policy experiment``): conditions, statistics, reports.

Episode records from the runner become ``results.json`` / ``results.md``
(:func:`write_results`; schema in :mod:`guardian_policy.experiment.results`), partial runs
are merged with :func:`merge_runs`, figures are drawn by the ``plot_*`` functions.

- :mod:`~guardian_policy.experiment.envs`: how the experiment reads an env's
  :class:`~guardian_policy.envs.EnvSpec` (CanyonRun, ForestTarget, a user's env).
- :mod:`~guardian_policy.experiment.stats`: bootstrap intervals, Fisher and Mann-Whitney tests,
  effect sizes; ``wilson_interval`` (from :mod:`guardian_policy.utils.stats`): one rate's
  Wilson score interval.
- :mod:`~guardian_policy.experiment.summary`: per-condition figures, the paper's numbers.
- :mod:`~guardian_policy.experiment.results`: writing a run folder.
- :mod:`~guardian_policy.experiment.merge`: merging run folders.
- :mod:`~guardian_policy.experiment.report`: Markdown tables.
- :mod:`~guardian_policy.experiment.plots`: PNG figures.
- :mod:`~guardian_policy.experiment.attention_signals`: what the gaze and ``f_R``'s saliency
  tell the switch of a distracted pilot and of a coming crash, on the same flights.
"""

from guardian_policy.experiment.envs import PAPERS, experiment_env
from guardian_policy.experiment.merge import merge_runs
from guardian_policy.experiment.plots import (
    plot_conditions,
    plot_field_figures,
    plot_saliency_pairs,
    plot_timeline,
    plot_tradeoff,
)
from guardian_policy.experiment.report import markdown_report
from guardian_policy.experiment.results import build_results, write_results
from guardian_policy.experiment.stats import bootstrap_ci, fisher_exact_p, mann_whitney_p
from guardian_policy.experiment.summary import (
    CONDITIONS,
    FIELD_FIGURES,
    PAPER,
    PAPER_FIELD,
    summarize,
    sweep_summary,
    to_jsonable,
)
from guardian_policy.utils.stats import wilson_interval

__all__ = [
    "CONDITIONS",
    "FIELD_FIGURES",
    "PAPER",
    "PAPERS",
    "PAPER_FIELD",
    "bootstrap_ci",
    "build_results",
    "experiment_env",
    "fisher_exact_p",
    "mann_whitney_p",
    "markdown_report",
    "merge_runs",
    "plot_conditions",
    "plot_field_figures",
    "plot_saliency_pairs",
    "plot_timeline",
    "plot_tradeoff",
    "summarize",
    "sweep_summary",
    "to_jsonable",
    "wilson_interval",
    "write_results",
]
