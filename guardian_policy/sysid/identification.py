"""What the model identifications share: validation figures, the JSON record and the CLI.

Used by :mod:`~guardian_policy.sysid.fixed_wing` (CanyonRun, JSBSim) and
:mod:`~guardian_policy.sysid.quadrotor` (ForestTarget, RotorPy); the models they
write are loaded by :func:`~guardian_policy.coop.linear_models.load_identified_model`.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch

from guardian_policy.coop.linear_models import LinearModel
from guardian_policy.coop.solver.condensing import simulate

#: ``(x (T + 1, n), u (T, m))``: a logged flight, or a piece of one
Episode = tuple[np.ndarray, np.ndarray]


def validate(model: LinearModel, episodes: Sequence[Episode], state_names: Sequence[str],
             horizon: int = 10, windows: Sequence[Episode] | None = None) -> dict:
    """One-step R^2 per state and open-loop RMSE over ``horizon`` steps, per state.

    Args:
        model: the identified model.
        episodes: ``(x (T + 1, n), u (T, m))`` pairs; R^2 over all their transitions.
        state_names: the ``n`` names of the figures.
        horizon: open-loop prediction length (steps).
        windows: ``(x (horizon + 1, n), u (horizon, m))`` pieces to predict open-loop
            from their first state; by default consecutive pieces of ``episodes`` starting
            every ``horizon`` steps.

    Returns:
        ``{"one_step_r2": {name: R^2}, "rmse_over_<horizon>_steps": {name: RMSE}}``.
    """
    A, B = model.A, model.B
    if windows is None:
        windows = [(x[k:k + horizon + 1], u[k:k + horizon]) for x, u in episodes
                   for k in range(0, len(u) - horizon, horizon)]
    true, pred = [], []
    for ep_x, ep_u in episodes:
        x = torch.as_tensor(ep_x, dtype=torch.float64)
        u = torch.as_tensor(ep_u, dtype=torch.float64)
        true.append(x[1:])
        pred.append(x[:-1] @ A.T + u @ B.T)
    errs = []
    eye = torch.eye(A.shape[0], dtype=torch.float64)[None]
    for w_x, w_u in windows:
        x = torch.as_tensor(w_x, dtype=torch.float64)
        u = torch.as_tensor(w_u[:horizon], dtype=torch.float64)
        y = simulate(A[None], B[None], eye, x[0][None], u[None])[0]
        errs.append((y - x[1:horizon + 1]).numpy())
    true, pred = torch.cat(true), torch.cat(pred)
    ss_res = ((true - pred) ** 2).sum(0)
    ss_tot = ((true - true.mean(0)) ** 2).sum(0)
    n = len(state_names)
    rmse = np.sqrt(np.mean(np.concatenate(errs) ** 2, axis=0)) if errs else np.full(n, np.nan)
    return {"one_step_r2": dict(zip(state_names, (1 - ss_res / ss_tot).tolist(), strict=True)),
            f"rmse_over_{horizon}_steps": dict(zip(state_names, rmse.tolist(), strict=True))}


def fit_and_validation_seeds(first_seed: int, episodes: int, validation_episodes: int
                             ) -> tuple[list[int], list[int]]:
    """``episodes`` fit seeds from ``first_seed``, then ``validation_episodes`` held out."""
    held_out = first_seed + episodes
    return (list(range(first_seed, held_out)),
            list(range(held_out, held_out + validation_episodes)))


def model_record(model: LinearModel, state: Sequence[str], inputs: Sequence[str],
                 outputs: Sequence[str], **extra: object) -> dict:
    """The JSON record of an identified model: matrices, ``dt``, names and ``extra``."""
    return {"A": model.A.tolist(), "B": model.B.tolist(), "C": model.C.tolist(), "dt": model.dt,
            "state": list(state), "input": list(inputs), "output": list(outputs), **extra}


def main(argv: list[str] | None, description: str, identify: Callable[..., dict],
         model_path: Path, episodes: int, validation_episodes: int,
         options: Sequence[tuple[str, type, object, str]] = ()) -> dict:
    """The identification CLI: ``--episodes``, ``--validation-episodes``, ``options``, ``--out``.

    Calls ``identify(episodes, validation_episodes, *options)``, writes the record as JSON
    to ``--out`` (default ``model_path``) and prints its ``"validation"`` figures.

    Args:
        options: extra ``(flag, type, default, help)``, passed on in order.
    """
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--episodes", type=int, default=episodes,
                        help=f"identification flights (default {episodes})")
    parser.add_argument("--validation-episodes", type=int, default=validation_episodes,
                        help=f"held-out flights (default {validation_episodes})")
    for flag, kind, default, text in options:
        parser.add_argument(flag, type=kind, default=default, help=f"{text} (default {default})")
    parser.add_argument("--out", default=str(model_path), help="where to write the model JSON")
    args = vars(parser.parse_args(argv))
    extra = [args[flag.lstrip("-").replace("-", "_")] for flag, *_ in options]
    record = identify(args["episodes"], args["validation_episodes"], *extra)
    out = Path(args["out"])
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=2) + "\n")
    print(json.dumps(record["validation"], indent=2))
    return record
