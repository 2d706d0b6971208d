"""Saved policies on the Hugging Face Hub: ids, the local cache, the upload and the model card.

A Hub id is ``"org/name"``. Loading goes through ``huggingface_hub.snapshot_download``,
which keeps each revision as ``<cache>/models--org--name/snapshots/<commit>/`` (with
``refs/<branch>`` holding a branch's commit). While ``HF_HUB_OFFLINE`` is set only that
cache is read (``local_files_only=True``: ``snapshot_download`` then resolves a branch or
tag through ``refs/`` and a 40-hex commit directly, and never opens a connection).
"""

from __future__ import annotations

import argparse
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from guardian_policy.envs.canyon.spec import CANYON_RUN_ID
from guardian_policy.utils.files import atomic_write_text, read_json

PRETRAINED_DIR = Path(__file__).resolve().parent.parent / "pretrained"
"""The shipped policies, one folder each (installed with the package)."""

HUB_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]*/[A-Za-z0-9][A-Za-z0-9_.\-]*")
"""What a Hub model id may be: ``org/name``, exactly one ``/`` (``..`` is refused apart)."""
MODEL_CARD_NAME = "README.md"
_TRUE = {"1", "ON", "YES", "TRUE"}


def is_hub_id(value: object) -> bool:
    """Whether ``value`` reads as a Hub model id ``"org/name"`` (one ``/``, no ``..``)."""
    return isinstance(value, str) and HUB_ID.fullmatch(value) is not None and ".." not in value


def check_hub_id(repo_id: object, name: str = "repo_id") -> str:
    """``repo_id`` if it is a Hub id, else a ValueError naming ``name`` and the value."""
    if not is_hub_id(repo_id):
        raise ValueError(f"{name} must be a Hugging Face Hub id 'org/name' (letters, digits, '-', '_', "
                         f"'.'; exactly one '/'; no '..'). Got {repo_id!r}.")
    return repo_id


def check_revision(revision: object) -> str | None:
    """``revision`` (a branch, tag or commit) if usable, else a ValueError naming it."""
    if revision is None:
        return None
    # refs/<revision> is a path in the cache: nothing may climb out of it
    if (not isinstance(revision, str) or not revision or ".." in revision
            or revision.startswith(("/", "\\")) or "\\" in revision):
        raise ValueError(f"revision must be a branch, tag or commit hash (no '..', no leading '/'). "
                         f"Got {revision!r}.")
    return revision


def hub_offline() -> bool:
    """Whether ``HF_HUB_OFFLINE`` is set, read now as well as when huggingface_hub was imported
    (it reads the variable once, at import)."""
    # huggingface_hub loads only for Hub ids
    from huggingface_hub import constants

    return bool(constants.HF_HUB_OFFLINE) or os.environ.get("HF_HUB_OFFLINE", "").upper() in _TRUE


def hub_cache_dir(cache_dir: str | Path | None = None) -> Path:
    """The Hub cache read: ``cache_dir``, else huggingface_hub's (``HF_HUB_CACHE``, or
    ``HF_HOME/hub``, as of its import)."""
    # huggingface_hub loads only for Hub ids
    from huggingface_hub import constants

    return Path(cache_dir) if cache_dir is not None else Path(constants.HF_HUB_CACHE)


def hub_snapshot(repo_id: str, files: Sequence[str], *, revision: str | None = None,
                 cache_dir: str | Path | None = None) -> Path:
    """The local folder of ``repo_id`` at ``revision`` holding ``files``.

    Offline (``HF_HUB_OFFLINE`` set) the snapshot must already be in the cache; online the
    missing ``files`` (and only those: no pickles, nothing else of the repo) are downloaded
    into it.

    Args:
        repo_id: ``"org/name"``.
        files: the file names wanted from the repo.
        revision: branch, tag or commit (None: ``"main"``).
        cache_dir: the Hub cache (None: :func:`hub_cache_dir`).

    Raises:
        FileNotFoundError: the id or revision is not in the cache (offline) or not on the
            Hub; the message names the id, the revision and the cache.
    """
    # huggingface_hub loads only for Hub ids
    from huggingface_hub import snapshot_download

    # huggingface_hub loads only for Hub ids
    from huggingface_hub.errors import (
        GatedRepoError,
        HfHubHTTPError,
        LocalEntryNotFoundError,
        RepositoryNotFoundError,
        RevisionNotFoundError,
    )

    check_hub_id(repo_id, "name_or_path")
    check_revision(revision)
    cache = hub_cache_dir(cache_dir)
    offline = hub_offline()
    shown = revision or "main"
    try:
        folder = snapshot_download(repo_id, repo_type="model", revision=revision, cache_dir=str(cache),
                                   local_files_only=offline, allow_patterns=list(files),
                                   library_name="guardian-policy")
    except LocalEntryNotFoundError as err:
        how = ("HF_HUB_OFFLINE is set, so only the cache is read" if offline
               else "the Hub could not be reached")
        raise FileNotFoundError(
            f"name_or_path {repo_id!r} at revision {shown!r} is not in the Hugging Face cache {cache} "
            f"(no {_cache_entry(cache, repo_id, revision)}; {how}). Download it where the Hub is "
            f"reachable (`hf download {repo_id} --revision {shown}` fills that cache), or point "
            f"HF_HUB_CACHE / HF_HOME at a cache that has it."
        ) from err
    except (RepositoryNotFoundError, GatedRepoError, RevisionNotFoundError, HfHubHTTPError) as err:
        raise FileNotFoundError(
            f"name_or_path {repo_id!r} at revision {shown!r} could not be fetched from the Hub into "
            f"{cache}: {err}"
        ) from err
    return Path(folder)


