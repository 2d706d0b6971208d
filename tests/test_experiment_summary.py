"""Summaries, results files, merging, the Markdown report and the plots of the experiment."""

import json
import math
import random

import numpy as np
import pytest
from scipy.stats import fisher_exact, mannwhitneyu

from guardian_policy.experiment import (
    PAPER,
    markdown_report,
    merge_runs,
    plot_conditions,
    plot_field_figures,
    plot_saliency_pairs,
    plot_timeline,
    plot_tradeoff,
    summarize,
    sweep_summary,
    to_jsonable,
    write_results,
)

N_BOOT = 2000


def rec(condition, profile, seed, *, reward=0.5, crash_t=None, steps=100, rate=0.0,
        authority=0.0, onsets=(), caught=1, total=2, **more):
    """One episode record as the runner writes it."""
    return {"condition": condition, "profile": profile, "seed": seed, "reward": reward,
            "crash": crash_t is not None, "crash_time_s": crash_t, "steps": steps,
            "caught": caught, "total": total, "intervention_rate": rate,
            "authority_kept": authority, "intervention_onsets_s": list(onsets), **more}


def hand_records():
    return [
        # pilot alone: 3 of 4 crash
        rec("pilot_alone", "A", 0, reward=0.5, crash_t=10.0, caught=1, total=4),
        rec("pilot_alone", "A", 1, reward=1.0, steps=200, caught=4, total=4),
        rec("pilot_alone", "B", 0, reward=0.0, crash_t=20.0, steps=150, caught=0, total=4),
        rec("pilot_alone", "B", 1, reward=0.2, crash_t=5.0, steps=50, caught=1, total=4),
        # gaze-gated: onset before the pilot's crash / none / only after it
        rec("attention_gated_gaze", "A", 0, reward=0.9, rate=0.2, authority=0.1,
            onsets=[2.0, 7.5, 12.0], caught=3, total=4),
        rec("attention_gated_gaze", "A", 1, reward=1.1, steps=200, rate=0.5, authority=0.3,
            onsets=[1.0], caught=4, total=4),
        rec("attention_gated_gaze", "B", 0, reward=0.3, crash_t=25.0, steps=300, rate=0.0,
            authority=0.0, caught=2, total=4),
        rec("attention_gated_gaze", "B", 1, reward=0.8, steps=100, rate=1.0, authority=0.5,
            onsets=[6.0], caught=2, total=4),
        # guardian alone is profile-independent
        rec("guardian_alone", "-", 0, reward=0.7, rate=1.0, authority=0.4, onsets=[0.0]),
        rec("guardian_alone", "-", 1, reward=0.6, rate=1.0, authority=0.6, onsets=[0.0]),
        # unknown conditions go after the known ones, sorted
        rec("zzz_custom", "A", 0),
        rec("aaa_custom", "A", 0),
    ]


# ---------------------------------------------------------------- summarize


def test_summarize_hand_computed_figures():
    s = summarize(hand_records(), n_boot=N_BOOT)
    assert list(s["conditions"]) == ["pilot_alone", "guardian_alone", "attention_gated_gaze",
                                     "aaa_custom", "zzz_custom"]
    pa = s["conditions"]["pilot_alone"]
    assert pa["episodes"] == 4 and pa["crashes"] == 3
    assert pa["risk_level"] == pytest.approx(0.75)
    assert pa["reward_mean"] == pytest.approx(0.425)
    assert pa["reward_std"] == pytest.approx(np.std([0.5, 1.0, 0.0, 0.2], ddof=1))
    assert pa["waypoints_mean"] == pytest.approx((0.25 + 1 + 0 + 0.25) / 4)
    assert 0.0 <= pa["risk_ci"][0] <= 0.75 <= pa["risk_ci"][1] <= 1.0

    g = s["conditions"]["attention_gated_gaze"]
    assert g["risk_level"] == pytest.approx(0.25)
    # steps-weighted: (0.2*100 + 0.5*200 + 0*300 + 1*100) / 700, not the plain mean 0.425
    assert g["intervention_rate"] == pytest.approx(220 / 700)
    assert g["authority_kept"] == pytest.approx((0.1 * 100 + 0.3 * 200 + 0 + 0.5 * 100) / 700)
    # pilot crashes (A,0)@10, (B,0)@20, (B,1)@5: lead 10-7.5; no onset; onset 6 > 5.
    assert g["lead_time_n"] == 3 and g["lead_time_missed"] == 2
    assert g["lead_time_mean"] == pytest.approx(2.5)
    assert g["lead_time_median"] == pytest.approx(2.5)

    ga = s["conditions"]["guardian_alone"]
    # "-" records stand for every profile: leads 10, 20, 5
    assert (ga["lead_time_n"], ga["lead_time_missed"]) == (3, 0)
    assert ga["lead_time_mean"] == pytest.approx(35 / 3)
    assert ga["lead_time_median"] == pytest.approx(10.0)
    assert ga["intervention_rate"] == pytest.approx(1.0)

    # the pilot alone never intervenes: every crash of its own is missed, no lead time
    assert pa["lead_time_n"] == 3 and pa["lead_time_missed"] == 3
    assert math.isnan(pa["lead_time_median"])

    one = s["conditions"]["zzz_custom"]
    assert one["reward_std"] == 0.0 and one["reward_ci"] == [0.5, 0.5]


