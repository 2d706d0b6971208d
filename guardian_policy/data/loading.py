"""Sequence loading of LeRobot v3.0 datasets for recurrent behaviour cloning.

The dataset is opened with lerobot 0.4.4's ``LeRobotDataset`` (local ``root``, never the
hub) after its files are checked, its columns are read once into memory, and
:class:`SequenceDataset` cuts each episode into windows of ``T`` frames. A window never
spans two episodes: the last window of an episode is padded by repeating its last frame,
and ``mask`` is False there (LeRobot's ``*_is_pad`` convention, inverted). This is the
same as LeRobot's ``delta_timestamps = {key: [i / fps for i in range(T)]}`` sampled at
the window starts, without the per-frame Python cost.

Video: a dataset whose image feature is stored as video (dtype ``"video"``, e.g. the
ForestTarget recordings) is decoded with PyAV once, file by file, into uint8 frames kept in
memory (110 kB per 144x256 frame: 1 GB per 10,000 frames); windows are scaled to float on
access, as for the 8-bit PNG feature. See :mod:`guardian_policy.data.video`.

Disk: LeRobot reads parquet through ``datasets.Dataset.from_parquet``, which keeps an
Arrow copy of every dataset it opens in the HF cache (``HF_DATASETS_CACHE``, default
``~/.cache/huggingface/datasets``); point that at a roomy disk for large datasets.

A sample (and, with a leading batch dim ``B``, a batch):

==================  ====================  ==============================================
key                 shape                 meaning
==================  ====================  ==============================================
``observation``     (T, C, H, W) float32  image in [0, 1] (float copy if the dataset has it,
                                          else the 8-bit image or video frame / 255)
``action``          (T, A) float32        the label
``is_init``         (T, 1) bool           True at the window's first frame (state reset)
``mask``            (T,) bool             True on real frames, False on end padding
``episode_index``   (T,) int64
``frame_index``     (T,) int64            frame within the episode
``state``           (T, S) float32        if the dataset has ``observation.state``
``gaze``            (T, 3) float32        if the dataset has ``observation.gaze``
``perturbed``       (T,) bool             if the dataset has it (augmentation frames)
``intervention``    (T,) bool             if the dataset has it (a guardian flew)
==================  ====================  ==============================================
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from guardian_policy.data import features as F
from guardian_policy.data.durable import COMMIT_META
from guardian_policy.data.video import VIDEO_BACKEND, read_video_column
from guardian_policy.utils.checks import check_tensor

OBSERVATION, ACTION, IS_INIT, MASK = "observation", "action", "is_init", "mask"
EPISODE_INDEX, FRAME_INDEX, STATE, GAZE = "episode_index", "frame_index", "state", "gaze"
OPTIONAL = {STATE: F.STATE, GAZE: F.GAZE, "perturbed": "perturbed", "intervention": "intervention"}
"""batch key -> dataset feature, loaded when the dataset has it."""


class DatasetFileError(ValueError):
    """A dataset file is missing, truncated or unreadable; ``path`` names it."""

    def __init__(self, path: Path | str, problem: str) -> None:
        self.path = Path(path)
        super().__init__(f"{self.path}: {problem}")


def _read_parquet_meta(path: Path, what: str) -> Any:
    # parquet is read only here
    import pyarrow.parquet as pq

    if not path.is_file():
        raise DatasetFileError(path, f"{what} is missing (the dataset is incomplete).")
    try:
        return pq.read_metadata(path)
    except Exception as err:  # pyarrow raises ArrowInvalid / OSError for torn files
        raise DatasetFileError(
            path,
            f"{what} is truncated or not a parquet file ({type(err).__name__}: {err}). "
            "A recording killed while it saved an episode leaves such a file: the same "
            "guardian-policy record command repairs it (guardian_policy.data.repair_recording); "
            "a dataset written otherwise must re-record those episodes.",
        ) from err


def verify_files(root: str | Path) -> dict:
    """Check that every file a LeRobot v3.0 dataset needs is present and readable.

    Returns:
        the dataset's ``meta/info.json``.

    Raises:
        DatasetFileError: naming the first missing, truncated or inconsistent file.
    """
    # parquet is read only here
    import pyarrow.parquet as pq

    root = Path(root)
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise DatasetFileError(info_path, "meta/info.json is missing: not a LeRobot dataset root.")
    try:
        info = json.loads(info_path.read_text())
    except json.JSONDecodeError as err:
        raise DatasetFileError(info_path, f"is not valid JSON ({err}).") from err
    if info.get("codebase_version") != "v3.0":
        raise DatasetFileError(
            info_path,
            f"codebase_version must be 'v3.0' (LeRobot 0.4.4). Got "
            f"{info.get('codebase_version')!r}; convert older datasets with "
            "lerobot/datasets/v30/convert_dataset_v21_to_v30.py.",
        )
    _read_parquet_meta(root / "meta" / "tasks.parquet", "the tasks table")
    ep_files = sorted((root / "meta" / "episodes").glob("*/*.parquet"))
    if not ep_files:
        raise DatasetFileError(
            root / "meta" / "episodes",
            "holds no episode metadata parquet file "
            "(a recording that was not finalized, or no episode was saved).",
        )
    rows: dict[tuple[int, int], int] = {}
    n_eps = 0
    for path in ep_files:
        _read_parquet_meta(path, "an episode metadata file")
        t = pq.read_table(path, columns=["data/chunk_index", "data/file_index", "length"])
        n_eps += t.num_rows
        for c, f, n in zip(*(t.column(i).to_pylist() for i in range(3)), strict=True):
            rows[(c, f)] = rows.get((c, f), 0) + n
    if n_eps != info.get("total_episodes"):
        killed = (root / COMMIT_META).is_file()
        raise DatasetFileError(
            root / "meta" / "episodes",
            f"lists {n_eps} episodes, meta/info.json says {info.get('total_episodes')}"
            + ("; a recording killed while it saved an episode: the same guardian-policy "
               "record command repairs and resumes it, guardian_policy.data.repair_recording"
               "(root) only repairs it." if killed else "."),
        )
    for (c, f), expected in sorted(rows.items()):
        path = root / info["data_path"].format(chunk_index=c, file_index=f)
        md = _read_parquet_meta(path, "a data file")
        if md.num_rows != expected:
            raise DatasetFileError(
                path, f"holds {md.num_rows} frames, the episode metadata expects {expected}."
            )
    return info


def open_dataset(root: str | Path, *, repo_id: str | None = None, **kwargs: Any):
    """``LeRobotDataset`` at a local ``root`` after :func:`verify_files` (offline).

    ``kwargs`` go to ``LeRobotDataset`` (``episodes``, ``delta_timestamps``, ...).
    """
    # LeRobot loads only when a dataset is opened or written
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    # Hugging Face datasets loads only with a dataset
    import datasets

    verify_files(root)
    datasets.disable_progress_bars()
    # LeRobot would pick torchcodec whenever it is installed, loadable or not.
    kwargs.setdefault("video_backend", VIDEO_BACKEND)
    return LeRobotDataset(repo_id or f"local/{Path(root).name}", root=root, **kwargs)


def required_features(
    config: Any = None,
    *,
    image_name: str,
    image_shape: Sequence[int] | None = None,
    action_dim: int | None = None,
) -> dict:
    """The features a policy config needs, for :func:`~.features.check_features`.

    Args:
        config: anything with ``image_shape`` (C, H, W) and ``action_dim`` (e.g. a
            ``GuardianConfig``); explicit ``image_shape`` / ``action_dim`` win.
        image_name: the image's name in the dataset: its float copy
            (``complementary_info.<name>_float``, or ``observation.<name>`` in older
            recordings), preferred, or ``observation.images.<name>`` (PNG or video).
    """
    shape = tuple(image_shape or getattr(config, "image_shape", None) or (3, 19, 33))
    adim = int(action_dim or getattr(config, "action_dim", None) or 2)
    return {
        (
            F.float_feature_key(image_name),
            F.float_feature_key(image_name, legacy=True),
            F.image_feature_key(image_name),
        ): (
            ("float32", "image"),  # "image" admits video too (check_features)
            shape,
        ),
        F.ACTION: (("float32",), (adim,)),
    }


@dataclass
class Frames:
    """The columns of a dataset in memory, rows in dataset order.

    ``observation`` is (N, C, H, W) float32, or uint8 (scaled on access) when only the
    8-bit image (PNG or video) is present. ``episodes`` maps episode index -> (first row, end row).
    """

    root: str
    fps: int
    columns: dict[str, np.ndarray]
    episodes: dict[int, tuple[int, int]]
    observation_feature: str
    image_name: str
    """The env observation the images were recorded from (``observation.images.<name>``)."""


def load_frames(
    source: Any, config: Any = None, *, image_name: str | None = None, prefer_float: bool = True
) -> Frames:
    """Read the columns training needs from a dataset root or ``LeRobotDataset``.

    Args:
        image_name: the image to read (see :func:`required_features`); None: the dataset's
            one image (:func:`~guardian_policy.data.features.dataset_image_name`).

    Raises:
        DatasetFileError: a file is missing or truncated.
        FeatureMismatchError: listing the features that are missing or mismatched.
        ValueError: ``image_name`` is None and the dataset holds no image or several.
    """
    ds = open_dataset(source) if isinstance(source, str | Path) else source
    if image_name is None:
        image_name = F.dataset_image_name(ds.meta.features, f"dataset {ds.root}")
    req = required_features(config, image_name=image_name)
    chosen = F.check_features(ds.meta.features, req, where=f"dataset {ds.root}")
    obs_key = chosen[next(iter(req))]
    wanted = list(getattr(config, "state_indices", None) or [])
    if wanted:
        size = ds.meta.features.get(F.STATE, {}).get("shape", [0])[0]
        if size <= max(wanted):
            raise ValueError(
                f"the policy reads state entries {wanted} but dataset {ds.root} has "
                f"{'no ' + F.STATE if not size else f'{F.STATE} of size {size}'}."
            )
    if not prefer_float and F.image_feature_key(image_name) in ds.meta.features:
        obs_key = F.image_feature_key(image_name)
    keys = [F.ACTION, "episode_index", "frame_index", "index"]
    keys += [f for f in OPTIONAL.values() if f in ds.meta.features]
    cols = read_columns(ds, keys)
    cols[obs_key] = read_image_column(ds, obs_key)
    order = np.argsort(cols["index"], kind="stable")
    if not np.array_equal(order, np.arange(len(order))):
        cols = {k: v[order] for k, v in cols.items()}
    ep = cols["episode_index"]
    change = np.flatnonzero(np.diff(ep)) + 1
    starts, ends = np.r_[0, change], np.r_[change, len(ep)]
    episodes = {int(ep[s]): (int(s), int(e)) for s, e in zip(starts, ends, strict=True)}
    return Frames(str(ds.root), int(ds.fps), cols, episodes, obs_key, image_name)


def read_columns(ds: Any, keys: Sequence[str]) -> dict[str, np.ndarray]:
    """Non-video columns ``keys`` of ``ds.hf_dataset`` as numpy arrays, rows in stored order."""
    hf = ds.hf_dataset.with_format("numpy", columns=list(keys))[:]
    return {k: np.ascontiguousarray(hf[k]) for k in keys}


def read_image_column(ds: Any, key: str) -> np.ndarray:
    """Image feature ``key`` of every row of ``ds``, channels first, rows in stored order.

    Returns:
        (N, C, H, W): float32 for a float copy, uint8 for a PNG image or a video frame
        (decoded with PyAV, :func:`~guardian_policy.data.video.read_video_column`).
    """
    dtype = ds.meta.features[key]["dtype"]
    if dtype == "video":
        return read_video_column(ds, key)
    col = read_columns(ds, [key])[key]
    if dtype == "image":
        col = np.ascontiguousarray(col.transpose(0, 3, 1, 2))  # HWC -> CHW
    return col


def concat_frames(parts: Sequence[Frames]) -> Frames:
    """One :class:`Frames` of several datasets' frames; episodes are renumbered in order.

    Raises:
        ValueError: the parts differ in fps or in their columns.
    """
    if not parts:
        raise ValueError("parts must hold at least one Frames. Got none.")
    first = parts[0]
    for p in parts[1:]:
        if (p.fps != first.fps or set(p.columns) != set(first.columns)
                or p.observation_feature != first.observation_feature or p.image_name != first.image_name):
            raise ValueError(f"datasets {first.root} and {p.root} must have the same fps and features to be "
                             f"joined. Got fps {first.fps} / {p.fps}, features {sorted(first.columns)} / "
                             f"{sorted(p.columns)}.")
    if len(parts) == 1:
        return first
    columns = {k: np.concatenate([p.columns[k] for p in parts]) for k in first.columns}
    episodes, offset, number = {}, 0, 0
    for p in parts:
        for _, (s, e) in sorted(p.episodes.items()):
            episodes[number] = (s + offset, e + offset)
            number += 1
        offset += len(p.columns[F.ACTION])
    # episode_index must follow the renumbering: windows never cross an episode boundary
    ep_col = np.empty(offset, dtype=columns["episode_index"].dtype)
    for k, (s, e) in episodes.items():
        ep_col[s:e] = k
    columns["episode_index"] = ep_col
    return Frames("+".join(p.root for p in parts), first.fps, columns, episodes, first.observation_feature,
                  first.image_name)


class SequenceDataset(torch.utils.data.Dataset):
    """Windows of ``seq_len`` consecutive frames, each inside one episode.

    Args:
        frames: from :func:`load_frames`, or a dataset root / ``LeRobotDataset``.
        seq_len: ``T``, frames per window.

    Keyword Args:
        episodes: episode indices to use (a split); None: all.
        stride: frames between window starts; default ``seq_len`` (every frame once).
        config: policy config for the feature check (``image_shape``, ``action_dim``).
        image_name: the image's name in the dataset when ``frames`` is a root; None: its one image.
        extra: more per-row arrays (N, ...) by batch key, cut into the same windows (a
            training loss's own targets).

    Examples:
        >>> ds = SequenceDataset("datasets/canyon_expert_small", 32)   # doctest: +SKIP
        >>> ds[0]["observation"].shape, ds[0]["mask"].shape            # doctest: +SKIP
        (torch.Size([32, 3, 19, 33]), torch.Size([32]))
    """

    def __init__(
        self,
        frames: Frames | Any,
        seq_len: int,
        *,
        episodes: Sequence[int] | None = None,
        stride: int | None = None,
        config: Any = None,
        image_name: str | None = None,
        extra: Mapping[str, np.ndarray] | None = None,
    ) -> None:
        if not isinstance(seq_len, int | np.integer) or seq_len < 1:
            raise ValueError(f"seq_len must be a positive integer. Got {seq_len!r}.")
        stride = seq_len if stride is None else stride
        if not isinstance(stride, int | np.integer) or stride < 1:
            raise ValueError(f"stride must be a positive integer or None. Got {stride!r}.")
        self.frames = (
            frames
            if isinstance(frames, Frames)
            else load_frames(frames, config, image_name=image_name)
        )
        known = self.frames.episodes
        eps = sorted(known) if episodes is None else [int(e) for e in episodes]
        unknown = [e for e in eps if e not in known]
        if unknown:
            raise ValueError(
                f"episodes must be indices of {self.frames.root} (0..{max(known)}). "
                f"Got unknown {unknown[:10]}."
            )
        self.seq_len, self.stride, self.episodes = int(seq_len), int(stride), eps
        # (row of the window's first frame, end row of its episode)
        self.windows = np.array(
            [
                (s + k, e)
                for ep in eps
                for s, e in [known[ep]]
                for k in range(0, e - s, self.stride)
            ],
            dtype=np.int64,
        ).reshape(-1, 2)
        c = self.frames.columns
        self._obs = torch.from_numpy(c[self.frames.observation_feature])
        self._tensors = {
            ACTION: torch.from_numpy(c[F.ACTION]),
            EPISODE_INDEX: torch.from_numpy(c["episode_index"]),
            FRAME_INDEX: torch.from_numpy(c["frame_index"]),
        }
        for key, feat in OPTIONAL.items():
            if feat in c:
                self._tensors[key] = torch.from_numpy(c[feat])
        rows = len(c[F.ACTION])
        for key, value in (extra or {}).items():
            if key in self._tensors or key in (OBSERVATION, MASK, IS_INIT) or len(value) != rows:
                raise ValueError(f"extra[{key!r}] must be a new key with one row per frame ({rows}). "
                                 f"Got {len(value)} rows.")
            self._tensors[key] = torch.from_numpy(np.ascontiguousarray(value))
        self._steps = torch.arange(self.seq_len)

    def __len__(self) -> int:
        return len(self.windows)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        start, end = (int(v) for v in self.windows[i])
        rows = start + self._steps
        mask = rows < end
        rows = rows.clamp(max=end - 1)  # pad by repeating the episode's last frame
        obs = self._obs[rows]
        obs = obs.float().div_(255.0) if obs.dtype == torch.uint8 else obs
        out = {OBSERVATION: obs, MASK: mask, IS_INIT: (self._steps == 0).unsqueeze(-1)}
        for key, t in self._tensors.items():
            out[key] = t[rows]
        return out

    def delta_timestamps(self, keys: Sequence[str] = (F.ACTION,)) -> dict[str, list[float]]:
        """The LeRobot ``delta_timestamps`` that give the same windows from ``LeRobotDataset``."""
        return {k: [i / self.frames.fps for i in range(self.seq_len)] for k in keys}


def split_episodes(
    episodes: int | Sequence[int], val_fraction: float = 0.1, seed: int = 0
) -> tuple[list[int], list[int]]:
    """Split episodes into (train, validation), sorted; the same for the same seed.

    At least one validation episode when ``val_fraction > 0`` and there are 2 or more.
    """
    eps = list(range(episodes)) if isinstance(episodes, int) else [int(e) for e in episodes]
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in [0, 1). Got {val_fraction}.")
    if not eps:
        raise ValueError("episodes must not be empty. Got none.")
    n_val = int(round(val_fraction * len(eps)))
    if val_fraction > 0 and len(eps) >= 2:
        n_val = min(max(n_val, 1), len(eps) - 1)
    perm = np.random.default_rng(seed).permutation(len(eps))
    val = sorted(eps[i] for i in perm[:n_val])
    return sorted(set(eps) - set(val)), val


def load_normalization_stats(
    root: str | Path, keys: Sequence[str] = (F.STATE, F.ACTION)
) -> dict[str, dict[str, torch.Tensor]]:
    """Per-feature statistics (``mean``, ``std``, ``min``, ``max``, ...) from ``meta/stats.json``.

    Images need none (the policy takes [0, 1]); the image features' per-channel stats
    are there too, shaped (C, 1, 1), if asked for.
    """
    path = Path(root) / "meta" / "stats.json"
    if not path.is_file():
        raise DatasetFileError(path, "meta/stats.json is missing (normalization statistics).")
    stats = json.loads(path.read_text())
    missing = [k for k in keys if k not in stats]
    if missing:
        raise ValueError(
            f"keys must be features with statistics in {path}: {sorted(stats)}. "
            f"Got missing {missing}."
        )
    return {k: {s: torch.tensor(v, dtype=torch.float32) for s, v in stats[k].items()} for k in keys}


def _seed_worker(worker_id: int) -> None:
    seed = torch.initial_seed() % 2**32
    np.random.seed(seed)


def make_dataloader(
    dataset: torch.utils.data.Dataset,
    batch_size: int,
    *,
    shuffle: bool = True,
    num_workers: int = 0,
    seed: int = 0,
    drop_last: bool = False,
    pin_memory: bool = False,
) -> torch.utils.data.DataLoader:
    """A DataLoader whose order (and workers' RNGs) depend only on ``seed``.

    Batches are dicts of tensors with a leading ``B`` (see the module table); pass them to
    :func:`batch_to_tensordict` for the policy.
    """
    if batch_size < 1:
        raise ValueError(f"batch_size must be a positive integer. Got {batch_size}.")
    if num_workers < 0:
        raise ValueError(f"num_workers must be >= 0. Got {num_workers}.")
    gen = torch.Generator().manual_seed(int(seed))
    return torch.utils.data.DataLoader(
        dataset,
        batch_size=batch_size,
        shuffle=shuffle,
        num_workers=num_workers,
        generator=gen,
        worker_init_fn=_seed_worker,
        drop_last=drop_last,
        pin_memory=pin_memory,
        persistent_workers=num_workers > 0,
    )


def batch_to_tensordict(batch: dict[str, torch.Tensor], observation_key: str = OBSERVATION):
    """A batch as a ``TensorDict`` of batch size (B, T), the policy's recurrent-mode input.

    ``observation`` is renamed to ``observation_key`` (the policy config's key).
    """
    # tensordict loads only when a batch is converted
    from tensordict import TensorDict

    obs = check_tensor("batch['observation']", batch.get(OBSERVATION), ndim=5, finite=False)
    data = dict(batch)
    data[observation_key] = data.pop(OBSERVATION)
    return TensorDict(data, batch_size=obs.shape[:2])
