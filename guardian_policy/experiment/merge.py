"""Merge partial runs of the paper experiment (e.g. seed ranges flown on different machines).

:func:`merge_runs` checks that the runs share one configuration (apart from their seed
range), that no flight appears twice, and rewrites the merged folder with
:func:`~guardian_policy.experiment.results.write_results`, so that merging runs split by
seed gives exactly the ``results.json`` of one run over all seeds.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from guardian_policy.envs.spec import registered_envs
from guardian_policy.experiment.envs import paper_of
from guardian_policy.experiment.report import markdown_report
from guardian_policy.experiment.results import (
    EPISODES_FILE,
    RESERVED_KEYS,
    RESULTS_FILE,
    SWEEP_FILE,
    write_results,
)
from guardian_policy.experiment.run import paper_protocol
from guardian_policy.experiment.summary import record_key
from guardian_policy.utils.files import read_json_lines

SEED_RANGE_KEYS = ("first_seed", "rounds")
"""Config keys that may differ between merged runs (each run flies its own seed range)."""

_MISSING = object()


def _first_difference(a: Any, b: Any, prefix: str) -> str | None:
    """Dotted path of the first key at which ``a`` and ``b`` differ, or None if equal."""
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        for k in sorted(set(a) | set(b), key=str):
            d = _first_difference(a.get(k, _MISSING), b.get(k, _MISSING), f"{prefix}.{k}")
            if d is not None:
                return d
        return None
    return None if a == b else prefix


def _load_run(run: Path) -> tuple[dict[str, Any], list[dict], list[dict]]:
    if not run.is_dir():
        raise ValueError(f"dirs: {run} is not a run folder.")
    for name in (EPISODES_FILE, RESULTS_FILE):
        if not (run / name).is_file():
            raise ValueError(f"dirs: {run} has no {name}; is it a finished run folder?")
    results = json.loads((run / RESULTS_FILE).read_text(encoding="utf-8"))
    if not isinstance(results.get("config"), dict):
        raise ValueError(f"{run / RESULTS_FILE} has no 'config' dict.")
    seeds = results.get("seeds")
    if not isinstance(seeds, dict) or not isinstance(seeds.get("values"), list):
        raise ValueError(f"{run / RESULTS_FILE} has no 'seeds' dict with a 'values' list. "
                         f"Got {seeds!r}.")
    sweep = read_json_lines(run / SWEEP_FILE) if (run / SWEEP_FILE).is_file() else []
    return results, read_json_lines(run / EPISODES_FILE), sweep


def merge_runs(dirs: Sequence[str | os.PathLike[str]], out: str | os.PathLike[str], *,
               extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Merge run folders into ``out``; return the merged ``results.json`` object.

    Args:
        dirs: run folders, each with ``episodes.jsonl``, ``results.json`` and optionally
            ``sweep.jsonl``. Their ``config`` may differ only in ``first_seed`` and
            ``rounds``; their bootstrap settings must agree.
        out: merged folder (created; may be one of ``dirs``, all are read first).
        extra: further top-level keys of the merged ``results.json``. Extra keys of the
            inputs are kept when every input has the same value, dropped otherwise
            (e.g. wall-clock times).

    Returns:
        The merged ``results.json`` object. Its ``seeds`` are the sorted union of the
        runs' seed values (``first`` = smallest, ``rounds`` = how many); the config's
        ``first_seed`` / ``rounds`` (where present) are set the same way.

    Raises:
        ValueError: naming the differing config key, or the duplicated flight.
    """
    if isinstance(dirs, (str, os.PathLike)) or not isinstance(dirs, Sequence) or not dirs:
        raise ValueError(f"dirs must be a non-empty list of run folders. Got {dirs!r}.")
    runs = [Path(d) for d in dirs]
    loaded = [_load_run(r) for r in runs]

    base_res = loaded[0][0]
    base_cfg = {k: v for k, v in base_res["config"].items() if k not in SEED_RANGE_KEYS}
    for run, (res, _, _) in zip(runs[1:], loaded[1:], strict=True):
        cfg = {k: v for k, v in res["config"].items() if k not in SEED_RANGE_KEYS}
        diff = _first_difference(base_cfg, cfg, "config")
        if diff is not None:
            raise ValueError(f"Cannot merge {runs[0]} and {run}: {diff} differs. Runs may "
                             f"differ only in config {list(SEED_RANGE_KEYS)}.")
        diff = _first_difference(base_res.get("bootstrap"), res.get("bootstrap"), "bootstrap")
        if diff is not None:
            raise ValueError(f"Cannot merge {runs[0]} and {run}: {diff} differs; "
                             "rerun the summary with one bootstrap setting.")

    records: list[dict] = []
    sweep: list[dict] = []
    seen: dict[tuple, Path] = {}
    for run, (_, recs, sw) in zip(runs, loaded, strict=True):
        for kind, rs, with_d_f in (("episode", recs, False), ("sweep", sw, True)):
            for r in rs:
                try:
                    key = (kind, *record_key(r, with_d_f=with_d_f))
                except (KeyError, TypeError, ValueError) as err:
                    raise ValueError(f"{run}: a {kind} record lacks condition/profile/seed"
                                     f"{'/d_f' if with_d_f else ''}: {r!r}.") from err
                if key in seen:
                    raise ValueError(f"Duplicate {kind} record (condition, profile, seed"
                                     f"{', d_f' if with_d_f else ''}) = {key[1:]} in "
                                     f"{seen[key]} and {run}.")
                seen[key] = run
        records += recs
        sweep += sw

    values = sorted({int(v) for res, _, _ in loaded for v in res["seeds"]["values"]})
    seeds = {"first": values[0] if values else int(base_res["seeds"].get("first", 0)),
             "rounds": len(values), "values": values}
    config = dict(base_res["config"])
    if "first_seed" in config:
        config["first_seed"] = seeds["first"]
    if "rounds" in config:
        config["rounds"] = seeds["rounds"]

    kept = {k: v for k, v in base_res.items() if k not in RESERVED_KEYS
            and all(res.get(k, _MISSING) == v for res, _, _ in loaded[1:])}
    kept.update(extra or {})
    boot = base_res.get("bootstrap") or {}
    kwargs = {}
    if "n_boot" in boot:
        kwargs["n_boot"] = int(boot["n_boot"])
    if "seed" in boot:
        kwargs["boot_seed"] = int(boot["seed"])
    return write_results(out, records, sweep, config, seeds, kept or None, **kwargs,
                         **env_summary_kwargs(config))