def test_summarize_tests_against_pilot_alone():
    s = summarize(hand_records(), n_boot=N_BOOT)
    assert "pilot_alone" not in s["tests"]
    assert set(s["tests"]) == set(s["conditions"]) - {"pilot_alone"}
    t = s["tests"]["attention_gated_gaze"]
    assert t["p_risk"] == pytest.approx(fisher_exact([[1, 3], [3, 1]])[1])
    assert t["p_risk"] == pytest.approx(17 / 35)
    assert t["p_reward"] == pytest.approx(
        mannwhitneyu([0.9, 1.1, 0.3, 0.8], [0.5, 1.0, 0.0, 0.2]).pvalue)


def test_every_test_has_its_effect_sizes():
    t = summarize(hand_records(), n_boot=N_BOOT)["tests"]["attention_gated_gaze"]
    # crashes 1 of 4 against 3 of 4
    assert t["risk_difference"] == pytest.approx(-0.5) and t["relative_risk"] == pytest.approx(1 / 3)
    x, y = [0.9, 1.1, 0.3, 0.8], [0.5, 1.0, 0.0, 0.2]
    gt = sum(a > b for a in x for b in y) - sum(a < b for a in x for b in y)
    assert t["reward_cliffs_delta"] == pytest.approx(gt / 16)
    assert t["reward_hl_shift"] == pytest.approx(np.median([a - b for a in x for b in y]))
    for key in ("risk_difference", "relative_risk", "reward_cliffs_delta"):
        lo, hi = t[key + "_ci"]
        assert lo <= hi
    lo, hi = t["reward_hl_ci"]
    assert lo <= t["reward_hl_shift"] <= hi
    # the guardian alone flies a seed once, the pilot twice: a seed's flights are drawn together
    g = summarize(hand_records(), n_boot=N_BOOT)["tests"]["guardian_alone"]
    assert g["risk_difference"] == pytest.approx(-0.75) and g["relative_risk"] == 0.0


def _controls_records():
    recs = [r for r in hand_records() if r["condition"] in ("pilot_alone", "attention_gated_gaze")]
    crashes = {"random_gating": (10.0, None, None, None), "gaze_presence_gating": (10.0, 9.0, None, 4.0),
               "gaze_distance_only": (None, None, None, None)}
    for cond, crash in crashes.items():
        for (profile, seed), crash_t in zip([("A", 0), ("A", 1), ("B", 0), ("B", 1)], crash, strict=True):
            recs.append(rec(cond, profile, seed, reward=0.1 * seed + 0.3, crash_t=crash_t))
    return recs


