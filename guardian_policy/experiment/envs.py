"""How the experiment reads an env's :class:`~guardian_policy.envs.EnvSpec`.

The runner, the summary, the report and the plots name no env: what differs between
CanyonRun (the paper's simulation experiment), ForestTarget (its real-drone protocol,
simulated) and a user's env is that env's registered record, looked up by the recipe's
``env_id`` (:func:`experiment_env`). This module adds the experiment's side of it: the
paper's table each record names (:data:`PAPERS`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from guardian_policy.envs.spec import EnvSpec, env_spec
from guardian_policy.experiment.summary import FIELD_FIGURES, PAPER, PAPER_FIELD

PAPERS: dict[str, Mapping[str, Any]] = {"simulation": PAPER, "field": PAPER_FIELD}
"""``EnvSpec.paper`` -> the paper's numbers shown beside the results."""


def experiment_env(env_id: str) -> EnvSpec:
    """The record of ``env_id``, checked for what the experiment reads from it.

    Raises:
        ValueError: no record (see :func:`~guardian_policy.envs.env_spec`), or its
            ``figures`` / ``paper`` are not ones the experiment knows.
    """
    spec = env_spec(env_id)
    unknown = [f for f in spec.figures if f not in FIELD_FIGURES]
    if unknown:
        raise ValueError(f"{spec.name}'s EnvSpec.figures must be among {list(FIELD_FIGURES)}. Got {unknown}.")
    if spec.paper is not None and spec.paper not in PAPERS:
        raise ValueError(f"{spec.name}'s EnvSpec.paper must be one of {sorted(PAPERS)} or None. Got {spec.paper!r}.")
    return spec


def paper_of(spec: EnvSpec) -> Mapping[str, Any]:
    """The paper's numbers shown beside ``spec``'s results (empty where it names none)."""
    return PAPERS.get(spec.paper, {})