def _cache_entry(cache: Path, repo_id: str, revision: str | None) -> str:
    """Where the cache would hold that revision, for error messages."""
    repo = cache / ("models--" + repo_id.replace("/", "--"))
    rev = revision or "main"
    if re.fullmatch(r"[0-9a-f]{40}", rev):
        return str(repo / "snapshots" / rev)
    return f"{repo / 'refs' / rev} naming a folder of {repo / 'snapshots'}"


SUMMARY_NAME = "training_summary.json"
"""A shipped policy's training record: its commands, data and held-out evaluation."""
DEFAULT_TEST_ENV = CANYON_RUN_ID
"""The env the evaluation CLI flies when a summary names none (its own default)."""
ROLES = {
    "canyon_cfc": "the guardian `f_G` of the shared-autonomy system: a CfC network that flies "
                  "CanyonRun from its raycast image and instruments; its VisualBackProp saliency "
                  "is the attention the switch compares with the pilot's",
    "canyon_lstm": "the LSTM baseline of `canyon_cfc`: the same data and training budget, an "
                   "LSTM head in place of the CfC",
    "canyon_pilot_intermediate": "the pilot-imitation network `f_R` of CanyonRun: it clones the "
                                 "simulated `intermediate` pilot, and its saliency stands in for "
                                 "that pilot's attention",
    "forest_cfc": "the ForestTarget guardian (drone preset, RGB camera): a CfC network that flies "
                  "a quadrotor through a forest to a chair",
    "forest_pilot_intermediate": "the pilot-imitation network `f_R` of ForestTarget: it clones "
                                 "the simulated `intermediate` pilot",
}
"""What each shipped policy is for, by folder name (one sentence of its card)."""
_CARD_METRICS = (
    ("crash_rate", "crash rate", "Wilson"),
    ("success_rate", "success rate", "Wilson"),
    ("reward", "mean episode return", "normal"),
    ("waypoint_fraction", "share of the waypoints caught", None),
    ("max_deviation", "mean of the paper's max deviation d (m)", "normal"),
)
"""(summary key, what the card calls it, its interval) of the held-out figures shown."""
_INDEX_METRICS = ("crash_rate", "reward", "success_rate")
"""The held-out figures of the card's ``model-index``."""


_ROUND_COLUMNS = (("success_rate", "success", "{:.1%}"), ("crash_rate", "crash", "{:.1%}"),
                  ("waypoint_fraction", "waypoints", "{:.1%}"), ("reward", "return", "{:.2f}"),
                  ("max_deviation", "max(d) m", "{:.2f}"))