def test_the_gating_controls_are_tested_against_the_gaze_switch_too():
    s = summarize(_controls_records(), n_boot=N_BOOT)
    assert set(s["tests"]) == {"attention_gated_gaze", "random_gating", "gaze_presence_gating",
                               "gaze_distance_only"}
    assert list(s["tests_vs_gaze"]) == ["random_gating", "gaze_presence_gating", "gaze_distance_only"]
    # attention_gated_gaze crashes 1 of 4; gaze_presence_gating 3 of 4
    v = s["tests_vs_gaze"]["gaze_presence_gating"]
    assert v["p_risk"] == pytest.approx(fisher_exact([[3, 1], [1, 3]])[1])
    assert v["risk_difference"] == pytest.approx(0.5) and v["relative_risk"] == pytest.approx(3.0)
    assert v["p_reward"] == pytest.approx(
        mannwhitneyu([0.3, 0.4, 0.3, 0.4], [0.9, 1.1, 0.3, 0.8]).pvalue)
    assert s["tests"]["gaze_presence_gating"]["risk_difference"] == pytest.approx(0.0)
    none = s["tests_vs_gaze"]["gaze_distance_only"]
    assert none["relative_risk"] == 0.0 and none["risk_difference"] == pytest.approx(-0.25)
    # without the gaze switch there is nothing to test the controls against
    recs = [r for r in _controls_records() if r["condition"] != "attention_gated_gaze"]
    assert summarize(recs, n_boot=N_BOOT)["tests_vs_gaze"] == {}


def test_summarize_profiles():
    prof = summarize(hand_records(), n_boot=N_BOOT)["profiles"]
    assert list(prof["guardian_alone"]) == ["-"]
    assert prof["guardian_alone"]["-"]["episodes"] == 2
    assert prof["pilot_alone"]["A"] == {"episodes": 2, "risk_level": 0.5, "reward_mean": 0.75}
    assert prof["pilot_alone"]["B"]["risk_level"] == 1.0


def test_summarize_only_conditions_flown_and_no_tests_without_baseline():
    recs = [r for r in hand_records() if r["condition"] == "attention_gated_gaze"]
    s = summarize(recs, n_boot=N_BOOT)
    assert list(s["conditions"]) == ["attention_gated_gaze"]
    assert s["tests"] == {}
    assert s["conditions"]["attention_gated_gaze"]["lead_time_n"] == 0
    assert s["paper"] == PAPER


def test_summarize_independent_of_record_order():
    recs = hand_records()
    shuffled = recs[:]
    random.Random(3).shuffle(shuffled)
    assert summarize(recs, n_boot=N_BOOT) == summarize(shuffled, n_boot=N_BOOT)


def test_summarize_rejects_bad_records():
    with pytest.raises(ValueError, match=r"records\[0\].*reward"):
        summarize([{"condition": "x", "profile": "A", "seed": 0, "crash": False, "steps": 1}])
    bad = rec("pilot_alone", "A", 0)
    bad["crash"] = True  # crashed but no crash_time_s
    with pytest.raises(ValueError, match="crash_time_s"):
        summarize([bad])
    with pytest.raises(ValueError, match="n_boot"):
        summarize(hand_records(), n_boot=0)


def test_to_jsonable_strict_json():
    obj = {"a": np.float32(1.5), "b": float("nan"), "c": np.array([1.0, np.inf]),
           "d": (np.int64(3), np.bool_(True)), 4: None}
    out = to_jsonable(obj)
    assert out == {"a": 1.5, "b": None, "c": [1.0, None], "d": [3, True], "4": None}
    json.dumps(to_jsonable(summarize(hand_records(), n_boot=N_BOOT)), allow_nan=False)


def test_sweep_summary_groups_by_d_f():
    recs = [rec("attention_gated_gaze", "A", s, d_f=d, crash_t=3.0 if s < k else None,
                rate=r, steps=st)
            for d, k in ((0.3, 2), (0.1, 0)) for s, r, st in ((0, 0.1, 100), (1, 0.4, 300),
                                                                (2, 0.0, 100), (3, 0.2, 100))]
    rows = sweep_summary(recs, n_boot=N_BOOT)
    assert [r["d_f"] for r in rows] == [0.1, 0.3]
    assert [r["risk_level"] for r in rows] == [0.0, 0.5]
    assert rows[0]["episodes"] == 4
    assert rows[0]["intervention_rate"] == pytest.approx((10 + 120 + 0 + 20) / 600)
    assert rows[0]["risk_ci"] == [0.0, 0.0]
    with pytest.raises(ValueError, match="d_f"):
        sweep_summary([rec("attention_gated_gaze", "A", 0)])


# ---------------------------------------------------------------- results and merge


