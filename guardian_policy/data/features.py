"""The LeRobot features of a guardian_policy demonstration dataset, and checks against them.

One frame ``t`` of an episode holds the observation the pilot saw at step ``t``, the
label and the applied action of that step, and what the step did:

======================================  ===========  =========  ============================
feature                                 dtype        shape      meaning
======================================  ===========  =========  ============================
``observation.images.raycast``          image/video  (C, H, W)  the image, 8 bits (VISUAL)
``complementary_info.raycast_float``    float32      (C, H, W)  the same image, lossless
``observation.state``                   float32      (S,)       the env's state (optional)
``observation.gaze``                    float32      (3,)       pilot gaze ``(x, y, valid)``
``action``                              float32      (A,)       the label: the recorded
                                                                pilot's action at this
                                                                observation
``complementary_info.applied_action``   float32      (A,)       what was sent to the env
                                                                (differs from ``action``
                                                                under perturbation)
``next.reward``                         float32      (1,)       reward of the step
``next.done``                           bool         (1,)       the episode ended with it
``crash``                               bool         (1,)       this step crashed
``waypoint_caught``                     bool         (1,)       this step caught a waypoint
``intervention``                        bool         (1,)       a guardian flew this step
``perturbed``                           bool         (1,)       the applied action was a
                                                                perturbation
======================================  ===========  =========  ============================

Names as LeRobot reads them: lerobot 0.4.4's ``dataset_to_policy_features`` types every
image or video feature VISUAL, every other ``observation*`` feature STATE and every
``action*`` feature ACTION, and ``lerobot-train`` makes every ACTION feature an output and
every other typed feature an input (and windows every ``observation.*`` feature). The float
copy and the applied action are neither an observation a policy should read nor an action
it should predict, so they live under ``complementary_info.``, the prefix LeRobot's own RL
buffer gives per-frame data that is neither (``lerobot.rl.buffer``): LeRobot leaves them
untyped, and a LeRobot policy sees one VISUAL image and one ACTION.

Older recordings name them ``observation.<name>`` and ``action.applied``
(:data:`LEGACY_FLOAT_PREFIX`, :data:`LEGACY_APPLIED_ACTION`); every reader of the package
accepts both (:func:`float_copy_feature`, :func:`applied_action_feature`), and a recording
resumed into such a dataset keeps its names.

Gaze is in normalized image coordinates, origin top-left; ``valid = 0`` (and x = y = 0)
where the pilot has no gaze. The image name follows the env's observation key
(``raycast`` for CanyonRun, ``image`` for ForestTarget). Action names come from the
recipe (``env.action_names``) or from the env's ``EnvSpec.action_names``.

The image feature is an 8-bit PNG per frame (dtype ``image``) or, with ``video=True``, a
frame of the episode's MP4 stream (dtype ``video``, lossy: see
:mod:`guardian_policy.data.video` for the codec and its PSNR). Both are written from the
same rounded uint8 image.

Quantization: LeRobot stores image features as 8-bit PNG. We round (LeRobot itself
truncates floats), so ``|read - recorded| <= 0.5 / 255`` on every pixel of the image
feature; the float copy reads back bit-exact. CanyonRun's depth channel is
``1 - distance / 800 m``, so 8 bits resolve distance in steps of 3.1 m (error up to
1.6 m). Measured on ``datasets/canyon_expert_small``: the median relative distance error
is 3.8% for hits closer than 50 m (5% of hits, the ones that matter for avoiding walls),
1.0% at 50-100 m, 0.3% beyond 200 m; the binary channels are exact. That is why the float
copy is on by default (about 3 kB per frame in all) and the loader prefers it.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

IMAGE_QUANTIZATION = 0.5 / 255.0
"""Largest error of a pixel read back from the 8-bit image feature (values in [0, 1])."""

STATE = "observation.state"
GAZE = "observation.gaze"
ACTION = "action"
COMPLEMENTARY = "complementary_info."
"""Prefix of per-frame data that is neither observation nor action (LeRobot's RL buffer's)."""
ACTION_APPLIED = f"{COMPLEMENTARY}applied_action"
LEGACY_APPLIED_ACTION = "action.applied"
"""The applied action's name in older recordings (LeRobot types it a second ACTION)."""
LEGACY_FLOAT_PREFIX = "observation."
"""The float copy's prefix in older recordings (LeRobot types it STATE)."""
REWARD = "next.reward"
DONE = "next.done"
FLAGS = ("crash", "waypoint_caught", "intervention", "perturbed")