def _rounds_table(rounds: list[dict[str, Any]]) -> list[str]:
    """The card's table of training rounds, each on the same held-out flights; the last is the
    card's policy."""
    cols = [c for c in _ROUND_COLUMNS if all(c[0] in r for r in rounds)]
    lines = ["## Training rounds", "",
             "Each round of the recipe flown alone on the same held-out flights as above:", "",
             "| round | policy | flights | " + " | ".join(c[1] for c in cols) + " |",
             "|---|---|---|" + "---|" * len(cols)]
    for k, r in enumerate(rounds):
        cells = [fmt.format(float(r[key])) for key, _, fmt in cols]
        this = " (this policy)" if k == len(rounds) - 1 else ""
        lines.append(f"| {k} | `{r['policy']}`{this} | {r.get('episodes', '?')} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def _fields(config: Any) -> dict[str, Any]:
    if isinstance(config, dict):
        return dict(config)
    if hasattr(config, "to_dict"):
        return config.to_dict()
    raise TypeError(f"config must be a GuardianConfig or its dict (config.json). Got "
                    f"{type(config).__name__}.")


def _dataset_names(summary: dict[str, Any]) -> list[str]:
    """The training datasets' folder names (a joined root is ``a+b+...``)."""
    root = str((summary.get("dataset") or {}).get("root") or "")
    return [Path(part).name for part in root.split("+") if part]


def _test_env(test: dict[str, Any]) -> tuple[str, dict[str, Any], list | None]:
    env = test.get("env") or {}
    return (env.get("env_id") or DEFAULT_TEST_ENV, dict(env.get("env_kwargs") or {}),
            env.get("reset_options") or None)


def _seed_span(seeds: list[int]) -> str:
    if seeds and seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}..{seeds[-1]}"
    return ", ".join(map(str, seeds))


def _front_matter(name: str, fields: dict[str, Any], summary: dict[str, Any] | None) -> str:
    env_tag: list[str] = []
    meta: dict[str, Any] = {
        "library_name": "guardian-policy",
        "license": "apache-2.0",
        "pipeline_tag": "robotics",
        "tags": ["robotics", "torchrl", "lerobot", "shared-autonomy", "visual-backprop",
                 "imitation-learning", "simulation", str(fields.get("head", "cfc"))],
    }
    test = (summary or {}).get("test_closed_loop")
    # no ``datasets`` key: the training data are recorded locally by the recipes, not on the
    # Hub, and the key names Hub ids; the card's text names them
    if test:
        env_id, env_kwargs, _ = _test_env(test)
        short = env_id.rsplit("/", 1)[-1]
        env_tag = [short.split("-v")[0].lower()]
        kwargs = ", ".join(f"{k}={v}" for k, v in env_kwargs.items())
        metrics = [{"type": key, "value": round(float(test[key]), 4),
                    "name": f"{label} ({test['episodes']} flights)"}
                   for key, label, _ in _CARD_METRICS if key in _INDEX_METRICS and key in test]
        meta["model-index"] = [{
            "name": name,
            "results": [{
                "task": {"type": "robotics", "name": "closed-loop flight, policy alone"},
                "dataset": {"type": env_id, "split": "test",
                            "name": f"{short}{f' ({kwargs})' if kwargs else ''}, held-out seeds "
                                    f"{_seed_span(list(test.get('seeds', [])))}"},
                "metrics": metrics,
            }],
        }]
    meta["tags"] += env_tag
    return yaml.safe_dump(meta, sort_keys=False, allow_unicode=True, width=100)


