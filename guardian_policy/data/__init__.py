"""Demonstration datasets in LeRobot v3.0 format: their features, files and loading.

Features (the LeRobot feature table of an env's observations and actions) in
:mod:`~guardian_policy.data.features`; the package's per-episode metadata in
:mod:`~guardian_policy.data.metadata`; every episode committed to disk as it completes, and
a killed recording repaired, in :mod:`~guardian_policy.data.durable`; image streams stored
as video (codec, PyAV decoding and PSNR) in :mod:`~guardian_policy.data.video`; the dataset
card in :mod:`~guardian_policy.data.card`. Loading for behaviour cloning:
:mod:`~guardian_policy.data.loading`. Recording flights into such datasets (which flies envs
and pilots) is the layer above: :mod:`guardian_policy.recording`.

Nothing here touches the hub: ``HF_HUB_OFFLINE`` defaults to 1 before LeRobot is imported.
"""

import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")

from guardian_policy.data.durable import repair_recording  # noqa: E402
from guardian_policy.data.features import (  # noqa: E402
    IMAGE_QUANTIZATION,
    FeatureMismatchError,
    check_features,
    make_features,
)
from guardian_policy.data.loading import (  # noqa: E402
    DatasetFileError,
    SequenceDataset,
    batch_to_tensordict,
    load_normalization_stats,
    make_dataloader,
    open_dataset,
    split_episodes,
)

__all__ = [
    "IMAGE_QUANTIZATION",
    "DatasetFileError",
    "FeatureMismatchError",
    "SequenceDataset",
    "batch_to_tensordict",
    "check_features",
    "load_normalization_stats",
    "make_dataloader",
    "make_features",
    "open_dataset",
    "repair_recording",
    "split_episodes",
]