def full_run(seeds):
    recs, sweep = [], []
    rng = np.random.default_rng(0)
    for s in range(8):
        for cond in ("pilot_alone", "attention_gated_gaze", "linear_blend"):
            for p in ("cautious", "distracted"):
                crash = rng.random() < (0.5 if cond == "pilot_alone" else 0.25)
                recs.append(rec(cond, p, s, reward=float(rng.random()),
                                crash_t=float(rng.uniform(5, 30)) if crash else None,
                                steps=int(rng.integers(50, 300)), rate=float(rng.random()),
                                authority=float(rng.random()),
                                onsets=sorted(rng.uniform(0, 30, 2).tolist())))
        recs.append(rec("guardian_alone", "-", s, reward=float(rng.random()), rate=1.0))
        for d in (0.1, 0.2):
            sweep.append(rec("attention_gated_gaze", "cautious", s, d_f=d,
                             crash_t=2.0 if rng.random() < d else None, rate=float(rng.random())))
    keep = set(seeds)
    return [r for r in recs if r["seed"] in keep], [r for r in sweep if r["seed"] in keep]


def config(first, rounds, **over):
    return {"first_seed": first, "rounds": rounds, "profiles": ["cautious", "distracted"],
            "env": {"mode": "regular", "aircraft": "f16"}, "d_f": 0.15, **over}


def seeds_of(values):
    return {"first": min(values), "rounds": len(values), "values": list(values)}


def test_merge_of_split_runs_equals_one_run(tmp_path):
    recs, sweep = full_run(range(8))
    whole = write_results(tmp_path / "whole", recs, sweep, config(0, 8), seeds_of(range(8)),
                          {"package_version": "0.1.0"}, n_boot=N_BOOT)
    for name, vals in (("a", range(0, 3)), ("b", range(3, 8))):
        r, sw = full_run(vals)
        write_results(tmp_path / name, r, sw, config(vals[0], len(vals)), seeds_of(vals),
                      {"package_version": "0.1.0"}, n_boot=N_BOOT)
    merged = merge_runs([tmp_path / "b", tmp_path / "a"], tmp_path / "merged")
    assert merged == whole
    for f in ("results.json", "results.md"):
        assert (tmp_path / "merged" / f).read_text() == (tmp_path / "whole" / f).read_text()
    lines = (tmp_path / "merged" / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == len(recs)
    assert len((tmp_path / "merged" / "sweep.jsonl").read_text().splitlines()) == len(sweep)
    assert whole["sweep"] and whole["tests"]


@pytest.mark.parametrize("over, key", [({"d_f": 0.2}, "config.d_f"),
                                       ({"env": {"mode": "hard", "aircraft": "f16"}},
                                        "config.env.mode")])
def test_merge_refuses_differing_configs(tmp_path, over, key):
    for name, vals, cfg in (("a", [0], config(0, 1)), ("b", [1], config(1, 1, **over))):
        r, sw = full_run(vals)
        write_results(tmp_path / name, r, sw, cfg, seeds_of(vals), n_boot=50)
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        merge_runs([tmp_path / "a", tmp_path / "b"], tmp_path / "m")


def test_merge_refuses_duplicate_records(tmp_path):
    r, sw = full_run([0, 1])
    write_results(tmp_path / "a", r, sw, config(0, 2), seeds_of([0, 1]), n_boot=50)
    r, sw = full_run([1, 2])
    write_results(tmp_path / "b", r, sw, config(1, 2), seeds_of([1, 2]), n_boot=50)
    with pytest.raises(ValueError, match="Duplicate episode record.*'pilot_alone', 'cautious', 1"):
        merge_runs([tmp_path / "a", tmp_path / "b"], tmp_path / "m")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="empty has no episodes.jsonl"):
        merge_runs([tmp_path / "a", tmp_path / "empty"], tmp_path / "m")


# ---------------------------------------------------------------- report and plots


def test_markdown_report_rows(tmp_path):
    recs, sweep = full_run(range(3))
    res = write_results(tmp_path, recs, sweep, config(0, 3), seeds_of(range(3)), n_boot=50)
    md = markdown_report(res)
    assert md == (tmp_path / "results.md").read_text()
    for cond in res["conditions"]:
        assert f"| `{cond}` |" in md
    assert "| paper: human | – | 0.31 ± 0.38 | 46.0%" in md
    assert "| paper: with guardian | – | 0.49 ± 0.47 | 23.0%" in md
    assert "| `cautious` |" in md and "| `-` |" in md  # profile table rows
    assert "## Threshold sweep" in md and "| 0.2 | `attention_gated_gaze` |" in md
    assert "lower = more pilot authority" in md
    assert "| p_risk | risk diff [95% CI] | relative risk [95% CI] | p_reward | Cliff's δ reward" in md
    assert "## Controls against" not in md  # no control flown