def model_card(repo_id: str | None, config: Any, summary: dict[str, Any] | None = None, *,
               name: str | None = None) -> str:
    """The Hub model card (``README.md``) of a saved guardian.

    With a ``summary`` (a shipped policy's ``training_summary.json``) the card also names
    the training datasets in its text, carries a ``model-index`` of the held-out evaluation (crash rate, reward,
    success rate where the env has one), those figures with their 95% intervals, the
    training command and the limitations; without it, the architecture and how to load it.

    Args:
        repo_id: ``"org/name"`` the card is written for, or None for a shipped folder
            (the card then loads it by ``name``).
        config: the policy's :class:`~guardian_policy.policies.configuration_guardian.GuardianConfig`
            or its ``config.json`` dict.
        summary: the folder's training summary, or None.
        name: the shipped name (the folder's; default: ``summary["name"]``).

    Raises:
        ValueError: neither ``repo_id`` nor a name is known.
    """
    fields = _fields(config)
    if repo_id is not None:
        check_hub_id(repo_id)
    name = name or (summary or {}).get("name")
    if repo_id is None and not name:
        raise ValueError("repo_id must be a Hub id, or name (or summary['name']) the shipped "
                         f"name, for the card to say how to load it. Got repo_id None, name {name!r}.")
    title = repo_id or name
    load = repo_id or name
    where = "" if repo_id else "  # shipped in the package; an upload's Hub id loads it too"
    rows = "\n".join(f"| `{k}` | `{fields[k]}` |" for k in (
        "head", "image_shape", "observation_key", "state_key", "state_indices", "action_head",
        "action_low", "action_high", "hidden_size", "dt") if k in fields)
    role = ROLES.get(str(name), "a `guardian_policy` policy") if summary is not None else None
    lines = ["---", _front_matter(str(title), fields, summary).rstrip(), "---", "", f"# {title}", ""]
    if role:
        lines += [f"`{name}` is {role}. It maps an image (and instrument state) to an action, "
                  "its VisualBackProp saliency and the saliency's weighted center, as a TorchRL "
                  'TensorDict module with a recurrent state ("Towards Cooperative Flight Control '
                  'Using Visual-Attention", Yin et al.).', ""]
    else:
        lines += ["A `guardian_policy` guardian: image (and instrument state) -> action, its "
                  "VisualBackProp saliency and the saliency's weighted center, as a TorchRL "
                  "TensorDict module with a recurrent state (\"Towards Cooperative Flight "
                  'Control Using Visual-Attention", Yin et al.).', ""]
    lines += [
        "## Use", "", "```python", "from guardian_policy.policies import GuardianPolicy", "",
        f'policy = GuardianPolicy.from_pretrained("{load}"){where}', "```", "",
        "In TorchRL, `guardian_policy.envs.torchrl_env(env_id, policy=policy)` builds an env with",
        "the keys it reads and its recurrent-state primer.", "",
    ]
    test = (summary or {}).get("test_closed_loop")
    if test:
        env_id, env_kwargs, options = _test_env(test)
        seeds = list(test.get("seeds", []))
        kw = f" with `{env_kwargs}`" if env_kwargs else ""
        opts = f", cycling {len(options)} reset options" if options else ""
        lines += [
            "## Held-out evaluation", "",
            f"The policy flying alone on `{env_id}`{kw}, {test['episodes']} flights from the "
            f"held-out seeds {_seed_span(seeds)}{opts} (`python -m "
            f"guardian_policy.training.evaluation {name or load}` flies them again):", "",
            "| figure | value | 95% interval |", "|---|---|---|",
        ]
        for key, label, how in _CARD_METRICS:
            if key not in test:
                continue
            ci = test.get(f"{key}_ci95")
            shown = f"{ci[0]:.3f} .. {ci[1]:.3f} ({how})" if ci and how else "-"
            lines.append(f"| {label} | {float(test[key]):.3f} | {shown} |")
        lines += ["", "Closed-loop flights are chaotic: on another CPU the same seed can fly "
                  "another flight, so these figures repeat statistically, within their "
                  "intervals, and exactly only on the machine that flew them.", ""]
    rounds = (summary or {}).get("rounds")
    if test and rounds:
        lines += _rounds_table([*rounds, {**test, "policy": test.get("policy", name)}])
    lines += ["## Architecture", "", "| field | value |", "|---|---|", rows, ""]
    if summary is not None:
        commands = list(summary.get("commands") or [])
        data = _dataset_names(summary)
        fingerprint = str((summary.get("dataset") or {}).get("fingerprint") or "")[:16]
        lines += ["## Training", "", "```bash", *commands, "```", ""]
        if data:
            lines.append(
                f"Behaviour cloning on {', '.join(f'`{d}`' for d in data)} (recorded locally by "
                "the repository's recording recipes; dataset fingerprint "
                f"`{fingerprint}`), {summary.get('steps', '?')} steps; the checkpoint kept "
                f"({summary.get('checkpoint', '?').replace(' (', ', ').rstrip(')')}) is the one that flew best on validation "
                "seeds disjoint from the held-out ones.")
            lines.append("")
        lines += [
            "## Limitations", "",
            "A research artefact for the shared-autonomy experiment, not a reliable controller"
            + (f": alone it crashes in {float(test['crash_rate']):.0%} of the held-out flights."
               if test else "."),
            f"It was trained and evaluated in simulation only (`{_test_env(test or {})[0]}`, "
            "the sensor and vehicle model of its recordings), reads no position in the world "
            "and has flown nothing real.", "",
            "The repository's `hub_card.md` (guardian_policy) tells the whole story: the "
            "training data and procedure, the experts' figures, what was tried, and what "
            "repeats where.", "",
        ]
    lines += [
        "## Files", "",
        "- `config.json`: the architecture; `weights_sha256` is the SHA-256 of the weights, "
        "checked on load.",
        "- `model.safetensors`: the weights (no pickle).",
    ]
    if summary is not None:
        lines.append(f"- `{SUMMARY_NAME}` (in the package): the commands, data, checkpoint and "
                     "held-out evaluation this card is written from.")
    return "\n".join(lines) + "\n"