def env_summary_kwargs(config: Mapping[str, Any]) -> dict[str, Any]:
    """``figures`` and ``paper`` of the run's env (by ``config["env_id"]``); none for an env
    with no registered :class:`~guardian_policy.envs.EnvSpec`."""
    env = registered_envs().get(str(config.get("env_id")).split(":")[-1])
    return {"figures": env.figures, "paper": paper_of(env)} if env is not None else {}


def main(argv: list[str] | None = None) -> int:
    """``guardian-policy experiment-merge DIR [DIR ...] --out DIR``: join runs split by seeds."""
    ap = argparse.ArgumentParser(prog="guardian-policy experiment-merge",
                                 description="Merge experiment runs flown on disjoint seed ranges into "
                                             "what one run over all their seeds would have written.")
    ap.add_argument("dirs", nargs="+", help="run folders (each with episodes.jsonl and results.json)")
    ap.add_argument("--out", required=True, help="merged folder (created)")
    args = ap.parse_args(argv)
    try:
        records = [r for d in args.dirs for r in read_json_lines(Path(d) / EPISODES_FILE)]
        config = json.loads((Path(args.dirs[0]) / RESULTS_FILE).read_text()).get("config", {})
        extra = {"paper_protocol": paper_protocol(records, int(config.get("paper_first_seed", 0)),
                                                  int(config.get("paper_rounds", 10)),
                                                  env_summary_kwargs(config).get("figures", ()))}
        results = merge_runs(args.dirs, args.out, extra=extra)
    except (ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(markdown_report(results))
    return 0