def test_markdown_report_controls_table(tmp_path):
    res = write_results(tmp_path, _controls_records(), None, config(0, 2), seeds_of(range(2)), n_boot=50)
    md = markdown_report(res)
    table = md.split("## Controls against `attention_gated_gaze`")[1].split("##")[0]
    rows = [line for line in table.splitlines() if line.startswith("| `")]
    assert [r.split(" | ")[0] for r in rows] == ["| `random_gating`", "| `gaze_presence_gating`",
                                                 "| `gaze_distance_only`"]
    # gaze_presence_gating: 75% against 25%, +50 points, three times the risk
    assert "| 75.0% |" in rows[1] and "| +50.0%" in rows[1] and "| 3.00" in rows[1]
    assert json.loads((tmp_path / "results.json").read_text())["tests_vs_gaze"]["gaze_distance_only"]


def _is_png(path):
    data = path.read_bytes()
    return len(data) > 1000 and data[:8] == b"\x89PNG\r\n\x1a\n"


def test_plots_write_pngs(tmp_path):
    recs, sweep = full_run(range(3))
    # as read back from results.json: nan already null
    res = json.loads(json.dumps(to_jsonable(
        summarize(recs, n_boot=50) | {"sweep": sweep_summary(sweep, n_boot=50)})))
    assert _is_png(plot_conditions(res, tmp_path / "conditions.png"))
    assert _is_png(plot_tradeoff(res["sweep"], tmp_path / "tradeoff.png"))

    T = 60
    t = np.arange(T) * 0.1
    dist = np.abs(np.sin(t))
    dist[5:8] = np.nan
    inter = (dist > 0.6).astype(float)
    trace = {"t": t, "distance": dist, "intervention": inter,
             "pilot_action": np.stack([np.sin(t), np.cos(t)], 1),
             "applied_action": np.stack([np.sin(t) * 0.5, np.cos(t)], 1),
             "events": [{"t": 1.0, "kind": "waypoint"}, {"t": 3.0, "kind": "fallback"},
                        {"t": 5.5, "kind": "crash"}]}
    assert _is_png(plot_timeline(trace, tmp_path / "timeline.png", d_f=0.6))
    with pytest.raises(ValueError, match="pilot_action"):
        plot_timeline(trace | {"pilot_action": np.zeros((T, 3))}, tmp_path / "x.png", 0.6)

    rng = np.random.default_rng(0)
    obs = rng.random((3, 24, 40))
    obs[1] = 0.0
    obs[1, 10:13, 20:23] = 1.0
    examples = [{"observation": obs, "cfc": rng.random((24, 40)), "lstm": rng.random((24, 40)),
                 "title": f"frame {i}"} for i in range(2)]
    assert _is_png(plot_saliency_pairs(examples, tmp_path / "saliency.png"))
    with pytest.raises(ValueError, match="cfc"):
        plot_saliency_pairs([examples[0] | {"cfc": np.zeros((5, 5))}], tmp_path / "y.png")


def test_field_plot_draws_the_figures_a_users_env_reports(tmp_path):
    """An env that reports success only (no max(d), max(v)) gets its success and collision
    panels, no empty ones; results without field figures are refused."""
    from PIL import Image

    cond = {"success_rate": 0.3, "success_rate_ci": [0.2, 0.4], "risk_level": 0.5, "risk_ci": [0.4, 0.6]}
    one = plot_field_figures({"conditions": {"pilot_alone": cond}, "paper": {}}, tmp_path / "one.png")
    forest = {"max_deviation_mean": 1.0, "max_deviation_ci": [0.9, 1.1], "max_speed_mean": 2.0,
              "max_speed_ci": [1.9, 2.1], **cond}
    four = plot_field_figures({"conditions": {"pilot_alone": forest}, "paper": {}}, tmp_path / "four.png")
    assert _is_png(one) and _is_png(four)
    # two panels against four, at the same width a panel (the tight bounding box trims a margin)
    assert 1.8 < Image.open(four).width / Image.open(one).width < 2.2
    with pytest.raises(ValueError, match="field figures"):
        plot_field_figures({"conditions": {"pilot_alone": {"risk_level": 0.5}}}, tmp_path / "none.png")
