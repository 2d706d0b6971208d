"""``guardian-policy experiment RECIPE [--out=DIR] [--workers=N] [--a.b=value ...]``: the main job.

Runs the paper's simulation experiment (``recipes/experiment_canyon.yaml``) or its real-drone
protocol in simulation (``recipes/experiment_forest.yaml``) on the shipped policies and the
baselines beside it; what differs between the envs is in :mod:`guardian_policy.experiment.envs`:

1. **tune** (only for values the recipe leaves ``null``): each gate's threshold on the
   tuning seeds (``tuning.first_seed``, disjoint from every evaluation and training seed),
   written to ``DIR/tuning.json``;
2. **fly** every (condition, profile) cell on the evaluation seeds, each cell's flights in
   lockstep, cells over ``--workers`` processes (on Linux they die with the run: a killed
   run leaves none flying); a finished cell is kept in ``DIR/cells/`` with a checksum of
   its records, so an interrupted run continues where it stopped when started again with
   the same config; a cached cell that is unreadable, fails its checksum or does not match
   its seeds and condition is flown again, with a warning naming the file;
3. the ``d_f`` **sweep** (risk against intervention rate);
4. the CfC-vs-LSTM **attention analysis** (CanyonRun);
5. **write** ``results.json``, ``results.md``, the plots and the flight video.

A large sweep splits into independent jobs by seed range (``--first_seed``, ``--rounds``),
each with its own ``--out``; ``guardian-policy experiment-merge DIR1 DIR2 ... --out DIR``
joins them into what one run over all seeds would have written.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import multiprocessing as mp
import os
import shlex
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from guardian_policy.experiment import plots
from guardian_policy.experiment.attention_analysis import compare_saliency
from guardian_policy.experiment.config import ExperimentConfig, GatingConfig
from guardian_policy.experiment.envs import experiment_env, paper_of
from guardian_policy.experiment.report import markdown_report
from guardian_policy.experiment.results import write_results
from guardian_policy.experiment.runner import NO_PROFILE, Cell, fly_cell
from guardian_policy.experiment.summary import summarize, to_jsonable
from guardian_policy.experiment.video import FlightVideoWriter
from guardian_policy.policies.modeling_guardian import (
    CHECKSUM_FIELD,
    CONFIG_NAME,
    WEIGHTS_NAME,
    resolve_pretrained,
)
from guardian_policy.utils.files import file_sha256, read_json
from guardian_policy.utils.processes import die_with_parent
from guardian_policy.utils.recipes import RecipeError, parse_recipe

USAGE = "usage: guardian-policy experiment RECIPE.yaml [--out=DIR] [--workers=N] [--a.b=value ...]"
CELLS_DIR = "cells"
TUNING_FILE = "tuning.json"
RUN_ONLY = ("out", "workers", "progress", "plots", "tune_only")
"""Config fields that do not change the flights (left out of ``results.json``'s config)."""


# ---------------------------------------------------------------- cells and their execution

def _cell_params(cfg: ExperimentConfig, gating: GatingConfig, condition: str, profile: str) -> tuple:
    p: dict[str, float] = {}
    if condition == "linear_blend":
        p["blend_alpha"] = gating.blend_alpha
    elif condition == "risk_filter":
        p["ttc_threshold_s"] = gating.ttc_threshold_s
    elif condition == "random_gating":
        p["random_rate"] = gating.random_rate[profile]
        p["random_mean_duration_s"] = gating.random_mean_duration_s
    return tuple(sorted(p.items()))


def _d_f(gating: GatingConfig, condition: str) -> float:
    if condition == "attention_gated_saliency" and gating.d_f_saliency is not None:
        return gating.d_f_saliency
    if condition == "gaze_presence_gating":
        return math.inf  # the switch without its distance: only stale gaze hands over
    return gating.d_f


def _model_digest(name_or_path: str) -> str:
    """SHA-256 of a saved policy's files: a name (``canyon_cfc``) stays the same when its
    weights are retrained, so the cells key on what the folder holds.

    ``config.json`` is hashed without its ``weights_sha256`` field (the weights are hashed
    themselves): a folder saved with the field keys its cells as it did before the field
    existed, so caches from then stay valid."""
    folder = resolve_pretrained(name_or_path)
    config = read_json(folder / CONFIG_NAME)
    if CHECKSUM_FIELD in config:
        config.pop(CHECKSUM_FIELD)
        config_digest = hashlib.sha256((json.dumps(config, indent=2) + "\n").encode()).hexdigest()
    else:
        config_digest = file_sha256(folder / CONFIG_NAME)
    return config_digest + "+" + file_sha256(folder / WEIGHTS_NAME)


def _cell_id(cell: Cell, cfg: ExperimentConfig) -> str:
    """Content hash of what decides a cell's flights (so a resumed run reuses only its own)."""
    what = {"cell": dataclasses.asdict(cell), "env": [cfg.env_id, cfg.env_kwargs],
            "models": [_model_digest(cfg.guardian), cfg.pilot_model and _model_digest(cfg.pilot_model)],
            "gating": dataclasses.asdict(cfg.gating) | {
                "random_rate": None, "d_f": None, "ttc_threshold_s": None, "blend_alpha": None,
                "random_mean_duration_s": None, "d_f_saliency": None}}
    text = json.dumps(what, sort_keys=True, default=str)
    return f"{cell.tag}-{cell.condition}-{cell.profile}-{hashlib.sha256(text.encode()).hexdigest()[:12]}"


def _job(args: tuple) -> tuple[str, list[dict], dict | None]:
    cfg, cell, cid, video = args
    torch.set_num_threads(1)
    on_step, writer = None, None
    if video:
        spec = experiment_env(cfg.env_id)
        writer = FlightVideoWriter(video, fps=int(round(cfg.control_rate)), scale=spec.video_scale,
                                   image=spec.video_image)

        def on_step(frame: dict) -> None:
            writer.add_frame(frame["observation"], frame["saliency"], frame["guardian_center"],
                             frame["pilot_gaze"], frame["intervention"], frame["chase_rgb"], frame["text"])
    try:
        records, trace = fly_cell(cfg, cell, on_step=on_step)
    finally:
        if writer is not None:
            writer.close()
    return cid, records, trace


RECORD_KEYS = ("condition", "profile", "seed", "round", "tag", "d_f", "reward", "crash", "steps",
               "intervention_rate", "guardian_share")
"""Entries every episode record of a cell has (what a cached cell is checked for)."""
TRACE_KEYS = ("t", "distance", "intervention", "pilot_action", "applied_action")


def _cell_checksum(records: list, trace: Any) -> str:
    """SHA-256 of a cell's content in its JSON form (the same before writing and after reading)."""
    text = json.dumps({"records": records, "trace": trace}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _save_cell(out: Path, cid: str, records: list[dict], trace: dict | None) -> None:
    d = out / CELLS_DIR
    d.mkdir(parents=True, exist_ok=True)
    tmp = d / f".{cid}.tmp"
    body = to_jsonable({"records": records, "trace": trace})
    body["checksum"] = _cell_checksum(body["records"], body["trace"])
    tmp.write_text(json.dumps(body))
    os.replace(tmp, d / f"{cid}.json")  # atomic: an interrupted write leaves no half cell


def _cell_damage(data: Any, cell: Cell) -> str | None:
    """What is wrong with a cached cell's content for ``cell``, or None when it is sound.

    Cells written before they carried a ``checksum`` are checked for everything else."""
    if not isinstance(data, dict) or not isinstance(data.get("records"), list):
        return "it holds no records list"
    records, trace = data["records"], data.get("trace")
    if not all(isinstance(r, dict) for r in records):
        return "a record is not an object"
    seeds = [r.get("seed") for r in records]
    if seeds != list(cell.seeds):
        return f"its records fly seeds {seeds}, the cell's are {list(cell.seeds)}"
    for r in records:
        missing = [k for k in RECORD_KEYS if k not in r]
        if missing:
            return f"seed {r['seed']}'s record lacks {missing}"
        # in the cell's JSON form: an infinite d_f is stored as null
        want = to_jsonable({"condition": cell.condition, "profile": cell.profile, "tag": cell.tag,
                            "d_f": cell.d_f, **{f"param_{k}": v for k, v in cell.params}})
        wrong = {k: r.get(k) for k, v in want.items() if r.get(k) != v}
        if wrong:
            return f"seed {r['seed']}'s record has {wrong}, the cell's are { {k: want[k] for k in wrong} }"
    if cell.trace_seed is not None and not (
            isinstance(trace, dict) and trace.get("seed") == cell.trace_seed and all(k in trace for k in TRACE_KEYS)):
        return f"it lacks the timeline of seed {cell.trace_seed}"
    if "checksum" in data and data["checksum"] != _cell_checksum(records, trace):
        return "its content does not match its checksum"
    return None


def _load_cell(out: Path, cid: str, cell: Cell) -> tuple[list[dict], dict | None] | None:
    """The cached cell ``cid``, or None when it is absent or damaged (with a warning naming
    the file: the cell is flown again and the file replaced)."""
    path = out / CELLS_DIR / f"{cid}.json"
    if not path.is_file():
        return None
    try:
        data = read_json(path, kind=None)
    except ValueError as err:
        warnings.warn(f"cached cell {path} is unreadable ({err}); flying it again", stacklevel=2)
        return None
    damage = _cell_damage(data, cell)
    if damage is not None:
        warnings.warn(f"cached cell {path} is damaged: {damage}; flying it again", stacklevel=2)
        return None
    trace = data.get("trace")
    if trace:
        for k in TRACE_KEYS:
            trace[k] = np.asarray([math.nan if v is None else v for v in np.ravel(trace[k])], float).reshape(
                np.shape(trace[k]))
    return data["records"], trace


def worker_pool(processes: int) -> Any:
    """A spawn-context ``multiprocessing.Pool`` whose workers die with this process (Linux:
    :func:`~guardian_policy.utils.processes.die_with_parent`): a killed run must not leave
    workers flying its cells."""
    return mp.get_context("spawn").Pool(processes, initializer=die_with_parent, initargs=(os.getpid(),))


def run_cells(cfg: ExperimentConfig, cells: list[Cell], out: Path, desc: str,
              video: dict[Cell, str] | None = None) -> dict[Cell, tuple[list[dict], dict | None]]:
    """Fly ``cells`` (reusing those already in ``out/cells``) over ``cfg.workers`` processes."""
    video = video or {}
    done: dict[Cell, tuple[list[dict], dict | None]] = {}
    todo = []
    ids = {cell: _cell_id(cell, cfg) for cell in cells}
    for cell in cells:
        cached = _load_cell(out, ids[cell], cell)
        if cached is not None and (cell not in video or Path(video[cell]).is_file()):
            done[cell] = cached
        else:
            todo.append(cell)
    by_id = {ids[c]: c for c in todo}
    # longest cells first keeps the workers busy to the end
    jobs = [(cfg, c, ids[c], video.get(c)) for c in sorted(todo, key=lambda c: -len(c.seeds))]
    bar = tqdm(total=sum(len(c.seeds) for c in cells), initial=sum(len(c.seeds) for c in done),
               desc=desc, unit="flight", disable=not cfg.progress, file=sys.stderr)
    crashes = sum(r["crash"] for recs, _ in done.values() for r in recs)

    def collect(cid: str, records: list[dict], trace: dict | None) -> None:
        nonlocal crashes
        _save_cell(out, cid, records, trace)
        done[by_id[cid]] = (records, trace)
        crashes += sum(r["crash"] for r in records)
        bar.set_postfix(crashes=crashes)
        bar.update(len(records))

    try:
        if cfg.workers <= 1 or len(jobs) <= 1:
            for job in jobs:
                collect(*_job(job))
        else:
            with worker_pool(min(cfg.workers, len(jobs))) as pool:
                for result in pool.imap_unordered(_job, jobs):
                    collect(*result)
    finally:
        bar.close()
    return done


# ---------------------------------------------------------------- tuning

def _objective(records: list[dict], cost: float) -> tuple[float, float, float]:
    risk = float(np.mean([r["crash"] for r in records]))
    share = float(np.sum([r["guardian_share"] * r["steps"] for r in records]) / max(1, sum(r["steps"] for r in records)))
    return risk + cost * share, risk, share


def tune(cfg: ExperimentConfig, out: Path) -> tuple[GatingConfig, dict]:
    """Choose the gates' values left ``null`` on the tuning seeds; returns them and the table."""
    g = cfg.gating
    t = cfg.tuning
    seeds = tuple(range(t.first_seed, t.first_seed + t.rounds))
    grids = {"attention_gated_gaze": ("d_f", t.d_f), "risk_filter": ("ttc_threshold_s", t.ttc_threshold_s),
             "linear_blend": ("blend_alpha", t.blend_alpha)}
    if "attention_gated_saliency" in cfg.conditions:
        grids["attention_gated_saliency"] = ("d_f_saliency", t.d_f_saliency)
    # only the gates the run flies (random gating copies the gaze gate's rate)
    run_here = {*cfg.conditions, *(["attention_gated_gaze"] if "random_gating" in cfg.conditions else [])}
    wanted = {c: v for c, v in grids.items() if c in run_here
              and (getattr(g, v[0]) is None or (c == "attention_gated_gaze" and not _has_rates(cfg, g)))}
    cells = []
    for condition, (name, values) in wanted.items():
        for v in values:
            for profile in cfg.profiles:
                d_f = v if name in ("d_f", "d_f_saliency") else (g.d_f or t.d_f[0])
                params = () if name.startswith("d_f") else ((name, float(v)),)
                cells.append(Cell(condition, profile, seeds, float(d_f), params, tag="tune",
                                  round0_seed=t.first_seed))
    table: dict[str, Any] = {"seeds": list(seeds), "intervention_cost": t.intervention_cost, "grids": {}}
    if not cells:
        return g, table
    flown = run_cells(cfg, cells, out, "tune")
    chosen = dataclasses.asdict(g)
    for condition, (name, values) in wanted.items():
        rows = []
        for v in values:
            recs = [r for c, (rs, _) in flown.items() for r in rs if c.condition == condition
                    and (c.d_f == v if name.startswith("d_f") else dict(c.params).get(name) == v)]
            j, risk, share = _objective(recs, t.intervention_cost)
            rows.append({"value": float(v), "objective": j, "risk_level": risk, "guardian_share": share,
                         "episodes": len(recs)})
        best = min(rows, key=lambda r: (r["objective"], r["guardian_share"]))
        table["grids"][condition] = {"parameter": name, "rows": rows, "chosen": best["value"]}
        if getattr(g, name) is None:
            chosen[name] = best["value"]
    if not _has_rates(cfg, g):
        # random gating copies the gaze switch's rate and episode length at the chosen d_f
        d_f = chosen["d_f"]
        rates, on_steps, onsets = {}, 0, 0
        for profile in cfg.profiles:
            recs = [r for c, (rs, _) in flown.items() for r in rs
                    if c.condition == "attention_gated_gaze" and c.d_f == d_f and c.profile == profile]
            steps = sum(r["steps"] for r in recs)
            taking = sum(r["intervention_rate"] * r["steps"] for r in recs)
            rates[profile] = min(0.95, taking / max(steps, 1))
            on_steps += taking
            onsets += sum(len(r["intervention_onsets_s"]) for r in recs)
        dt = 1.0 / cfg.control_rate
        if g.random_mean_duration_s is None:
            # rate and spell length describe one gate: re-derive both, so that a recipe's
            # rates from an earlier guardian do not survive its retuning
            chosen["random_rate"] = rates
            chosen["random_mean_duration_s"] = max(dt, on_steps * dt / max(onsets, 1))
        else:
            chosen["random_rate"] = {**rates, **g.random_rate}
        table["random_gating"] = {"rate": chosen["random_rate"],
                                  "mean_duration_s": chosen["random_mean_duration_s"]}
    table["chosen"] = {k: chosen[k] for k in ("d_f", "d_f_saliency", "ttc_threshold_s", "blend_alpha",
                                              "random_rate", "random_mean_duration_s")}
    (out / TUNING_FILE).write_text(json.dumps(table, indent=2) + "\n")
    return GatingConfig(**chosen), table


def _has_rates(cfg: ExperimentConfig, g: GatingConfig) -> bool:
    if "random_gating" not in cfg.conditions:
        return True
    return all(p in g.random_rate for p in cfg.profiles) and g.random_mean_duration_s is not None


# ---------------------------------------------------------------- the experiment

def plan(cfg: ExperimentConfig, gating: GatingConfig) -> tuple[list[Cell], list[Cell], Cell | None]:
    """The main cells, the sweep cells and the cell whose flight is filmed and timelined."""
    seeds = tuple(cfg.seeds)
    v = cfg.video
    trace_seed = v.seed if v.seed is not None else seeds[0]
    main, traced = [], None
    for condition in cfg.conditions:
        profiles = [NO_PROFILE] if condition == "guardian_alone" else cfg.profiles
        for profile in profiles:
            is_traced = condition == v.condition and profile == v.profile
            cell = Cell(condition, profile, seeds, float(_d_f(gating, condition)),
                        _cell_params(cfg, gating, condition, profile),
                        trace_seed=trace_seed if is_traced and trace_seed in seeds else None,
                        round0_seed=cfg.first_seed)
            main.append(cell)
            traced = cell if cell.trace_seed is not None else traced
    sweep = []
    sweep_seeds = seeds[: cfg.sweep.rounds]
    if sweep_seeds and "attention_gated_gaze" in cfg.conditions:
        for d_f in cfg.sweep.d_f:
            for profile in cfg.profiles:
                sweep.append(Cell("attention_gated_gaze", profile, sweep_seeds, float(d_f), tag="sweep",
                                  round0_seed=cfg.first_seed))
    return main, sweep, traced


def run_experiment(cfg: ExperimentConfig, command: str | None = None) -> dict[str, Any]:
    """Tune (where needed), fly, analyse and write everything into ``cfg.out``; return results."""
    t0 = time.perf_counter()
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    gating, tuning = (cfg.gating, {}) if cfg.gating.tuned() and _has_rates(cfg, cfg.gating) else tune(cfg, out)
    cfg = dataclasses.replace(cfg, gating=gating)
    if cfg.tune_only:
        return {"tuning": tuning, "wall_s": time.perf_counter() - t0}
    main, sweep, traced = plan(cfg, gating)
    video = {}
    if traced is not None and cfg.video.enabled:
        video[traced] = str(out / cfg.video.path)
    flown = run_cells(cfg, main + sweep, out, "flights", video)
    records = [r for c in main for r in flown[c][0]]
    sweep_records = [r for c in sweep for r in flown[c][0]]
    trace = flown[traced][1] if traced is not None else None
    analysis = attention_analysis_or_none(cfg, out)
    env = experiment_env(cfg.env_id)
    extra: dict[str, Any] = {
        "tuning": tuning or _recipe_tuning(cfg, gating),
        "paper_protocol": paper_protocol(records, cfg.paper_first_seed, cfg.paper_rounds, env.figures),
        "attention_analysis": analysis,
        "wall_s": None,
        "command": command,
    }
    # where and how fast it ran is not part of what was measured: split jobs must merge
    config = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in RUN_ONLY}
    seeds = {"first": cfg.first_seed, "rounds": cfg.rounds, "values": cfg.seeds}
    extra["wall_s"] = time.perf_counter() - t0
    results = write_results(out, records, sweep_records, config, seeds, extra, figures=env.figures,
                            paper=paper_of(env))
    if cfg.plots:
        write_plots(results, out, trace, gating, analysis, env.action_names)
    return results


def _recipe_tuning(cfg: ExperimentConfig, gating: GatingConfig) -> dict[str, Any]:
    """The tuning table behind the recipe's values (``tuning_table``), or just the values."""
    if cfg.tuning_table and Path(cfg.tuning_table).is_file():
        table = read_json(cfg.tuning_table)
        table["source"] = cfg.tuning_table
        return table
    return {"chosen": "from the recipe", "gating": dataclasses.asdict(gating)}


def paper_protocol(records: list[dict], first_seed: int, rounds: int,
                   figures: tuple[str, ...] = ()) -> dict[str, Any]:
    """The paper's protocol inside the larger run: ``rounds`` seeds from ``first_seed``
    (``figures``: the env's field figures, :attr:`EnvSpec.figures <guardian_policy.envs.EnvSpec>`)."""
    picked = [r for r in records if first_seed <= r["seed"] < first_seed + rounds]
    if not picked:
        return {}
    s = summarize(picked, figures=figures)
    return {"rounds": rounds, "first_seed": first_seed, "conditions": s["conditions"], "tests": s["tests"],
            "tests_vs_gaze": s["tests_vs_gaze"]}


def attention_analysis_or_none(cfg: ExperimentConfig, out: Path) -> dict[str, Any] | None:
    """The CfC-vs-LSTM analysis when it applies to the env and both policies load, else None
    (with the reason printed)."""
    if not experiment_env(cfg.env_id).attention_analysis or not cfg.guardian_lstm:
        return None
    try:
        return compare_saliency(cfg, out)
    except FileNotFoundError as err:
        print(f"attention analysis skipped: {err}", file=sys.stderr)
        return None


def write_plots(results: dict, out: Path, trace: dict | None, gating: GatingConfig,
                analysis: dict | None, action_names: tuple[str, ...] = ("roll", "pitch")) -> list[Path]:
    """The experiment's PNGs; returns their paths."""
    paths = [plots.plot_conditions(results, out / "conditions.png")]
    if plots.has_field_figures(results):
        paths.append(plots.plot_field_figures(results, out / "field_figures.png"))
    if results.get("sweep"):
        paths.append(plots.plot_tradeoff(results["sweep"], out / "tradeoff_d_f.png"))
    if trace is not None:
        paths.append(plots.plot_timeline(trace, out / "timeline.png", gating.d_f, action_names))
    if analysis and analysis.get("examples_file"):
        paths.append(out / analysis["examples_file"])
    return paths


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``guardian-policy experiment``; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv:
        print(USAGE, file=sys.stderr)
        return 2
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    try:
        cfg = parse_recipe(ExperimentConfig, argv, flags=("tune_only",))
        results = run_experiment(cfg, command="guardian-policy experiment " + shlex.join(argv))
    except (RecipeError, FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"interrupted: finished cells are kept in {Path(cfg.out) / CELLS_DIR}; rerun the same "
              "command to continue", file=sys.stderr)
        return 130
    if cfg.tune_only:
        print(json.dumps(results["tuning"].get("chosen", {}), indent=2))
        print(f"wrote {cfg.out}/{TUNING_FILE} in {results['wall_s']:.0f} s")
        return 0
    print(markdown_report(results))
    print(f"wrote {cfg.out}/results.json, results.md and plots in {results['wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["main", "plan", "run_cells", "run_experiment", "tune", "worker_pool"]
