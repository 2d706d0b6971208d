"""What each attention signal tells the switch (``experiment.attention_signals``): the step
table's events by hand, the AUROC against a count over all pairs, and a flight in which
``f_R`` is the guardian itself, so that its saliency center is the guardian's at every step."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from guardian_policy.experiment.attention_signals import (
    UNKNOWN,
    fly_profile,
    main,
    signal_figures,
    step_table,
)
from guardian_policy.experiment.config import ExperimentConfig
from guardian_policy.policies import GuardianConfig, GuardianPolicy
from guardian_policy.utils.recipes import parse_recipe

REPO = Path(__file__).resolve().parents[1]
RECIPE = str(REPO / "recipes" / "experiment_forest.yaml")


def _flight(t: int, crash: bool, gaze=None, saliency=None, distracted=None) -> dict:
    return {"crash": crash, "dt": 0.1, "gaze": np.zeros(t) if gaze is None else np.asarray(gaze, float),
            "saliency": np.zeros(t) if saliency is None else np.asarray(saliency, float),
            "distracted": np.zeros(t, bool) if distracted is None else np.asarray(distracted, bool)}


def test_a_crash_is_ahead_on_the_steps_within_the_horizon_of_the_last_one():
    crashed, landed = _flight(10, True), _flight(6, False)
    crashed["gaze"][4] = np.nan  # the guardian's center unknown on that step: left out
    table = step_table([crashed, landed], horizon_s=0.25)
    assert table["flight"].tolist() == [0] * 9 + [1] * 6
    # steps left 2, 1, 0 are less than 0.25 s before the crash
    assert table["crash_ahead"].tolist() == [False] * 6 + [True] * 3 + [False] * 6


def _pair_auroc(x: np.ndarray, y: np.ndarray) -> float:
    gt = (x[:, None] > y[None, :]).mean()
    eq = (x[:, None] == y[None, :]).mean()
    return float(gt + 0.5 * eq)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([0.0, 0.1, 0.5, UNKNOWN]), st.booleans(), st.booleans()),
                min_size=4, max_size=40))
def test_auroc_is_the_share_of_event_non_event_pairs_the_signal_orders(rows):
    values = np.array([r[0] for r in rows])
    event = np.array([r[1] for r in rows])
    if event.all() or not event.any():
        event[0] = not event[0]
    table = {"flight": np.arange(len(rows)) % 3, "gaze": values, "saliency": values[::-1].copy(),
             "distracted": event, "crash_ahead": ~event}
    fig = signal_figures(table, {"gaze": 0.4, "saliency": 0.3}, n_boot=50)
    for signal, x in (("gaze", values), ("saliency", values[::-1])):
        d = fig["distracted"][signal]
        assert d["auroc"] == pytest.approx(_pair_auroc(x[event], x[~event]))
        assert d["auroc_ci"][0] <= d["auroc_ci"][1]
        threshold = 0.4 if signal == "gaze" else 0.3
        assert d["above_threshold_with"] == pytest.approx((x[event] > threshold).mean())
        assert d["above_threshold_without"] == pytest.approx((x[~event] > threshold).mean())
        # the other event is the complement: the AUROC mirrors
        assert fig["crash_ahead"][signal]["auroc"] == pytest.approx(1 - d["auroc"])


def test_with_the_guardian_as_f_R_the_saliency_distance_is_zero_at_every_step(tmp_path):
    root = tmp_path / "cfc"
    torch.manual_seed(0)
    GuardianPolicy(GuardianConfig(preset="drone", image_shape=(3, 72, 128), action_dim=4,
                                  action_low=[-1.0] * 4, action_high=[1.0] * 4,
                                  state_indices=[3, 4, 5, 6, 7, 9], fps=10.0)).save_pretrained(root)
    args = [RECIPE, f"--guardian={root}", f"--pilot_model={root}", "--profiles=[novice_overloaded]",
            "--env_kwargs={resolution: [72, 128], control_rate: 10.0, max_time: 2.0}"]
    cfg = parse_recipe(ExperimentConfig, args)
    flights = fly_profile(cfg, "novice_overloaded", [0, 1])
    for f in flights:
        assert len(f["gaze"]) == len(f["saliency"]) == len(f["distracted"]) > 10
        # f_R is the guardian, fed the same frames and carrying its own state: the same center
        np.testing.assert_array_equal(f["saliency"], 0.0)
        assert ((f["gaze"] >= 0) & (f["gaze"] <= 2 ** 0.5) | (f["gaze"] == UNKNOWN)).all()
    out = tmp_path / "signals.json"
    assert main([*args, "--rounds", "2", "--json", str(out), "--no-progress"]) == 0
    fig = json.loads(out.read_text())
    assert fig["flights"] == 2
    assert fig["all"]["steps"] == sum(len(f["gaze"]) for f in flights)


def test_bad_arguments_name_the_argument(capsys):
    assert main([RECIPE, "--rounds", "0", "--no-progress"]) == 2
    assert "rounds" in capsys.readouterr().err