def image_feature_key(name: str) -> str:
    """LeRobot image feature of the env observation ``name`` (``observation.images.<name>``)."""
    return f"observation.images.{name}"


def dataset_image_name(features: Mapping[str, Any], where: str = "the dataset") -> str:
    """The name of the one image a dataset holds (``observation.images.<name>``), the env
    observation it was recorded from: CanyonRun ``"raycast"``, ForestTarget ``"image"``.

    Raises:
        ValueError: the dataset holds no image or several; the message names them and
            says to choose one with ``image_name``.
    """
    prefix = image_feature_key("")
    names = sorted(k[len(prefix):] for k in features if k.startswith(prefix))
    if len(names) != 1:
        raise ValueError(f"image_name must name the image to read when {where} does not hold exactly one "
                         f"({prefix}<name>). Got {names or 'none'}.")
    return names[0]


def float_feature_key(name: str, *, legacy: bool = False) -> str:
    """Lossless float copy of the env observation ``name``: ``complementary_info.<name>_float``
    (``observation.<name>`` with ``legacy``)."""
    return f"{LEGACY_FLOAT_PREFIX}{name}" if legacy else f"{COMPLEMENTARY}{name}_float"


def applied_action_key(*, legacy: bool = False) -> str:
    """The applied action's feature name (``action.applied`` with ``legacy``)."""
    return LEGACY_APPLIED_ACTION if legacy else ACTION_APPLIED


def float_copy_feature(features: Mapping[str, Mapping], name: str) -> str | None:
    """The float copy of image ``name`` a dataset's ``features`` hold, under either name
    (None if it has none)."""
    for key in (float_feature_key(name), float_feature_key(name, legacy=True)):
        ft = features.get(key)
        if ft is not None and ft.get("dtype") == "float32" and len(ft.get("shape", ())) == 3:
            return key
    return None


def applied_action_feature(features: Mapping[str, Mapping]) -> str:
    """The applied action a dataset's ``features`` hold, under either name.

    Raises:
        FeatureMismatchError: the dataset has neither, naming both and what it has.
    """
    for key in (ACTION_APPLIED, LEGACY_APPLIED_ACTION):
        if key in features:
            return key
    raise FeatureMismatchError(
        f"features must hold the applied action ({ACTION_APPLIED} or {LEGACY_APPLIED_ACTION}). "
        f"Got {sorted(features)}."
    )


def uses_legacy_names(features: Mapping[str, Mapping]) -> bool:
    """Whether a dataset was recorded under the older names (``action.applied``): a recording
    resumed into it must write those."""
    return LEGACY_APPLIED_ACTION in features and ACTION_APPLIED not in features


def _flag(names: None = None) -> dict:
    return {"dtype": "bool", "shape": (1,), "names": names}


