"""The behaviour-cloning loop: read it top to bottom.

seed -> run folder -> data (split by episode) -> policy, AdamW, warmup + cosine ->
``for step``: batch, augment, the action head's masked (optionally label-weighted) sequence
loss (MSE for the tanh head, two-hot cross-entropy for the binned one), plus the future-state
auxiliary loss where ``aux.weight`` is on (:mod:`.auxiliary`), backward, clip, step, the
weights' EMA (optional) -> log, evaluate in closed loop, checkpoint -> final metrics.

The same code runs on one CPU and under ``accelerate launch`` (several processes, CPU or
GPU): ``accelerate.Accelerator`` wraps the model for gradient averaging, each process takes
``batch_size / world_size`` sequences of the step's batch (see :mod:`.sampling`), and the
main process alone logs, evaluates and writes files.
"""

from __future__ import annotations

import copy
import json
import math
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import draccus
import torch
from accelerate import Accelerator
from accelerate.utils import set_seed
from torch import nn
from tqdm import tqdm

from guardian_policy.data.loading import SequenceDataset, concat_frames, load_frames, split_episodes
from guardian_policy.policies import GuardianPolicy
from guardian_policy.policies.action_heads import masked_mse
from guardian_policy.training import checkpoint as ckpt
from guardian_policy.training.augment import augment_images
from guardian_policy.training.auxiliary import AUX_TARGET, AUX_VALID, aux_columns, future_state_loss
from guardian_policy.training.config import METRICS, TrainConfig
from guardian_policy.training.evaluation import (
    episode_options,
    evaluate_policy,
    figure_names,
    reported_figures,
)
from guardian_policy.training.sampling import StepBatchSampler


class BehaviourCloning(nn.Module):
    """The policy's tensor-level forward as a plain module (what DDP wraps), with the
    auxiliary head where there is one.

    ``forward(obs (B, T, C, H, W), is_init (B, T) bool, proprio (B, T, S_env) or None) ->
    (head_output, aux)``: ``head_output`` ((B, T, A) pre-tanh or (B, T, A, K) logits) is what
    ``policy.action_loss`` takes, ``aux`` the auxiliary head's (B, T, D) prediction from the
    recurrent states, or None without one. The losses are computed on the wrapper's outputs
    so that DDP averages their gradients. Each window starts from the zero state (truncated
    BPTT over ``T`` steps).
    """

    def __init__(self, policy: nn.Module, aux_head: nn.Module | None = None) -> None:
        super().__init__()
        self.policy, self.aux_head = policy, aux_head

    def forward(self, obs: torch.Tensor, is_init: torch.Tensor, proprio: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor | None]:
        _, states, _, head_output = self.policy.run(obs, None, is_init, proprio=proprio, return_head_output=True)
        return head_output, None if self.aux_head is None else self.aux_head(states)


def batch_state_vector(batch: dict[str, torch.Tensor], policy: nn.Module, device) -> torch.Tensor | None:
    """The batch's env state vectors (B, T, S_env) when the policy reads them, else None."""
    if not policy.config.state_indices:
        return None
    if "state" not in batch:
        raise ValueError(f"the policy reads state entries {policy.config.state_indices} but the dataset "
                         "has no observation.state.")
    return batch["state"].to(device)


