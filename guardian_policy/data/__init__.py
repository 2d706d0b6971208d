"""Demonstration datasets in LeRobot v3.0 format: recording and sequence loading.

Recording (``guardian-policy record RECIPE``): :mod:`~guardian_policy.data.record`,
features in :mod:`~guardian_policy.data.features`, pilots by name from
:mod:`guardian_policy.pilots`, closed-loop augmentation in
:mod:`~guardian_policy.data.augment`, parallel workers and merging in
:mod:`~guardian_policy.data.parallel`; every episode committed to disk as it completes, and
a killed recording repaired, in :mod:`~guardian_policy.data.durable`.

Loading for behaviour cloning: :mod:`~guardian_policy.data.loading`. Image streams stored
as video (``dataset.video``, e.g. ``recipes/record_forest_expert.yaml``): codec, PyAV
decoding and PSNR in :mod:`~guardian_policy.data.video`.

Nothing here touches the hub: ``HF_HUB_OFFLINE`` defaults to 1 before LeRobot is imported.
"""

import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")

from guardian_policy.data.augment import AugmentConfig  # noqa: E402
from guardian_policy.data.config import (  # noqa: E402
    DatasetConfig,
    EnvConfig,
    PilotConfig,
    RecordConfig,
)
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
from guardian_policy.data.parallel import merge_datasets  # noqa: E402

__all__ = [
    "IMAGE_QUANTIZATION",
    "AugmentConfig",
    "DatasetConfig",
    "DatasetFileError",
    "EnvConfig",
    "FeatureMismatchError",
    "PilotConfig",
    "RecordConfig",
    "SequenceDataset",
    "batch_to_tensordict",
    "check_features",
    "load_normalization_stats",
    "make_dataloader",
    "make_features",
    "merge_datasets",
    "open_dataset",
    "repair_recording",
    "split_episodes",
]