def make_features(
    observation_space: spaces.Space,
    action_space: spaces.Space,
    *,
    image_key: str,
    state_key: str | None = "state",
    state_names: list[str] | None = None,
    action_names: list[str] | tuple[str, ...] | None = None,
    float_copy: bool = True,
    video: bool = False,
    legacy_names: bool = False,
) -> dict[str, dict]:
    """LeRobot ``features`` for recording an env with a Dict observation.

    Args:
        observation_space: ``Dict`` with an image ``Box(0, 1, (C, H, W))`` under
            ``image_key`` and, optionally, a vector ``Box`` under ``state_key``.
        action_space: a 1-D ``Box``.
        image_key: name of the image in the observation.
        state_key: name of the state vector, or None to record none.
        state_names: names of the state entries (LeRobot ``names``), or None.
        action_names: names of the action entries (A,), or None.
        float_copy: add the lossless float32 copy (:func:`float_feature_key`).
        video: store the image feature as video (dtype ``"video"``) instead of PNGs.
        legacy_names: name the float copy and the applied action as older recordings do
            (``observation.<image_key>``, ``action.applied``), to extend such a dataset.

    Returns:
        feature name -> ``{"dtype", "shape", "names"}``, as ``LeRobotDataset.create`` takes.
    """
    if not isinstance(observation_space, spaces.Dict):
        raise TypeError(
            "observation_space must be a gymnasium Dict space (image + optional state). "
            f"Got {type(observation_space).__name__}."
        )
    if image_key not in observation_space.spaces:
        raise ValueError(
            "image_key must name an entry of the observation space "
            f"{list(observation_space.spaces)}. "
            f"Got {image_key!r}."
        )
    img = observation_space[image_key]
    if not isinstance(img, spaces.Box) or len(img.shape) != 3 or img.shape[0] != 3:
        raise ValueError(
            f"observation[{image_key!r}] must be a Box of shape (3, H, W) in [0, 1] "
            f"(LeRobot images have 3 channels). Got {img}."
        )
    if not isinstance(action_space, spaces.Box) or len(action_space.shape) != 1:
        raise ValueError(f"action_space must be a 1-D Box. Got {action_space}.")
    chw = ["channels", "height", "width"]
    feats: dict[str, dict] = {
        image_feature_key(image_key): {
            "dtype": "video" if video else "image", "shape": img.shape, "names": chw
        }
    }
    if float_copy:
        if "image" in image_key:
            # LeRobot 0.4.4 checks every feature whose name contains "image" as an image
            # ((3, 1, 1) stats) and would reject the float copy's stats.
            raise ValueError(
                "image_key must not contain 'image' when float_copy is on (LeRobot 0.4.4 treats "
                f"any feature named like '*image*' as an image). Got {image_key!r}; rename the "
                "observation entry or set dataset.float_copy=false."
            )
        feats[float_feature_key(image_key, legacy=legacy_names)] = {
            "dtype": "float32", "shape": img.shape, "names": chw
        }
    if state_key is not None:
        if state_key not in observation_space.spaces:
            raise ValueError(
                f"state_key must name an entry of the observation space "
                f"{list(observation_space.spaces)} or be None. Got {state_key!r}."
            )
        st = observation_space[state_key]
        if not isinstance(st, spaces.Box) or len(st.shape) != 1:
            raise ValueError(f"observation[{state_key!r}] must be a 1-D Box. Got {st}.")
        if state_names is not None and len(state_names) != st.shape[0]:
            raise ValueError(
                f"state_names must have {st.shape[0]} entries (the state size). "
                f"Got {len(state_names)}."
            )
        feats[STATE] = {"dtype": "float32", "shape": st.shape, "names": state_names}
    n_act = action_space.shape[0]
    if action_names is not None and len(action_names) != n_act:
        raise ValueError(
            f"action_names must have {n_act} entries (the action size). Got {list(action_names)}."
        )
    act_names = None if action_names is None else list(action_names)
    feats[GAZE] = {"dtype": "float32", "shape": (3,), "names": ["x", "y", "valid"]}
    feats[ACTION] = {"dtype": "float32", "shape": (n_act,), "names": act_names}
    feats[applied_action_key(legacy=legacy_names)] = {
        "dtype": "float32", "shape": (n_act,), "names": act_names
    }
    feats[REWARD] = {"dtype": "float32", "shape": (1,), "names": None}
    feats[DONE] = _flag()
    for flag in FLAGS:
        feats[flag] = _flag()
    return feats


def quantize_image(image: np.ndarray) -> np.ndarray:
    """(C, H, W) float in [0, 1] -> uint8, rounded (error <= 0.5 / 255)."""
    return np.rint(np.clip(image, 0.0, 1.0) * 255.0).astype(np.uint8)


def gaze_vector(sample: Any) -> np.ndarray:
    """``(x, y, valid)`` float32 from a gaze sample ``(t, x, y, valid)`` or None; an invalid
    or non-finite sample gives ``(0, 0, 0)``."""
    if sample is None:
        return np.zeros(3, np.float32)
    _, x, y, valid = sample
    if not (valid and np.isfinite(x) and np.isfinite(y)):
        return np.zeros(3, np.float32)
    return np.array([x, y, 1.0], np.float32)


