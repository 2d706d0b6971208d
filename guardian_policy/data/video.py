"""Image streams stored as video (LeRobot ``"video"`` features): codec choice, decoding, PSNR.

A 144x256 RGB float image is 442 kB; as a float copy (``complementary_info.<key>_float``) 100 flights
of 20-60 s would take 10-30 GB. LeRobot's video features instead encode each episode's
frames into an MP4 (frames of several episodes are concatenated into one file, each
episode found by its ``videos/<key>/from_timestamp`` in ``meta/episodes``).

Codec and backend are set explicitly, never left to LeRobot 0.4.4's defaults:

- encoding: ``vcodec="libsvtav1"`` (LeRobot's default, with its fixed options crf 30,
  keyframe every 2 frames, preset 12, yuv420p). Measured on ForestTarget 144x256 frames
  (60 frames, three seasons): 2.4 kB/frame, 3 ms/frame to encode, PSNR against the
  rendered float image 33.0 dB (worst frame) / 36.6 dB (mean); h264 at the same crf gives
  1.3 kB/frame but 30.6 / 33.1 dB, hevc 1.1 kB/frame and 28.0 / 32.6 dB. A whole recorded
  expert flight (seed 3004, 239 frames): 2.1 kB/frame, PSNR 32.1 dB worst / 35.8 dB mean.
- decoding: ``"pyav"``. LeRobot picks ``torchcodec`` whenever the package is importable by
  name (``importlib.util.find_spec``), even where its shared library does not load (as
  here), and then fails at the first frame. We pass ``video_backend="pyav"`` to every
  ``LeRobotDataset``, and for training read whole files sequentially with PyAV
  (:func:`read_video_column`), about 1 ms/frame, instead of a keyframe seek per window.

Decoded frames are 8-bit (the video's yuv420p, converted to RGB by FFmpeg), so a loader
gets ``uint8 (N, C, H, W)`` and scales by 1/255, as for the PNG image feature.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

VIDEO_BACKEND = "pyav"
"""Decoder handed to LeRobot (``video_backend``): torchcodec does not load on this platform."""
DEFAULT_VCODEC = "libsvtav1"
"""Encoder handed to LeRobot (``vcodec``); see the module docstring for the measurements."""


def quiet_encoder() -> None:
    """Silence SVT-AV1's banner (printed on stderr for every episode); errors still show."""
    os.environ.setdefault("SVT_LOG", "1")


def decode_file(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Every frame of the first video stream of ``path``, in presentation order.

    Returns:
        ``(times, frames)``: ``times`` (N,) float64 seconds, ``frames`` (N, H, W, 3) uint8 RGB.
    """
    # PyAV loads only for video datasets
    import av

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"video file {path} is missing (the dataset is incomplete).")
    times, frames = [], []
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        for frame in container.decode(stream):
            times.append(float(frame.pts * frame.time_base))
            frames.append(frame.to_ndarray(format="rgb24"))
    if not frames:
        raise ValueError(f"video file {path} holds no frame.")
    t = np.asarray(times)
    order = np.argsort(t, kind="stable")
    return t[order], np.stack(frames)[order]


def read_video_column(ds: Any, key: str, rows: Iterable[int] | None = None) -> np.ndarray:
    """The frames of video feature ``key`` for the rows of ``ds``'s ``hf_dataset``.

    Each video file is decoded once, front to back; a row's frame is the one nearest to
    the episode's ``from_timestamp`` plus the row's ``timestamp`` (LeRobot's own lookup),
    which must lie within half a frame period.

    Args:
        ds: a ``LeRobotDataset`` with ``key`` among ``ds.meta.video_keys``.
        key: e.g. ``"observation.images.image"``.
        rows: positions in ``ds.hf_dataset`` (default: all, in stored order).

    Returns:
        (N, C, H, W) uint8, one frame per row.

    Raises:
        ValueError: ``key`` is not a video feature, or a timestamp has no frame.
    """
    if key not in ds.meta.video_keys:
        raise ValueError(f"key must be a video feature of {ds.root} ({ds.meta.video_keys}). Got {key!r}.")
    hf = ds.hf_dataset.with_format("numpy", columns=["episode_index", "timestamp"])[:]
    ep_col, ts_col = np.asarray(hf["episode_index"]), np.asarray(hf["timestamp"], dtype=np.float64)
    idx = np.arange(len(ep_col)) if rows is None else np.asarray(list(rows), dtype=np.int64)
    c, h, w = ds.meta.features[key]["shape"]
    out = np.empty((len(idx), c, h, w), dtype=np.uint8)
    half = 0.5 / ds.fps
    by_file: dict[Path, list[int]] = {}
    for pos, r in enumerate(idx):
        by_file.setdefault(ds.root / ds.meta.get_video_file_path(int(ep_col[r]), key), []).append(pos)
    for path, positions in by_file.items():
        times, frames = decode_file(path)
        pos = np.asarray(positions)
        eps = ep_col[idx[pos]]
        start = np.array([ds.meta.episodes[int(e)][f"videos/{key}/from_timestamp"] for e in eps])
        query = start + ts_col[idx[pos]]
        j = np.clip(np.searchsorted(times, query), 1, len(times) - 1)
        j = np.where(np.abs(times[j - 1] - query) <= np.abs(times[j] - query), j - 1, j)
        err = np.abs(times[j] - query)
        if (err > half).any():
            k = int(np.argmax(err))
            raise ValueError(
                f"{path}: no frame within {half:.3f} s of t = {query[k]:.3f} s (episode "
                f"{int(eps[k])}); nearest at {times[j[k]]:.3f} s. The video and the data files "
                "disagree: re-record the dataset."
            )
        out[pos] = frames[j].transpose(0, 3, 1, 2)  # HWC -> CHW
    return out


def psnr(decoded: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Peak signal-to-noise ratio (dB) per image of images in [0, 1].

    Args:
        decoded, reference: (..., C, H, W) floats in [0, 1] (or uint8, scaled by 1/255).

    Returns:
        (...) float64; ``inf`` where the images are equal.
    """
    a, b = (np.asarray(x, dtype=np.float64) / (255.0 if np.asarray(x).dtype == np.uint8 else 1.0)
            for x in (decoded, reference))
    if a.shape != b.shape or a.ndim < 3:
        raise ValueError(f"decoded and reference must have the same shape (..., C, H, W). "
                         f"Got {a.shape} and {b.shape}.")
    mse = ((a - b) ** 2).mean(axis=(-3, -2, -1))
    with np.errstate(divide="ignore"):
        return 10.0 * np.log10(1.0 / mse)