def warmup_cosine(warmup: int, total: int, min_ratio: float):
    """LR multiplier: linear 0 -> 1 over ``warmup`` steps, then cosine 1 -> ``min_ratio``."""

    def factor(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        progress = min(1.0, (step - warmup) / max(1, total - warmup))
        return min_ratio + (1 - min_ratio) * 0.5 * (1 + math.cos(math.pi * progress))

    return factor


@torch.no_grad()
def update_ema(ema: nn.Module, model: nn.Module, decay: float) -> None:
    """``ema <- decay * ema + (1 - decay) * model`` for every floating parameter and buffer
    (other buffers are copied): Polyak averaging of the weights after an optimizer step."""
    for e, p in zip(ema.parameters(), model.parameters(), strict=True):
        e.lerp_(p.detach(), 1.0 - decay)
    for e, b in zip(ema.buffers(), model.buffers(), strict=True):
        if e.is_floating_point():
            e.lerp_(b, 1.0 - decay)
        else:
            e.copy_(b)


def loss_mask(batch: dict[str, torch.Tensor], burn_in: int) -> torch.Tensor:
    """(B, T) bool: real frames after the burn-in."""
    mask = batch["mask"].clone()
    mask[:, :burn_in] = False
    return mask


def loss_weights(batch: dict[str, torch.Tensor], burn_in: int, magnitude_weight: float,
                 low: torch.Tensor, high: torch.Tensor) -> torch.Tensor:
    """(B, T) float frame weights of the training loss: ``loss_mask`` times
    ``1 + magnitude_weight * max_a |action_a - mid_a| / half_a`` (the bool mask itself when
    ``magnitude_weight`` is 0; ``low``, ``high``: (A,) action bounds)."""
    mask = loss_mask(batch, burn_in)
    if magnitude_weight == 0:
        return mask
    mid, half = (high + low) / 2, (high - low) / 2
    m = ((batch["action"] - mid) / half).abs().amax(-1).clamp(max=1.0)
    return mask.to(m.dtype) * (1.0 + magnitude_weight * m)


@torch.no_grad()
def validation_loss(policy: nn.Module, loader: Any, burn_in: int, max_batches: int, device) -> float:
    """Masked MSE of the decoded action over (up to ``max_batches``) validation batches, without
    augmentation: the same figure whatever the action head's training loss."""
    total, frames = 0.0, 0.0
    for i, batch in enumerate(loader):
        if max_batches and i >= max_batches:
            break
        pred = policy.run(batch["observation"].to(device), None, batch["is_init"][..., 0].to(device),
                          proprio=batch_state_vector(batch, policy, device))[0]
        mask = loss_mask(batch, burn_in).to(device)
        n = float(mask.sum())
        total += float(masked_mse(pred, batch["action"].to(device), mask)) * n
        frames += n
    return total / frames if frames else math.nan


def check_eval_metric(cfg: TrainConfig) -> None:
    """Fail before training when the eval env does not report ``eval.metric``.

    The figures come from one ``reset`` of the env (what its info declares, see
    :func:`~guardian_policy.training.evaluation.reported_figures`), so a forest recipe
    asking for ``waypoint_fraction`` fails now rather than at the first evaluation.
    """
    e = cfg.eval
    figures = reported_figures(e.env_id, e.env_kwargs, e.first_seed, episode_options(e.reset_options, 0))
    if e.metric not in figures:
        raise ValueError(f"eval.metric must be a figure that {e.env_id} reports, one of "
                         f"{[f for f in figures if f in METRICS]}. Got {e.metric!r}.")


def prepare_run_dir(cfg: Any, main: bool = True) -> Path:
    """``cfg.output_dir``, created; emptied with ``cfg.overwrite``; an existing run is an error
    unless ``cfg.resume`` (any config with those three fields)."""
    run_dir = Path(cfg.output_dir)
    if main:
        has_run = (run_dir / ckpt.CHECKPOINTS).exists() or (run_dir / "metrics.jsonl").exists()
        if cfg.overwrite and run_dir.exists():
            shutil.rmtree(run_dir)
        elif has_run and not cfg.resume:
            raise FileExistsError(
                f"output_dir {run_dir} already holds a run. Pass --resume to continue it, "
                "--overwrite=true to replace it, or another --output_dir."
            )
        run_dir.mkdir(parents=True, exist_ok=True)
    return run_dir


def truncate_metrics(path: Path, step: int) -> None:
    """Keep the metric lines up to ``step`` (a killed run logged past its last checkpoint).

    A last line that is not JSON is the trace of a kill in the middle of its write: it is
    dropped, with a warning. Any other line that is not a JSON object with a ``step`` means
    the file is damaged.

    Raises:
        ValueError: naming the file and the line.
    """
    if not path.is_file():
        return
    numbered = [(n, ln) for n, ln in enumerate(path.read_text().splitlines(), 1) if ln.strip()]
    kept = []
    for k, (n, line) in enumerate(numbered):
        try:
            record = json.loads(line)
        except json.JSONDecodeError as err:
            if k == len(numbered) - 1:
                print(f"warning: {path} line {n} is cut off (the run was killed while writing "
                      "it); dropped it.", file=sys.stderr)
                break
            raise ValueError(f"{path} line {n} must be a JSON object (only the last line may be "
                             f"cut off by a kill). Got {err.msg} at column {err.colno}.") from err
        if not isinstance(record, dict) or not isinstance(record.get("step"), int):
            raise ValueError(f"{path} line {n} must be a JSON object with an integer 'step'. "
                             f"Got {line[:80]!r}.")
        if record["step"] <= step:
            kept.append(line)
    ckpt.atomic_write_text(path, "".join(ln + "\n" for ln in kept))


def _initial_weights(cfg: TrainConfig) -> dict[str, torch.Tensor] | None:
    """``cfg.init_from``'s weights (None without one), after checking that its architecture
    is the recipe's policy."""
    if not cfg.init_from:
        return None
    start = GuardianPolicy.from_pretrained(cfg.init_from, write_saliency=False)
    theirs, ours = start.config.to_dict(), cfg.policy.to_dict()
    if theirs != ours:
        differ = {k: (theirs.get(k), ours.get(k)) for k in sorted(set(theirs) | set(ours))
                  if theirs.get(k) != ours.get(k)}
        raise ValueError(f"init_from {cfg.init_from} has another architecture than the recipe's "
                         f"policy; (init_from, recipe) differ in {differ}.")
    return start.state_dict()


def train(cfg: TrainConfig, *, command: str | None = None) -> dict[str, Any]:
    """Train a policy by behaviour cloning as ``cfg`` says; return the final metrics.

    Args:
        cfg: the config (recipe + overrides).
        command: the command line that started the run (kept in the run folder).

    Returns:
        the content of ``final_metrics.json`` (also written into ``cfg.output_dir``).
    """
    t_start = time.perf_counter()
    if cfg.eval.episodes:
        check_eval_metric(cfg)
    accelerator = Accelerator()
    main, rank, world = accelerator.is_main_process, accelerator.process_index, accelerator.num_processes
    torch.set_num_threads(cfg.num_threads or max(1, (os.cpu_count() or 1) // world))
    set_seed(cfg.seed)  # python, numpy, torch: model init depends only on the seed
    device = accelerator.device

    # checked before the run folder is written, so a wrong init_from leaves nothing behind
    start_weights = _initial_weights(cfg)

    # --- run folder: config, dataset fingerprint ---
    run_dir = prepare_run_dir(cfg, main)
    accelerator.wait_for_everyone()
    config_yaml = draccus.dump(cfg)
    last = ckpt.read_pointer(run_dir) if cfg.resume else None
    if main:
        saved = run_dir / ckpt.CONFIG_YAML
        if last is not None and saved.is_file() and saved.read_text() != config_yaml:
            print(f"warning: the config differs from the one saved in {saved}", file=sys.stderr)
        ckpt.atomic_write_text(saved, config_yaml)
        fingerprint = ckpt.datasets_fingerprint([cfg.data.root, *cfg.data.extra_roots])
        ckpt.atomic_write_text(run_dir / "dataset_fingerprint.json", json.dumps(fingerprint, indent=2))
        info_path = run_dir / "run_info.json"
        info = json.loads(info_path.read_text()) if info_path.is_file() else {"commands": []}
        info["commands"].append(command or " ".join(sys.argv))
        info.update(world_size=world, device=str(device), torch=torch.__version__)
        ckpt.atomic_write_text(info_path, json.dumps(info, indent=2))

    # --- data: windows of T frames, split by episode ---
    frames = concat_frames([load_frames(root, cfg.policy, image_name=cfg.data.image_name)
                            for root in [cfg.data.root, *cfg.data.extra_roots]])
    eval_key = cfg.eval.observation_key or frames.image_name
    train_eps, val_eps = split_episodes(sorted(frames.episodes), cfg.data.val_fraction, cfg.data.split_seed)
    aux = aux_columns(cfg.aux, frames, train_eps) if cfg.aux.weight > 0 else None
    train_ds = SequenceDataset(frames, cfg.data.seq_len, episodes=train_eps, stride=cfg.data.stride,
                               extra=aux)
    val_ds = SequenceDataset(frames, cfg.data.seq_len, episodes=val_eps) if val_eps else None

    # --- policy, optimizer, schedule ---
    policy = GuardianPolicy(cfg.policy, write_saliency=False)
    if start_weights is not None:
        policy.load_state_dict(start_weights)
    # the auxiliary head: a linear map of the recurrent states to the scaled targets
    aux_head = nn.Linear(policy.state_size, aux[AUX_TARGET].shape[1]) if aux is not None else None
    model = BehaviourCloning(policy, aux_head)
    o = cfg.optim
    optimizer = torch.optim.AdamW(model.parameters(), lr=o.lr, betas=o.betas, weight_decay=o.weight_decay)
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, warmup_cosine(o.warmup_steps, cfg.steps, o.min_lr_ratio)
    )
    model, optimizer = accelerator.prepare(model, optimizer)
    unwrapped = accelerator.unwrap_model(model)
    policy, aux_head = unwrapped.policy, unwrapped.aux_head
    # trained beside the policy, kept in the checkpoint's state for --resume, not in the policy
    side_modules = {"aux_head": aux_head} if aux_head is not None else None
    # the EMA starts at the initial weights (init_from's in a continued round)
    ema = copy.deepcopy(policy).eval().requires_grad_(False) if o.ema_decay > 0 else None
    flown = ema if ema is not None else policy  # what is evaluated and saved as the checkpoint

    start, extra = 0, {}
    if last is not None:
        start, extra = ckpt.load_checkpoint(last["path"], policy, optimizer, scheduler, ema=ema,
                                            modules=side_modules)
        if main:
            print(f"resuming {run_dir} from step {start}", file=sys.stderr)
    elif cfg.resume and main:
        print(f"no checkpoint in {run_dir}: starting from step 0", file=sys.stderr)
    best = extra.get("best")  # {"step", "score", ...} of the best closed-loop evaluation
    wall_before = float(extra.get("wall_s", 0.0))

    sampler = StepBatchSampler(len(train_ds), cfg.batch_size, cfg.seed, cfg.steps,
                               start_step=start, rank=rank, world_size=world)
    loader = torch.utils.data.DataLoader(train_ds, batch_sampler=sampler,
                                         num_workers=cfg.data.num_workers)
    val_loader = (torch.utils.data.DataLoader(val_ds, batch_size=max(1, cfg.batch_size // world))
                  if val_ds is not None else None)

    writer, metrics_path = None, run_dir / "metrics.jsonl"
    if main:
        # TensorBoard loads only when a run logs to it
        from torch.utils.tensorboard import SummaryWriter

        truncate_metrics(metrics_path, start)
        writer = SummaryWriter(str(run_dir / "tb"), purge_step=start + 1 if start else None)
        print(f"train: {len(train_eps)} episodes / {len(train_ds)} windows, val: {len(val_eps)} "
              f"episodes; {world} process(es) on {device}", file=sys.stderr)

    def log(record: dict[str, Any]) -> None:
        with open(metrics_path, "a") as f:
            f.write(json.dumps(record) + "\n")

    def evaluate_and_save(step: int) -> dict[str, Any]:
        """Validation loss + closed-loop flights (main), checkpoint, best pointer."""
        nonlocal best
        record: dict[str, Any] = {"step": step}
        if main:
            flown.eval()
            if val_loader is not None:
                record["val_mse"] = validation_loss(flown, val_loader, cfg.data.burn_in,
                                                    cfg.eval.val_batches, device)
                writer.add_scalar("losses/val_mse", record["val_mse"], step)
            e = cfg.eval
            if e.episodes:
                seeds = range(e.first_seed, e.first_seed + e.episodes)
                res = evaluate_policy(flown, seeds, env_id=e.env_id, env_kwargs=e.env_kwargs,
                                      observation_key=eval_key, reset_options=e.reset_options)
                # the env's figures (CanyonRun: reward, crash_rate, waypoint_fraction;
                # ForestTarget: reward, crash_rate, success_rate, max_deviation, max_speed)
                for k in [*figure_names(res["per_episode"]), "mean_steps", "wall_s"]:
                    record[k] = res[k]
                    writer.add_scalar(f"eval/{k}", res[k], step)
                # ties on the closed-loop metric go to the lower validation loss
                record["score"] = [METRICS[e.metric] * res[e.metric], -record.get("val_mse", 0.0)]
            else:
                record["score"] = [-record.get("val_mse", 0.0)]
            policy.train()  # the EMA stays in eval mode
            log({"kind": "eval", **record})
        return record

    def save(step: int, eval_record: dict[str, Any] | None = None) -> None:
        nonlocal best
        if main:
            if eval_record is not None and (best is None or eval_record["score"] > best["score"]):
                best = eval_record
            wall = wall_before + time.perf_counter() - t_start
            path = ckpt.save_checkpoint(run_dir, step, flown, optimizer, scheduler, config_yaml,
                                        {"best": best, "wall_s": wall},
                                        train_weights=policy.state_dict() if ema is not None else None,
                                        modules=side_modules)
            if best is not None and best["step"] == step:
                ckpt.mark_best(run_dir, path, best)
            ckpt.prune_checkpoints(run_dir, cfg.keep_last)
        accelerator.wait_for_everyone()

    # --- the loop ---
    bar = tqdm(total=cfg.steps, initial=start, disable=not (main and cfg.progress),
               desc="train", unit="step", file=sys.stderr)
    rgb = cfg.policy.preset == "drone"
    # "loss" in metrics.jsonl is the head's training loss; its name keeps MSE and
    # cross-entropy curves from being read as one another (val_mse compares heads)
    loss_name = policy.loss_name
    gen = torch.Generator()
    action_low = torch.tensor(cfg.policy.action_low, dtype=torch.float32)
    action_high = torch.tensor(cfg.policy.action_high, dtype=torch.float32)
    t_log, n_log, loss_sum, aux_sum = 0.0, 0, 0.0, 0.0  # seconds in training steps (not eval), steps, losses
    model.train()
    step = start
    t_step = time.perf_counter()
    for batch in loader:
        # augmentation noise depends on (seed, step, rank) only: resumes redraw it exactly
        gen.manual_seed(cfg.seed * 7_919 + step * 104_729 + rank)
        obs = augment_images(batch["observation"], cfg.augment, gen, rgb=rgb).to(device)
        head_output, aux_pred = model(obs, batch["is_init"][..., 0].to(device),
                                      batch_state_vector(batch, policy, device))
        weights = loss_weights(batch, cfg.data.burn_in, o.label_magnitude_weight, action_low, action_high)
        loss = action_loss = policy.action_loss(head_output, batch["action"].to(device), weights.to(device))
        if aux_pred is not None:
            aux_loss = future_state_loss(aux_pred, batch[AUX_TARGET].to(device), batch[AUX_VALID].to(device),
                                         loss_mask(batch, cfg.data.burn_in).to(device))
            loss = loss + cfg.aux.weight * aux_loss
            aux_sum += float(accelerator.reduce(aux_loss.detach(), reduction="mean"))
        optimizer.zero_grad(set_to_none=True)
        accelerator.backward(loss)
        grad_norm = (accelerator.clip_grad_norm_(model.parameters(), o.grad_clip)
                     if o.grad_clip > 0 else torch.tensor(math.nan))
        optimizer.step()
        scheduler.step()
        if ema is not None:
            update_ema(ema, policy, o.ema_decay)
        step += 1
        loss_sum += float(accelerator.reduce(action_loss.detach(), reduction="mean"))
        n_log += 1
        t_log += time.perf_counter() - t_step
        bar.update(1)
        if main and (step % cfg.log_every == 0 or step == cfg.steps):
            rec = {"step": step, "loss": loss_sum / n_log, "loss_name": loss_name,
                   "lr": scheduler.get_last_lr()[0], "grad_norm": float(grad_norm),
                   "samples_per_s": n_log * cfg.batch_size / t_log}
            if aux_head is not None:
                # "loss" stays the action head's own loss, comparable with runs without aux
                rec["aux_loss"] = aux_sum / n_log
                writer.add_scalar("losses/train_aux", rec["aux_loss"], step)
            log({"kind": "train", **rec})
            writer.add_scalar(f"losses/train_{loss_name}", rec["loss"], step)
            writer.add_scalar("losses/grad_norm", rec["grad_norm"], step)
            writer.add_scalar("charts/learning_rate", rec["lr"], step)
            writer.add_scalar("charts/samples_per_s", rec["samples_per_s"], step)
            bar.set_postfix(loss=f"{rec['loss']:.4f}", refresh=False)
            t_log, n_log, loss_sum, aux_sum = 0.0, 0, 0.0, 0.0
        elif step % cfg.log_every == 0:
            t_log, n_log, loss_sum, aux_sum = 0.0, 0, 0.0, 0.0
        is_eval = step == cfg.steps or (cfg.eval.every and step % cfg.eval.every == 0)
        if is_eval:
            save(step, evaluate_and_save(step))
        elif step % cfg.save_every == 0:
            save(step)
        t_step = time.perf_counter()  # data loading counts, evaluation and saving do not
    bar.close()
    if start == cfg.steps and best is None:
        save(step, evaluate_and_save(step))  # nothing left to train: still evaluate once

    # --- final metrics ---
    final: dict[str, Any] = {}
    if main:
        writer.close()
        lines = [json.loads(ln) for ln in metrics_path.read_text().splitlines() if ln.strip()]
        train_lines = [r for r in lines if r["kind"] == "train"]
        wall = wall_before + time.perf_counter() - t_start
        final = {
            "steps": step,
            "wall_s": wall,
            "world_size": world,
            f"final_train_{loss_name}": train_lines[-1]["loss"] if train_lines else None,
            "samples_per_s": (sum(r["samples_per_s"] for r in train_lines[-5:]) / len(train_lines[-5:])
                              if train_lines else None),
            "last_eval": next((r for r in reversed(lines) if r["kind"] == "eval"), None),
            "best": best,
            "best_checkpoint": (ckpt.read_pointer(run_dir, "best") or {}).get("path"),
            "dataset_fingerprint": ckpt.datasets_fingerprint([cfg.data.root, *cfg.data.extra_roots])["fingerprint"],
        }
        ckpt.atomic_write_text(run_dir / "final_metrics.json", json.dumps(final, indent=2))
    accelerator.wait_for_everyone()
    return final
