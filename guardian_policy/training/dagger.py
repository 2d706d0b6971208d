"""``guardian-policy dagger RECIPE [--a.b=value ...] [--rounds=N]``: DAgger as one command.

DAgger (Ross et al., 2011) trains a policy on the states it flies into by its own errors,
labelled by the expert. Round 0 is plain behaviour cloning on the expert's flights; each
round ``k = 1 .. rounds`` then

1. records the learner's flights relabelled by the expert: the expert flies, in bursts the
   learner (round ``k - 1``'s policy) takes the stick, and the expert's action is the label
   of every frame (``guardian-policy record`` with ``augment.mode=policy``);
2. trains round ``k`` from round ``k - 1``'s weights on the expert's data plus every DAgger
   recording so far (``guardian-policy train`` with ``init_from``).

Everything a round needs is derived from the round number: its recording's seeds (a block of
the env's DAgger seeds, :func:`dagger_seeds`), its folders (from ``output_root``,
``name`` and ``recordings``), its learner and its starting weights. ``round_overrides`` holds
what changes from a round on (the budget of the DAgger rounds, an EMA of the weights).

A finished step (a round's recording, a round's training) is skipped when the command runs
again, and an unfinished one is resumed by the recorder's and the trainer's own resume, so a
killed ``dagger`` continues where it stopped. A folder that holds a step of another config is
refused (FileExistsError naming the fields that differ) rather than skipped or overwritten.

Examples::

    guardian-policy dagger recipes/dagger_canyon.yaml                              # the CfC guardian
    guardian-policy dagger recipes/dagger_canyon.yaml --train.policy.head=lstm     # the LSTM baseline
    guardian-policy dagger recipes/dagger_canyon.yaml --rounds=2 --dry_run=true    # the plan only
"""

from __future__ import annotations

import copy
import dataclasses
import json
import os
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import draccus

from guardian_policy.envs.spec import find_env_spec
from guardian_policy.policies.modeling_guardian import resolve_pretrained
from guardian_policy.recording.augment import AugmentConfig
from guardian_policy.recording.config import RecordConfig
from guardian_policy.recording.record import run as run_recording
from guardian_policy.recording.recorder import resume_plan
from guardian_policy.training.config import TEST_SEEDS, TrainConfig
from guardian_policy.training.loop import train as run_training
from guardian_policy.utils.recipes import RecipeError, parse_recipe, run_recipe_command

__all__ = ["DaggerConfig", "dagger_seeds", "RoundPlan", "main", "parse_config", "plan", "run"]

USAGE = "usage: guardian-policy dagger RECIPE.yaml [--a.b=value ...] [--rounds=N]  (--help: fields)"

DAGGER_USE = "DAgger"
"""The ``use`` of the env's ``EnvSpec.reserved_seeds`` rows that DAgger rounds record in."""


def dagger_seeds(env_id: str) -> list[range]:
    """The seed ranges ``env_id``'s :class:`~guardian_policy.envs.EnvSpec` reserves for DAgger
    recordings (CanyonRun: 1200..1999); ``[]`` for an env without a record or without such a row."""
    spec = find_env_spec(env_id)
    rows = () if spec is None else spec.reserved_seeds
    return [range(first, last + 1) for first, last, use in rows if use == DAGGER_USE]

#: fields each round sets itself; a recipe or an override that sets them is refused
DERIVED_FIELDS = {
    "record.seed": "first_seed + seeds_per_round * (k - 1)",
    "record.dataset.root": "recordings + '_k'",
    "record.dataset.repo_id": "'local/' + the name of record.dataset.root",
    "record.dataset.overwrite": "never: a finished recording is skipped",
    "record.augment.policy": "the learner's round k - 1; the recipe writes '{learner}'",
    "train.output_dir": "output_root / name + '_dagger' (round 1), '_daggerk' (round k)",
    "train.resume": "true when the round's folder already holds a run",
    "train.overwrite": "never: a finished round is skipped",
}
#: fields each round from round 1 on sets itself: no round override may set them either
ROUND_FIELDS = {
    "train.init_from": "the run folder of round k - 1",
    "train.data.extra_roots": "train.data.extra_roots + the recordings of rounds 1 .. k",
}
#: config fields a run may change between two invocations (how it runs, not what it trains)
RESUMABLE_TRAIN_FIELDS = ("resume", "overwrite", "progress")

