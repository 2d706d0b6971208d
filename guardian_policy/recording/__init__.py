"""Recording flights into LeRobot datasets (``guardian-policy record RECIPE``).

The recipe's config in :mod:`~guardian_policy.recording.config`, the command in
:mod:`~guardian_policy.recording.record`, one recording in
:mod:`~guardian_policy.recording.recorder` (each episode committed to disk as it completes),
parallel workers and merging in :mod:`~guardian_policy.recording.parallel`, closed-loop
augmentation (perturbations, DAgger's learner) in :mod:`~guardian_policy.recording.augment`,
people at the stick in :mod:`~guardian_policy.recording.live_recording`, a dataset's
flights again under another sensor in :mod:`~guardian_policy.recording.replay`, and the
small toy env of the tests and benchmarks in :mod:`~guardian_policy.recording.toy`. Pilots
come by name from :mod:`guardian_policy.pilots`; this package adds two of its own there,
``toy`` and ``replay``. The datasets' format is :mod:`guardian_policy.data`.
"""

from typing import Any

from guardian_policy.pilots import pilot_names, register_pilot
from guardian_policy.recording.augment import AugmentConfig
from guardian_policy.recording.config import DatasetConfig, EnvConfig, PilotConfig, RecordConfig
from guardian_policy.recording.parallel import merge_datasets


def _toy(env: Any, **kwargs: Any) -> Any:
    from guardian_policy.recording.toy import ToyPilot  # importing it registers the toy env's id

    return ToyPilot(**kwargs)


def _replay(env: Any, **kwargs: Any) -> Any:
    # the replay pilot reads LeRobot datasets: loaded when one is built
    from guardian_policy.recording.replay import ReplayPilot

    return ReplayPilot(env, **kwargs)


# pilots that exist for recordings only: the toy env's, and a dataset's flights again
for _name, _factory in (("toy", _toy), ("replay", _replay)):
    if _name not in pilot_names():
        register_pilot(_name, _factory)

__all__ = ["AugmentConfig", "DatasetConfig", "EnvConfig", "PilotConfig", "RecordConfig", "merge_datasets"]