def build_frame(
    obs: Mapping[str, Any],
    *,
    image_key: str,
    state_key: str | None,
    float_copy: bool,
    label: Any,
    applied: Any,
    gaze: np.ndarray,
    reward: float,
    done: bool,
    crash: bool,
    caught: bool,
    intervention: bool,
    perturbed: bool,
    task: str,
    legacy_names: bool = False,
) -> dict[str, Any]:
    """One ``LeRobotDataset.add_frame`` dict of the features of :func:`make_features` (with
    the same ``legacy_names``)."""
    img = np.asarray(obs[image_key], dtype=np.float32)
    frame: dict[str, Any] = {image_feature_key(image_key): quantize_image(img)}
    if float_copy:
        frame[float_feature_key(image_key, legacy=legacy_names)] = img
    if state_key is not None:
        frame[STATE] = np.asarray(obs[state_key], dtype=np.float32)
    frame[GAZE] = np.asarray(gaze, dtype=np.float32)
    frame[ACTION] = np.asarray(label, dtype=np.float32)
    frame[applied_action_key(legacy=legacy_names)] = np.asarray(applied, dtype=np.float32)
    frame[REWARD] = np.array([reward], np.float32)
    frame[DONE] = np.array([bool(done)])
    frame["crash"] = np.array([bool(crash)])
    frame["waypoint_caught"] = np.array([bool(caught)])
    frame["intervention"] = np.array([bool(intervention)])
    frame["perturbed"] = np.array([bool(perturbed)])
    frame["task"] = task
    return frame


class FeatureMismatchError(ValueError):
    """A dataset lacks features the consumer needs, or has them with another dtype/shape."""


def _storage_of(dtype: str | None) -> str | None:
    """The dtype a requirement names: a video frame reads like an 8-bit image."""
    return "image" if dtype == "video" else dtype


def _describe(ft: Mapping) -> str:
    return f"{ft.get('dtype')} {tuple(ft.get('shape', ()))}"


def check_features(
    features: Mapping[str, Mapping],
    required: Mapping[str | tuple[str, ...], tuple[Iterable[str], tuple[int, ...]]],
    *,
    where: str = "dataset",
) -> dict[str | tuple[str, ...], str]:
    """Check that ``features`` hold every required feature; list all problems at once.

    Args:
        features: a dataset's ``info["features"]``.
        required: name (or a tuple of alternative names, first preferred) ->
            ``(accepted dtypes, shape)``. An accepted ``"image"`` admits ``"video"`` too:
            both are 8-bit camera frames (LeRobot's camera keys), only stored differently.
        where: how the message names the dataset (its root).

    Returns:
        requirement -> the feature name that satisfies it.

    Raises:
        FeatureMismatchError: listing every missing and every mismatched feature.
    """
    chosen: dict[str | tuple[str, ...], str] = {}
    missing, mismatched = [], []
    for names, (dtypes, shape) in required.items():
        alts = (names,) if isinstance(names, str) else tuple(names)
        dtypes = tuple(dtypes)
        want = f"{' or '.join(dtypes)} {tuple(shape)}"
        present = [n for n in alts if n in features]
        if not present:
            missing.append(f"{' or '.join(alts)} ({want})")
            continue
        ok = [
            n
            for n in present
            if _storage_of(features[n].get("dtype")) in dtypes
            and tuple(features[n].get("shape", ())) == tuple(shape)
        ]
        if ok:
            chosen[names] = ok[0]
        else:
            mismatched.extend(
                f"{n}: expected {want}, got {_describe(features[n])}" for n in present
            )
    if missing or mismatched:
        lines = [f"{where} does not have the features this needs."]
        if missing:
            lines.append("  missing: " + "; ".join(missing))
        if mismatched:
            lines.append("  mismatched: " + "; ".join(mismatched))
        lines.append(f"  it has: {', '.join(f'{k} ({_describe(v)})' for k, v in features.items())}")
        raise FeatureMismatchError("\n".join(lines))
    return chosen