#: what ``record.augment.policy`` holds in a recipe: each round puts its learner there
LEARNER = "{learner}"

T = TypeVar("T")


def _dagger_record() -> RecordConfig:
    return RecordConfig(augment=AugmentConfig(enabled=True, mode="policy", policy=LEARNER))


@dataclass
class DaggerConfig:
    """``guardian-policy dagger RECIPE [--a.b=value ...]``: behaviour cloning, then DAgger rounds."""

    # --- what is trained and recorded ---
    train: TrainConfig = field(default_factory=TrainConfig)
    """Round 0's training (plain cloning on ``train.data.root``, the expert's flights); every
    later round starts from it, with ``round_overrides``, its own folder, ``init_from`` and
    the DAgger recordings so far joined after ``train.data.extra_roots``."""
    record: RecordConfig = field(default_factory=_dagger_record)
    """Every round's DAgger recording (``augment.mode=policy``: the expert labels, the learner
    flies the bursts); seed, folder and learner are set by the round (``augment.policy`` holds
    the placeholder ``'{learner}'``)."""

    # --- how many rounds, where they go ---
    rounds: int = 5
    """DAgger rounds after round 0 (0: plain behaviour cloning only)."""
    output_root: str = "runs"
    """Folder of the rounds' run folders."""
    name: str = "guardian_{head}"
    """Name of the run; ``{head}`` is replaced by ``train.policy.head``. Round 0 trains into
    ``output_root/name``, round 1 into ``output_root/name_dagger``, round k into
    ``output_root/name_daggerk``."""
    recordings: str = "data_local/dagger"
    """Round k records into ``recordings_k`` (LeRobot repo id ``local/<its name>``)."""
    learner: str | None = None
    """Name (under ``output_root``; ``{head}`` allowed) of the DAgger run whose round k - 1 flies
    recording k; null: this run. A run with another learner shares that run's recordings
    (their steps are then already done): the same DAgger flights for two heads."""

    # --- seeds ---
    first_seed: int = 1200
    """First seed of round 1's recording; round k records seeds ``first_seed + seeds_per_round
    * (k - 1) + i``, ``i < record.episodes``. They must lie in the env's DAgger seeds
    (:func:`dagger_seeds`), where it has them."""
    seeds_per_round: int = 100
    """Seeds set aside for each round (at least ``record.episodes``)."""

    # --- one-off changes ---
    round_overrides: dict[int, list[str]] = field(default_factory=dict)
    """``--train.a.b=value`` / ``--record.a.b=value`` overrides that hold from round k on (a
    later round's override of the same field wins), e.g. ``{1: [--train.steps=2000]}``."""

    # --- running ---
    dry_run: bool = False
    """Print every step, its folder and whether it is done; run nothing."""

    def __post_init__(self) -> None:
        if self.rounds < 0:
            raise ValueError(f"rounds must be >= 0. Got {self.rounds}.")
        for key in ("output_root", "name", "recordings"):
            if not getattr(self, key):
                raise ValueError(f"{key} must be a non-empty string. Got {getattr(self, key)!r}.")
        for key in ("name", "learner"):
            value = getattr(self, key)
            if value is None:
                continue
            try:
                named = value.format(head=self.train.policy.head)
            except (KeyError, IndexError, ValueError) as err:
                raise ValueError(f"{key} may hold the placeholder {{head}} only. Got {value!r} ({err}).") from None
            if not named or "/" in named or named in (".", ".."):
                raise ValueError(f"{key} must be a folder name (no '/'). Got {value!r}.")
        if self.seeds_per_round < 1:
            raise ValueError(f"seeds_per_round must be a positive integer. Got {self.seeds_per_round}.")
        if self.record.episodes > self.seeds_per_round:
            raise ValueError(
                f"record.episodes must be <= seeds_per_round={self.seeds_per_round}, or the rounds' "
                f"seeds overlap. Got {self.record.episodes}."
            )
        if self.rounds:
            first, last = self.round_seeds(1)[0], self.round_seeds(self.rounds)[-1]
            ranges = dagger_seeds(self.record.env.id)
            if ranges and not any(first in r and last in r for r in ranges):
                spans = ", ".join(f"{r.start}..{r.stop - 1}" for r in ranges)
                raise ValueError(
                    f"first_seed, seeds_per_round and rounds must keep the recordings in the DAgger "
                    f"seeds {spans} of {self.record.env.id}. Got seeds "
                    f"{first}..{last} (first_seed={self.first_seed}, seeds_per_round="
                    f"{self.seeds_per_round}, rounds={self.rounds})."
                )
            if first < TEST_SEEDS.stop:
                raise ValueError(f"first_seed must be >= {TEST_SEEDS.stop} (0..99 are the held-out "
                                 f"test seeds). Got {self.first_seed}.")
        augment = self.record.augment
        if not (augment.enabled and augment.mode == "policy"):
            raise ValueError(
                "record.augment must fly the learner (enabled: true, mode: policy). Got "
                f"enabled={augment.enabled}, mode={augment.mode!r}."
            )
        defaults = {"record": _dagger_record(), "train": TrainConfig()}
        for key, how in DERIVED_FIELDS.items():
            section, rest = key.split(".", 1)
            value, default = _get(getattr(self, section), rest), _get(defaults[section], rest)
            if value != default:
                raise ValueError(f"{key} is set by each round ({how}); leave it out. Got {value!r}.")
        if not isinstance(self.round_overrides, dict):
            raise ValueError(f"round_overrides must map rounds to override lists. Got {self.round_overrides!r}.")
        for k, overrides in self.round_overrides.items():
            if not (isinstance(k, int) and 0 <= k):
                raise ValueError(f"round_overrides keys must be rounds (integers >= 0). Got {k!r}.")
            if not isinstance(overrides, list):
                raise ValueError(f"round_overrides[{k}] must be a list of --a.b=value. Got {overrides!r}.")
            for arg in overrides:
                key, eq, _ = str(arg).removeprefix("--").partition("=")
                if not (str(arg).startswith(("--train.", "--record.")) and eq):
                    raise ValueError(f"round_overrides[{k}] entries must be --train.a.b=value or "
                                     f"--record.a.b=value. Got {arg!r}.")
                how = DERIVED_FIELDS.get(key) or ROUND_FIELDS.get(key)
                if how is not None:
                    raise ValueError(f"round_overrides[{k}] must not set {key} (set by each round: "
                                     f"{how}). Got {arg!r}.")

    # --- what each round's steps are ---

    @property
    def run_name(self) -> str:
        """``name`` with its ``{head}``."""
        return self.name.format(head=self.train.policy.head)

    def round_dir(self, k: int, name: str | None = None) -> str:
        """Run folder of round ``k`` of ``name`` (default: this run)."""
        suffix = "" if k == 0 else "_dagger" if k == 1 else f"_dagger{k}"
        return str(Path(self.output_root) / f"{name or self.run_name}{suffix}")

    def learner_dir(self, k: int) -> str:
        """The policy that flies recording ``k``: round ``k - 1`` of ``learner`` (or of this run)."""
        learner = self.learner.format(head=self.train.policy.head) if self.learner else None
        return self.round_dir(k - 1, learner)

    def recording_root(self, k: int) -> str:
        """Dataset folder of round ``k``'s recording."""
        return f"{self.recordings}_{k}"

    def round_seeds(self, k: int) -> list[int]:
        """Seeds of round ``k``'s recording (``k >= 1``)."""
        first = self.first_seed + self.seeds_per_round * (k - 1)
        return list(range(first, first + self.record.episodes))


