"""Flight videos: frame layout, the intervention border, MP4 and GIF round trips."""

import imageio.v3 as iio
import numpy as np
import pytest
import torch

from guardian_policy.experiment.video import (
    BAR_H,
    BORDER,
    GUARDIAN_RGB,
    FlightVideoWriter,
    compose_frame,
)

H, W, SCALE = 19, 33, 8


def _obs(k=0):
    yy = np.mgrid[0:H, 0:W][0]
    obs = np.zeros((3, H, W), np.float32)
    obs[0] = np.clip((yy - 8) / 12, 0, 1) * 0.8
    obs[1, 8:10, 10 + k:12 + k] = 1.0
    return obs


def _is_red(px, tol=40):
    return bool(np.all(np.abs(px.astype(int) - np.array(GUARDIAN_RGB)) < tol))


def _border_px(frame):
    """A pixel in the middle of the left border (below the status bar)."""
    return frame[BAR_H + frame.shape[0] // 3, BORDER // 2]


def test_mp4_round_trip(tmp_path):
    path = tmp_path / "flight.mp4"
    chase = np.full((120, 160, 3), 90, np.uint8)
    interventions = [0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 1.0, 0.0, 0.0, 1.0]
    sal = np.random.default_rng(0).random((H, W))
    with FlightVideoWriter(path, fps=20, scale=SCALE) as video:
        for k, I in enumerate(interventions):
            frame = video.add_frame(_obs(k), sal, np.array([0.5, 0.5]),
                                    np.array([np.nan, np.nan]) if k % 3 else np.array([0.2, 0.6]),
                                    I, chase, text=f"step {k}")
    assert video.close() == path and path.stat().st_size > 0
    frames = iio.imread(path, plugin="pyav") if _has_pyav() else _read_ffmpeg(path)
    assert len(frames) == 10
    assert frames.shape[1:] == frame.shape
    assert frame.shape[0] % 2 == 0 and frame.shape[1] % 2 == 0
    left_h = H * SCALE + 2 * BORDER
    assert frame.shape[0] == BAR_H + left_h + 24
    assert frame.shape[1] == W * SCALE + 2 * BORDER + round(160 * left_h / 120)
    for got, I in zip(frames, interventions, strict=True):
        assert _is_red(_border_px(got)) == (I >= 0.5)
        assert _is_red(got[BAR_H // 2, -4]) == (I >= 0.5)  # the status bar, right end


def _has_pyav():
    import importlib.util

    return importlib.util.find_spec("av") is not None


def _read_ffmpeg(path):
    import imageio

    with imageio.get_reader(path, format="ffmpeg") as reader:
        return np.stack(list(reader))


def test_gif_and_torch_inputs(tmp_path):
    path = tmp_path / "flight.gif"
    video = FlightVideoWriter(path, fps=10, scale=4)
    for I in (1.0, 0.0, 1.0):
        video.add_frame(torch.from_numpy(_obs()), torch.rand(H, W), torch.tensor([0.5, 0.5]),
                        None, intervention=I)
    video.close()
    video.close()  # idempotent
    frames = iio.imread(path, index=None)
    assert frames.shape[0] == 3 and frames.shape[1:3] == (BAR_H + H * 4 + 2 * BORDER + 24,
                                                         W * 4 + 2 * BORDER)
    assert [_is_red(_border_px(f[..., :3])) for f in frames] == [True, False, True]


def test_compose_frame_markers_and_layout():
    obs = np.zeros((3, H, W), np.float32)
    f = compose_frame(obs, None, np.array([0.5, 0.5]), np.array([0.25, 0.25]), 0.2,
                      scale=SCALE)
    top, left = BAR_H + BORDER, BORDER
    cx, cy = left + int(0.5 * W * SCALE), top + int(0.5 * H * SCALE)
    assert tuple(f[cy, cx]) == (255, 60, 255)  # the guardian's cross, at its center
    assert not _is_red(f[BAR_H + 2, 2])  # the pilot flies: green border
    # nothing is drawn for a NaN center
    g = compose_frame(obs, None, np.array([np.nan, 0.5]), None, 0.2, scale=SCALE)
    assert tuple(g[cy, cx]) != (255, 60, 255)
    assert _is_red(compose_frame(obs, intervention=0.5, scale=SCALE)[BAR_H + 2, 2])


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="observation"):
        compose_frame(np.zeros((H, W)))
    with pytest.raises(ValueError, match="saliency"):
        compose_frame(_obs(), np.zeros((2, H, W)))
    with pytest.raises(ValueError, match="guardian_center"):
        compose_frame(_obs(), None, np.zeros(3))
    with pytest.raises(ValueError, match="chase_rgb"):
        compose_frame(_obs(), chase_rgb=np.zeros((10, 10, 3), np.float32))
    with pytest.raises(ValueError, match="intervention"):
        compose_frame(_obs(), intervention=float("nan"))
    with pytest.raises(ValueError, match="fps"):
        FlightVideoWriter(tmp_path / "a.mp4", fps=0)
    with pytest.raises(ValueError, match="path"):
        FlightVideoWriter(tmp_path / "missing" / "a.mp4")
    video = FlightVideoWriter(tmp_path / "a.mp4", scale=2)
    video.add_frame(_obs())
    with pytest.raises(ValueError, match="chase_rgb"):
        video.add_frame(_obs(), chase_rgb=np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(ValueError, match="observation"):
        video.add_frame(np.zeros((3, H + 1, W), np.float32))
    video.close()
    with pytest.raises(RuntimeError, match="closed"):
        video.add_frame(_obs())
    with pytest.raises(RuntimeError, match="no frames"):
        FlightVideoWriter(tmp_path / "b.mp4").close()
