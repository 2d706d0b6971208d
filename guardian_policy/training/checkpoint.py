"""Resumable checkpoints, written atomically, and the dataset fingerprint.

A run folder::

    runs/<name>/
      train_config.yaml        the config the run started with (draccus YAML)
      dataset_fingerprint.json hash of meta/info.json and of every data file
      metrics.jsonl            one JSON line per logged step (the loss curve)
      final_metrics.json       written when the run ends
      tb/                      TensorBoard events (charts/, losses/, eval/)
      checkpoints/
        step_000200/           config.json + model.safetensors (GuardianPolicy.from_pretrained
                               loads it), training_state.pt, train_config.yaml
        last.json              {"step": 200, "path": "step_000200"}
        best.json              the best closed-loop evaluation so far

A checkpoint folder is written as ``step_XXXXXX.tmp`` and renamed into place with
``os.replace``; the pointers are JSON files written to a temporary name and replaced. A
run killed at any moment leaves either the previous checkpoint or the new one, never a
torn one. ``training_state.pt`` holds only tensors and plain Python values and is read
with ``torch.load(weights_only=True)`` (no arbitrary unpickling). A checkpoint's
``config.json`` carries the SHA-256 of its weights (``weights_sha256``), checked on resume
and on export; a damaged file or pointer fails with an error naming it.
"""

from __future__ import annotations

import ast
import hashlib
import json
import os
import random
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch

from guardian_policy.policies.modeling_guardian import (
    WEIGHTS_NAME,
    checkpoint_name,
    load_weights_into,
    read_config,
    read_weights,
)
from guardian_policy.utils.files import atomic_write_text, file_sha256, read_json

STATE_NAME = "training_state.pt"
CONFIG_YAML = "train_config.yaml"
CHECKPOINTS = "checkpoints"


def dataset_fingerprint(root: str | Path) -> dict[str, Any]:
    """Hashes that identify a LeRobot dataset's content.

    Returns:
        ``{"root", "info_sha256", "files": {relative path: {"size", "sha256"}},
        "fingerprint"}``; ``fingerprint`` is the SHA-256 of the rest, so two datasets with
        the same frames and metadata have the same one wherever they live.
    """
    root = Path(root)
    info = root / "meta" / "info.json"
    if not info.is_file():
        raise FileNotFoundError(f"root must be a LeRobot dataset folder with meta/info.json. Got {root}.")
    files = {
        str(p.relative_to(root)): {"size": p.stat().st_size, "sha256": file_sha256(p)}
        for p in sorted((root / "data").rglob("*.parquet"))
    }
    body = {"info_sha256": file_sha256(info), "files": files}
    digest = hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()
    return {"root": str(root), **body, "fingerprint": digest}


def datasets_fingerprint(roots: list[str | Path]) -> dict[str, Any]:
    """:func:`dataset_fingerprint` of one root, or of several joined in this order."""
    if len(roots) == 1:
        return dataset_fingerprint(roots[0])
    parts = [dataset_fingerprint(r) for r in roots]
    digest = hashlib.sha256("".join(p["fingerprint"] for p in parts).encode()).hexdigest()
    return {"root": "+".join(str(r) for r in roots), "datasets": parts, "fingerprint": digest}


def rng_state() -> dict[str, Any]:
    """Python, NumPy and torch RNG states as tensors and plain values."""
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    return {
        "python": repr(random.getstate()),
        "numpy": {"kind": kind, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                  "has_gauss": int(has_gauss), "cached": float(cached)},
        "torch": torch.get_rng_state(),
    }