def folder_model_card(folder: str | Path, repo_id: str | None = None) -> str:
    """:func:`model_card` of a saved-policy folder, from its ``config.json`` and (where
    present) its ``training_summary.json``; the shipped name is the folder's.

    Raises:
        FileNotFoundError: ``folder`` has no ``config.json``.
    """
    folder = Path(folder)
    if not (folder / "config.json").is_file():
        raise FileNotFoundError(f"folder must be a saved policy with config.json. Got {str(folder)!r}.")
    config = read_json(folder / "config.json")
    summary = read_json(folder / SUMMARY_NAME) if (folder / SUMMARY_NAME).is_file() else None
    return model_card(repo_id, config, summary, name=folder.name)


def upload_card(repo_id: str, config: Any, saved: Path, source: Path | None) -> str:
    """The card ``push_to_hub`` uploads with the policy saved in ``saved``.

    ``source`` is the folder the policy was loaded from (None: built in memory). While the
    weights are still that folder's (same ``weights_sha256``), its own ``README.md`` goes
    up, else the card generated from its training summary; weights changed since (a
    fine-tuned copy), or no such folder: the architecture card for ``repo_id``.
    """
    if source is not None and (source / "config.json").is_file():
        ours = read_json(saved / "config.json").get("weights_sha256")
        if ours is not None and read_json(source / "config.json").get("weights_sha256") == ours:
            if (source / MODEL_CARD_NAME).is_file():
                return (source / MODEL_CARD_NAME).read_text()
            if (source / SUMMARY_NAME).is_file():
                return folder_model_card(source, repo_id)
    return model_card(repo_id, config)


def write_model_cards(folders: Sequence[str | Path]) -> list[Path]:
    """Write :func:`folder_model_card` to ``<folder>/README.md`` for each folder."""
    return [atomic_write_text(Path(f) / MODEL_CARD_NAME, folder_model_card(f)) for f in folders]


def push_files(folder: Path, repo_id: str, files: Sequence[str], *, revision: str | None = None,
               private: bool | None = None, token: str | None = None, commit_message: str,
               api: Any = None) -> Any:
    """One commit to ``repo_id`` adding ``folder/<name>`` for each of ``files``, nothing else.

    Args:
        folder: where the files are.
        repo_id: ``"org/name"``, created (``exist_ok``) if missing.
        files: names in ``folder``, uploaded under the same names.
        revision: the branch committed to (created if missing; None: ``"main"``).
        private: visibility of a repo created here (None: the account's default).
        token: a Hub token (None: the logged-in one); ignored when ``api`` is given.
        commit_message: the commit's message.
        api: an ``huggingface_hub.HfApi`` (None: ``HfApi(token=token)``).

    Returns:
        what ``api.create_commit`` returns (a ``CommitInfo``).

    Raises:
        RuntimeError: ``HF_HUB_OFFLINE`` is set and no ``api`` was given.
    """
    # huggingface_hub loads only for Hub ids
    from huggingface_hub import CommitOperationAdd, HfApi

    check_hub_id(repo_id)
    check_revision(revision)
    if api is None:
        if hub_offline():
            raise RuntimeError(f"push_to_hub({repo_id!r}) needs the Hub, and HF_HUB_OFFLINE is set. "
                               "Unset it to upload.")
        api = HfApi(token=token)
    missing = [name for name in files if not (folder / name).is_file()]
    if missing:
        raise FileNotFoundError(f"{folder} lacks {missing}, which the upload must hold.")
    api.create_repo(repo_id, repo_type="model", private=private, exist_ok=True)
    if revision is not None and revision != "main":
        api.create_branch(repo_id, branch=revision, repo_type="model", exist_ok=True)
    operations = [CommitOperationAdd(path_in_repo=name, path_or_fileobj=str(folder / name))
                  for name in files]
    return api.create_commit(repo_id, operations, commit_message=commit_message, repo_type="model",
                             revision=revision)


def main(argv: list[str] | None = None) -> None:
    """``python -m guardian_policy.policies.hub [FOLDER ...]``: write the model cards of
    saved-policy folders (default: every shipped policy)."""
    parser = argparse.ArgumentParser(description=main.__doc__.split("\n")[0])
    parser.add_argument("folders", nargs="*", help="saved-policy folders (default: the shipped ones)")
    args = parser.parse_args(argv)
    folders = args.folders or sorted(p for p in PRETRAINED_DIR.iterdir() if (p / SUMMARY_NAME).is_file())
    for path in write_model_cards(folders):
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