def _get(obj: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return obj


@dataclass(frozen=True)
class RoundPlan:
    """What round ``round`` runs: its recording (None for round 0) and its training."""

    round: int
    record: RecordConfig | None
    train: TrainConfig


def _with_overrides(base: T, overrides: list[str], where: str) -> T:
    """``base`` with ``--a.b=value`` overrides applied by the recipe parser (a copy if none)."""
    if not overrides:
        return copy.deepcopy(base)
    fd, path = tempfile.mkstemp(suffix=".yaml", prefix="dagger-round-")
    try:
        with os.fdopen(fd, "w") as f:
            draccus.dump(base, f)
        try:
            return parse_recipe(type(base), [path, *overrides])
        except RecipeError as err:
            raise RecipeError(f"{where}: {err}") from err
    finally:
        os.unlink(path)


def plan(cfg: DaggerConfig) -> list[RoundPlan]:
    """The configs of rounds ``0 .. cfg.rounds``: what ``guardian-policy record`` and
    ``guardian-policy train`` are run with (``train.resume`` is decided when the round runs)."""
    rounds = []
    for k in range(cfg.rounds + 1):
        overrides = [a for j in sorted(cfg.round_overrides) if j <= k for a in cfg.round_overrides[j]]
        where = f"round_overrides up to round {k}"
        train = _with_overrides(cfg.train, [a.replace("--train.", "--", 1) for a in overrides
                                            if a.startswith("--train.")], where)
        train.output_dir = cfg.round_dir(k)
        record = None
        if k == 0:
            rounds.append(RoundPlan(0, None, train))
            continue
        train.init_from = cfg.round_dir(k - 1)
        train.data.extra_roots = [*cfg.train.data.extra_roots,
                                  *(cfg.recording_root(j) for j in range(1, k + 1))]
        record = _with_overrides(cfg.record, [a.replace("--record.", "--", 1) for a in overrides
                                              if a.startswith("--record.")], where)
        record.seed = cfg.round_seeds(k)[0]
        root = cfg.recording_root(k)
        record.dataset.root, record.dataset.repo_id = root, f"local/{Path(root).name}"
        record.augment.policy = cfg.learner_dir(k)
        rounds.append(RoundPlan(k, record, train))
    return rounds


# --- is a step done? ---


def _flat(obj: Any, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in (dataclasses.asdict(obj) if dataclasses.is_dataclass(obj) else obj).items():
        if isinstance(v, dict) and k in ("policy", "data", "augment", "optim", "eval"):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _training_done(cfg: TrainConfig) -> bool:
    """Whether ``cfg.output_dir`` holds the finished run of ``cfg``.

    Raises:
        FileExistsError: the folder holds a run of another config (naming the fields).
    """
    run_dir = Path(cfg.output_dir)
    saved = run_dir / "train_config.yaml"
    if not saved.is_file():
        return False
    theirs, ours = _flat(parse_recipe(TrainConfig, [str(saved)])), _flat(cfg)
    differ = [k for k in sorted(set(theirs) | set(ours))
              if k not in RESUMABLE_TRAIN_FIELDS and theirs.get(k) != ours.get(k)]
    if differ:
        diffs = "; ".join(f"{k}: {theirs.get(k)!r} there, {ours.get(k)!r} here" for k in differ[:4])
        raise FileExistsError(
            f"{run_dir} holds a run of another config ({diffs}). Delete it, or give this run "
            "another name (--name) or output_root."
        )
    final = run_dir / "final_metrics.json"
    return final.is_file() and json.loads(final.read_text()).get("steps") == cfg.steps


def _recording_done(cfg: RecordConfig) -> bool:
    """Whether ``cfg.dataset.root`` holds every episode of ``cfg`` (raises FileExistsError,
    as the recorder does, for a folder of another recording)."""
    root = Path(cfg.dataset.root)
    if not root.exists():
        return False
    todo, _ = resume_plan(cfg, root, [cfg.seed + i for i in range(cfg.episodes)])
    return not todo


def _check_learner(cfg: DaggerConfig, k: int) -> None:
    path = cfg.learner_dir(k)
    try:
        resolve_pretrained(path)
    except (FileNotFoundError, ValueError) as err:
        raise FileNotFoundError(
            f"learner: recording {k} is flown by {path} (round {k - 1} of "
            f"{cfg.learner or cfg.run_name}), which holds no trained policy yet; run that "
            f"run's dagger first. ({err})"
        ) from None


# --- running ---


def _say(cfg: DaggerConfig, k: int, text: str) -> None:
    print(f"dagger {cfg.run_name} round {k}/{cfg.rounds}: {text}", file=sys.stderr, flush=True)


def _span(seeds: list[int]) -> str:
    return f"{seeds[0]}..{seeds[-1]}"


def run(cfg: DaggerConfig, command: str | None = None) -> list[dict[str, Any]]:
    """Run (or, with ``cfg.dry_run``, list) every step of ``cfg``; finished steps are skipped.

    Args:
        cfg: the config (recipe + overrides).
        command: the command line, kept in each round's run folder and dataset card with
            the round named (None: ``guardian-policy dagger`` and the config's name).

    Returns:
        one ``{"round", "step", "path", "status"}`` per step, status ``"done"`` (found
        finished), ``"ran"`` or ``"planned"`` (dry run, not finished).
    """
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    command = command or f"guardian-policy dagger --name={cfg.name}"
    steps: list[dict[str, Any]] = []
    for rnd in plan(cfg):
        k = rnd.round
        if rnd.record is not None:
            rec = rnd.record
            what = (f"record {rec.dataset.root} (seeds {_span(cfg.round_seeds(k))}, "
                    f"learner {rec.augment.policy})")
            status = "done" if _recording_done(rec) else "planned" if cfg.dry_run else "ran"
            if status == "ran":
                _check_learner(cfg, k)
                _say(cfg, k, what)
                summary = run_recording(rec, command=f"{command}  # round {k}: recording")
                if summary.interrupted:
                    # the recorder stopped on a signal, keeping its episodes: no round trains
                    # on an unfinished recording
                    raise KeyboardInterrupt
            else:
                _say(cfg, k, f"{what}: {'done, skipped' if status == 'done' else 'to do'}")
            steps.append({"round": k, "step": "record", "path": rec.dataset.root, "status": status})
        tr = rnd.train
        start = f"from {tr.init_from}" if tr.init_from else "from scratch"
        n = 1 + len(tr.data.extra_roots)
        what = f"train {tr.output_dir} ({tr.steps} steps {start}, {n} dataset{'s' * (n > 1)})"
        status = "done" if _training_done(tr) else "planned" if cfg.dry_run else "ran"
        if status == "ran":
            resume = Path(tr.output_dir).exists()
            _say(cfg, k, what + (": resuming" if resume else ""))
            run_training(dataclasses.replace(tr, resume=resume), command=f"{command}  # round {k}")
        else:
            _say(cfg, k, f"{what}: {'done, skipped' if status == 'done' else 'to do'}")
        steps.append({"round": k, "step": "train", "path": tr.output_dir, "status": status})
    if not cfg.dry_run:
        _say(cfg, cfg.rounds, f"finished; the last round is {cfg.round_dir(cfg.rounds)}")
    return steps


def parse_config(argv: list[str]) -> DaggerConfig:
    """DaggerConfig from ``[RECIPE, --overrides...]``; a bare ``--dry_run`` means ``--dry_run=true``.

    Raises:
        FileNotFoundError: ``RECIPE`` is not a file.
        RecipeError: naming the unknown or invalid field (and the recipe).
    """
    return parse_recipe(DaggerConfig, argv, flags=("dry_run",))


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``guardian-policy dagger``; returns the exit status (2: a bad recipe,
    override or folder, printed as ``error: ...``; 130: interrupted)."""
    def dagger(args: list[str], command: str) -> int:
        run(parse_config(args), command=command)
        return 0

    return run_recipe_command("dagger", argv, USAGE, dagger, "interrupted: the same command resumes where it stopped")


if __name__ == "__main__":
    sys.exit(main())