def set_rng_state(state: dict[str, Any]) -> None:
    """Inverse of :func:`rng_state`."""
    py = ast.literal_eval(state["python"])
    random.setstate((py[0], tuple(py[1]), py[2]))
    n = state["numpy"]
    np.random.set_state(
        (n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached"])
    )
    torch.set_rng_state(state["torch"])


def save_checkpoint(
    run_dir: str | Path,
    step: int,
    policy: Any,
    optimizer: torch.optim.Optimizer,
    scheduler: Any,
    config_yaml: str,
    extra: dict[str, Any] | None = None,
    train_weights: dict[str, torch.Tensor] | None = None,
    modules: dict[str, torch.nn.Module] | None = None,
) -> Path:
    """Write ``checkpoints/step_XXXXXX`` atomically and point ``last.json`` at it.

    Args:
        policy: the unwrapped ``GuardianPolicy`` whose weights the checkpoint is
            (``save_pretrained`` is called on it): the training weights, or their EMA.
        config_yaml: the run's config as YAML, saved beside the weights.
        extra: plain values to keep (best metric, history), restored by :func:`load_checkpoint`.
        train_weights: with an EMA as ``policy``, the training weights' state dict, kept in
            the state file for ``--resume``.
        modules: more modules trained beside ``policy`` (a critic, an exploration scale),
            by name; their state dicts go into the state file.
        scheduler: None where the run has no learning-rate schedule.

    Returns:
        the checkpoint folder.
    """
    ckpts = Path(run_dir) / CHECKPOINTS
    ckpts.mkdir(parents=True, exist_ok=True)
    name = f"step_{step:06d}"
    final, tmp = ckpts / name, ckpts / (name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    policy.save_pretrained(tmp)
    (tmp / CONFIG_YAML).write_text(config_yaml)
    state = {
        "step": int(step),
        "optimizer": optimizer.state_dict(),
        "scheduler": {} if scheduler is None else scheduler.state_dict(),
        "rng": rng_state(),
        "extra_json": json.dumps(extra or {}),
    }
    if train_weights is not None:
        state["train_weights"] = {k: v.detach().cpu() for k, v in train_weights.items()}
    if modules:
        state["modules"] = {name: {k: v.detach().cpu() for k, v in m.state_dict().items()}
                            for name, m in modules.items()}
    torch.save(state, tmp / STATE_NAME)
    if final.exists():  # a re-save of the same step (e.g. after a resume): replace it
        shutil.rmtree(final)
    os.replace(tmp, final)
    atomic_write_text(ckpts / "last.json", json.dumps({"step": int(step), "path": name}) + "\n")
    return final


def mark_best(run_dir: str | Path, checkpoint: str | Path, record: dict[str, Any]) -> None:
    """Point ``best.json`` at ``checkpoint`` with its evaluation ``record``."""
    ckpts = Path(run_dir) / CHECKPOINTS
    atomic_write_text(
        ckpts / "best.json", json.dumps({**record, "path": Path(checkpoint).name}, indent=2) + "\n"
    )


def read_pointer(run_dir: str | Path, which: str = "last") -> dict[str, Any] | None:
    """``last.json`` / ``best.json`` of a run with ``path`` made absolute, or None."""
    p = Path(run_dir) / CHECKPOINTS / f"{which}.json"
    if not p.is_file():
        return None
    data = read_json(p)
    data["path"] = str(p.parent / checkpoint_name(data.get("path"), p))
    if "step" in data and not (isinstance(data["step"], int) and not isinstance(data["step"], bool)):
        raise ValueError(f"{p}: step must be an int. Got {data['step']!r}.")
    return data


def prune_checkpoints(run_dir: str | Path, keep_last: int) -> None:
    """Delete periodic checkpoints but the newest ``keep_last`` and the best one."""
    ckpts = Path(run_dir) / CHECKPOINTS
    keep = {Path(p["path"]).name for p in (read_pointer(run_dir, "best"), read_pointer(run_dir))
            if p is not None}
    steps = sorted(p for p in ckpts.glob("step_*") if p.is_dir() and not p.name.endswith(".tmp"))
    for p in steps[:-keep_last]:
        if p.name not in keep:
            shutil.rmtree(p, ignore_errors=True)


def load_checkpoint(
    path: str | Path, policy: Any, optimizer: torch.optim.Optimizer, scheduler: Any,
    ema: Any | None = None, modules: dict[str, torch.nn.Module] | None = None,
) -> tuple[int, dict[str, Any]]:
    """Restore weights, optimizer, scheduler and RNG states; return ``(step, extra)``.

    ``modules`` (by name) get the state dicts :func:`save_checkpoint` kept of its ``modules``;
    ``scheduler`` may be None where the run has none.

    With ``ema`` (a policy of the same architecture), the checkpoint's weights go into it and
    the training weights kept by :func:`save_checkpoint` into ``policy``.
    """
    path = Path(path)
    if not (path / STATE_NAME).is_file():
        raise FileNotFoundError(f"path must be a checkpoint folder with {STATE_NAME}. Got {path}.")
    device = next(policy.parameters()).device
    _, checksum = read_config(path)
    weights = read_weights(path, device, expected_sha256=checksum)
    try:
        state = torch.load(path / STATE_NAME, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises RuntimeError, UnpicklingError, EOFError, ... for a bad file
        raise ValueError(f"{path / STATE_NAME} is not a readable training state (truncated or corrupt?): "
                         f"{type(err).__name__}: {err}") from err
    keys = ("step", "optimizer", "scheduler", "rng", "extra_json")
    missing = [k for k in keys if k not in state] if isinstance(state, dict) else list(keys)
    if missing:
        raise ValueError(f"{path / STATE_NAME} must be a dict holding {list(keys)}. Missing {missing}.")
    if ema is not None:
        if "train_weights" not in state:
            raise ValueError(f"optim.ema_decay is on but checkpoint {path} was written without an "
                             "EMA: resume with the run's own ema_decay.")
        load_weights_into(ema, weights, path / WEIGHTS_NAME)
        load_weights_into(policy, {k: v.to(device) for k, v in state["train_weights"].items()}, path / STATE_NAME)
    else:
        if "train_weights" in state:
            raise ValueError(f"checkpoint {path} holds an EMA: resume with the run's own optim.ema_decay.")
        load_weights_into(policy, weights, path / WEIGHTS_NAME)
    saved = state.get("modules", {})
    for name, module in (modules or {}).items():
        if name not in saved:
            raise ValueError(f"{path / STATE_NAME} holds no state of {name!r} (it has {sorted(saved)}): "
                             "it was written by another kind of run.")
        load_weights_into(module, saved[name], path / STATE_NAME)
    optimizer.load_state_dict(state["optimizer"])
    if scheduler is not None:
        scheduler.load_state_dict(state["scheduler"])
    set_rng_state(state["rng"])
    return int(state["step"]), json.loads(state["extra_json"])
