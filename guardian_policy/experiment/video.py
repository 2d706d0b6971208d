"""Flight videos: one frame per control step, who flies and where each one looks.

Each frame (:func:`compose_frame`)::

    +--------------------------------------------------------+
    | status bar: "GUARDIAN  I=1.00" (red) / "PILOT  I=0.00"  |
    +--------------------------+-----------------------------+
    | border | observation |   | chase view (optional),      |
    |        | + saliency  |   | resized to the same height  |
    +--------------------------+-----------------------------+
    | text line                                              |
    +--------------------------------------------------------+

The observation is the ray image (depth in grey, waypoints yellow, obstacles red, as
:func:`observation_rgb` draws it) or, with ``image="rgb"``, a
camera image shown as it is (ForestTarget's RGB), upscaled nearest-neighbour,
with the saliency as a translucent heat overlay; the guardian's attention center is a
magenta cross, the pilot's gaze a cyan circle. Status bar and border turn red while
``I >= 0.5`` (the guardian flies) and are green otherwise.

:class:`FlightVideoWriter` writes the frames as MP4 (libx264 through imageio-ffmpeg) or,
for a path ending in ``.gif``, as an animated GIF. Text is drawn with matplotlib's
FreeType binding (the font Agg uses), so nothing beyond the package's dependencies is
needed and no pygame display is involved.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np


def observation_rgb(image: np.ndarray, saliency: np.ndarray | None = None) -> np.ndarray:
    """(3, H, W) raycast image (+ saliency (H, W)) -> (H, W, 3) uint8 for display."""
    depth, waypoint, obstacle = image[0], image[1], image[2]
    rgb = np.stack([depth, depth, depth], -1) * 0.8
    rgb[waypoint > 0.5] = (1.0, 0.9, 0.1)
    rgb[obstacle > 0.5] = (0.9, 0.2, 0.2)
    if saliency is not None:
        heat = np.stack([saliency, 0.3 * saliency, 1.0 - saliency], -1)
        rgb = 0.65 * rgb + 0.35 * heat * saliency[..., None]
    return (np.clip(rgb, 0, 1) * 255).astype(np.uint8)



__all__ = ["FlightVideoWriter", "compose_frame"]

GUARDIAN_RGB = (220, 30, 30)  # status bar / border while the guardian flies
PILOT_RGB = (30, 150, 60)  # ... while the pilot flies
BACKGROUND_RGB = (20, 20, 24)
GUARDIAN_MARK_RGB = (255, 60, 255)  # the guardian's attention center: cross
PILOT_MARK_RGB = (0, 230, 255)  # the pilot's gaze: circle
BAR_H = 28  # status bar height (px)
TEXT_H = 24  # text line height (px)
BORDER = 8  # border around the observation (px)
SALIENCY_ALPHA = 0.6  # opacity of the heat overlay where the saliency peaks
IMAGE_KINDS = ("raycast", "rgb")  # how compose_frame reads the observation's channels


# ------------------------------------------------------------------------------ text


class _Text:
    """Draws one line of text with FreeType (matplotlib's ``ft2font``), white, antialiased."""

    def __init__(self, size_pt: float = 14.0) -> None:
        # plotting loads only when a figure is drawn
        from matplotlib import font_manager, ft2font

        path = font_manager.findfont(font_manager.FontProperties(family="DejaVu Sans Mono"))
        self._font = ft2font.FT2Font(path)
        self._size = size_pt
        self._cache: dict[str, np.ndarray] = {}

    def bitmap(self, text: str) -> np.ndarray:
        """``(h, w)`` float coverage in [0, 1] of ``text``."""
        if text not in self._cache:
            f = self._font
            f.set_size(self._size, 72)
            f.set_text(text, 0.0)
            f.draw_glyphs_to_bitmap(antialiased=True)
            img = np.asarray(f.get_image(), dtype=np.float32) / 255.0
            if len(self._cache) > 256:  # per-step texts would grow it without bound
                self._cache.clear()
            self._cache[text] = img
        return self._cache[text]

    def draw(self, frame: np.ndarray, text: str, x: int, y: int,
             rgb: tuple[int, int, int] = (255, 255, 255)) -> None:
        """Draw ``text`` onto ``frame`` ``(H, W, 3)`` uint8 with its top-left at ``(x, y)``."""
        if not text:
            return
        cov = self.bitmap(text)
        h = min(cov.shape[0], frame.shape[0] - y)
        w = min(cov.shape[1], frame.shape[1] - x)
        if h <= 0 or w <= 0:
            return
        a = cov[:h, :w, None]
        region = frame[y:y + h, x:x + w].astype(np.float32)
        frame[y:y + h, x:x + w] = (region * (1 - a) + np.array(rgb, np.float32) * a
                                   ).astype(np.uint8)


_TEXT: _Text | None = None


def _text() -> _Text:
    global _TEXT
    if _TEXT is None:
        _TEXT = _Text()
    return _TEXT


# --------------------------------------------------------------------------- drawing


def _as_array(name: str, value: Any) -> np.ndarray:
    if hasattr(value, "detach"):  # torch tensor, without importing torch here
        value = value.detach().cpu().numpy()
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be an array or tensor of numbers. "
                        f"Got {type(value).__name__}.") from None


def _heat(s: np.ndarray) -> np.ndarray:
    """``(H, W)`` in [0, 1] -> ``(H, W, 3)`` float "hot" colours (black-red-yellow-white)."""
    return np.clip(np.stack([3 * s, 3 * s - 1, 3 * s - 2], -1), 0.0, 1.0)


def _draw_cross(img: np.ndarray, x: float, y: float, rgb: tuple[int, int, int],
                half: int = 9, width: int = 3) -> None:
    H, W = img.shape[:2]
    cx, cy = int(round(x)), int(round(y))
    t = width // 2
    img[max(cy - t, 0):max(cy + t + 1, 0), max(cx - half, 0):max(cx + half + 1, 0)] = rgb
    img[max(cy - half, 0):max(cy + half + 1, 0), max(cx - t, 0):max(cx + t + 1, 0)] = rgb


def _draw_circle(img: np.ndarray, x: float, y: float, rgb: tuple[int, int, int],
                 radius: float = 10.0, width: float = 3.0) -> None:
    H, W = img.shape[:2]
    r_out = radius + width / 2
    y0, y1 = max(int(y - r_out) - 1, 0), min(int(y + r_out) + 2, H)
    x0, x1 = max(int(x - r_out) - 1, 0), min(int(x + r_out) + 2, W)
    if y0 >= y1 or x0 >= x1:
        return
    yy, xx = np.mgrid[y0:y1, x0:x1]
    ring = np.abs(np.hypot(xx + 0.5 - x, yy + 0.5 - y) - radius) <= width / 2
    img[y0:y1, x0:x1][ring] = rgb


def _resize_nearest(img: np.ndarray, height: int, width: int) -> np.ndarray:
    rows = np.minimum((np.arange(height) + 0.5) * img.shape[0] / height, img.shape[0] - 1)
    cols = np.minimum((np.arange(width) + 0.5) * img.shape[1] / width, img.shape[1] - 1)
    return img[rows.astype(int)][:, cols.astype(int)]


def _resize_rgb(img: np.ndarray, height: int) -> np.ndarray:
    """``(h, w, 3)`` uint8 -> height ``height``, aspect kept (bilinear, by Pillow)."""
    from PIL import Image  # imageio's own dependency

    width = max(1, round(img.shape[1] * height / img.shape[0]))
    return np.asarray(Image.fromarray(img).resize((width, height), Image.Resampling.BILINEAR))


def _observation_panel(observation: np.ndarray, saliency: np.ndarray | None, scale: int,
                       image: str = "raycast") -> np.ndarray:
    """``(3, H, W)`` in [0, 1] (+ saliency) -> ``(H * scale, W * scale, 3)`` uint8."""
    obs = np.clip(observation, 0.0, 1.0).astype(np.float32)
    if image == "rgb":
        rgb = (obs.transpose(1, 2, 0) * 255).astype(np.uint8)  # (H, W, 3)
    else:
        rgb = observation_rgb(obs)  # (H, W, 3)
    big = np.repeat(np.repeat(rgb, scale, axis=0), scale, axis=1).astype(np.float32) / 255.0
    if saliency is not None:
        s = _resize_nearest(saliency, big.shape[0], big.shape[1])
        peak = s.max()
        if peak > 0:
            s = s / peak  # the map's scale is arbitrary: show its shape
            a = SALIENCY_ALPHA * s[..., None]
            big = big * (1 - a) + _heat(s) * a
    return (np.clip(big, 0.0, 1.0) * 255).astype(np.uint8)


def compose_frame(observation: Any, saliency: Any = None, guardian_center: Any = None,
                  pilot_gaze: Any = None, intervention: float = 0.0, chase_rgb: Any = None,
                  text: str = "", *, scale: int = 16, chase_width: int | None = None,
                  image: str = "raycast") -> np.ndarray:
    """One video frame (see the module docstring for the layout).

    Args:
        observation: ``(3, H, W)`` in [0, 1] (numpy or torch): a ray image, or RGB with
            ``image="rgb"``.
        saliency: ``(h, w)`` non-negative map (any resolution; drawn over the whole
            observation), or None.
        guardian_center: ``(2,)`` normalized ``(x, y)`` (origin top-left), NaN or None to
            leave out.
        pilot_gaze: likewise for the pilot.
        intervention: ``I``; the guardian is shown in control while ``I >= 0.5``.
        chase_rgb: ``(h, w, 3)`` uint8 chase view, or None.
        text: one line shown at the bottom.
        scale: display pixels per observation pixel.
        chase_width: width of the chase panel (px); None: the chase view's own after
            resizing it to the panel height (0 or None without a chase view: no panel).
        image: ``"raycast"`` (CanyonRun's depth / waypoint / obstacle channels, drawn as
            :func:`observation_rgb` does) or ``"rgb"`` (a camera
            image, ForestTarget's).

    Returns:
        ``(height, width, 3)`` uint8, both even (libx264 needs them so).
    """
    obs = _as_array("observation", observation)
    if obs.ndim != 3 or obs.shape[0] != 3 or obs.size == 0:
        raise ValueError(f"observation must have shape (3, H, W). Got {obs.shape}.")
    if not np.isfinite(obs).all():
        raise ValueError("observation must be finite. Got NaN or inf entries.")
    if not (isinstance(scale, int) and scale >= 1):
        raise ValueError(f"scale must be a positive integer. Got {scale!r}.")
    if image not in IMAGE_KINDS:
        raise ValueError(f"image must be one of {IMAGE_KINDS}. Got {image!r}.")
    sal = None
    if saliency is not None:
        sal = _as_array("saliency", saliency)
        if sal.ndim != 2 or sal.size == 0:
            raise ValueError(f"saliency must have shape (H, W) or be None. Got {sal.shape}.")
        sal = np.where(np.isfinite(sal), np.maximum(sal, 0.0), 0.0)
    I = float(intervention)
    if not math.isfinite(I):
        raise ValueError(f"intervention must be finite. Got {intervention}.")
    guardian = I >= 0.5
    status_rgb = GUARDIAN_RGB if guardian else PILOT_RGB

    panel = _observation_panel(obs, sal, scale, image)  # (Ph, Pw, 3)
    Ph, Pw = panel.shape[:2]
    for name, c, draw, rgb in (("guardian_center", guardian_center, _draw_cross,
                                GUARDIAN_MARK_RGB),
                               ("pilot_gaze", pilot_gaze, _draw_circle, PILOT_MARK_RGB)):
        if c is None:
            continue
        xy = _as_array(name, c)
        if xy.shape != (2,):
            raise ValueError(f"{name} must have shape (2,) (normalized x, y). Got {xy.shape}.")
        if np.isfinite(xy).all():
            draw(panel, xy[0] * Pw, xy[1] * Ph, rgb)

    chase = None
    if chase_rgb is not None:
        chase = np.asarray(chase_rgb)
        if chase.ndim != 3 or chase.shape[2] != 3 or chase.dtype != np.uint8 or chase.size == 0:
            raise ValueError(f"chase_rgb must be an (h, w, 3) uint8 image or None. "
                             f"Got {chase.dtype} of shape {chase.shape}.")
    left_h, left_w = Ph + 2 * BORDER, Pw + 2 * BORDER
    if chase is not None:
        chase = _resize_rgb(chase, left_h)
    if chase_width is not None and not (isinstance(chase_width, int) and chase_width >= 0):
        raise ValueError(f"chase_width must be a non-negative integer or None. Got {chase_width!r}.")
    cw = chase.shape[1] if chase_width is None and chase is not None else (chase_width or 0)
    height, width = BAR_H + left_h + TEXT_H, left_w + cw
    height, width = height + height % 2, width + width % 2  # libx264: even sizes

    frame = np.empty((height, width, 3), np.uint8)
    frame[:] = BACKGROUND_RGB
    frame[:BAR_H] = status_rgb
    top = BAR_H
    frame[top:top + left_h, :left_w] = status_rgb  # the border
    frame[top + BORDER:top + BORDER + Ph, BORDER:BORDER + Pw] = panel
    if chase is not None and cw > 0:
        w = min(cw, chase.shape[1])
        frame[top:top + left_h, left_w:left_w + w] = chase[:, :w]
    writer = _text()
    label = f"{'GUARDIAN' if guardian else 'PILOT'}  I={I:.2f}"
    writer.draw(frame, label, 8, (BAR_H - writer.bitmap(label).shape[0]) // 2)
    if text:
        y = top + left_h + max((TEXT_H - writer.bitmap(text).shape[0]) // 2, 0)
        writer.draw(frame, text, 8, y)
    return frame


# ---------------------------------------------------------------------------- writer


class FlightVideoWriter:
    """Writes a flight video frame by frame (MP4, or GIF for a ``.gif`` path).

    The layout (frame size, chase panel width) is fixed by the first frame: later frames
    without a chase view show an empty panel; a chase view on a later frame when the
    first had none raises.

    Args:
        path: output file; ``.mp4`` (or any ffmpeg container) or ``.gif``.
        fps: frames per second (the env's control rate for real time: 20 for CanyonRun,
            10 for ForestTarget).
        scale: display pixels per observation pixel (16: a 19 x 33 ray image is 304 x 528;
            2: a 144 x 256 camera image is 288 x 512).
        image: how the observation is drawn, ``"raycast"`` or ``"rgb"`` (:func:`compose_frame`).

    Examples:
        >>> import numpy as np, tempfile, os
        >>> path = os.path.join(tempfile.mkdtemp(), "flight.mp4")
        >>> with FlightVideoWriter(path) as video:
        ...     for k in range(3):
        ...         _ = video.add_frame(np.zeros((3, 19, 33)), None, np.array([0.5, 0.5]),
        ...                             np.array([np.nan, np.nan]), intervention=k % 2)
        >>> video.path.exists(), video.frames
        (True, 3)
    """

    def __init__(self, path: str | Path, fps: float = 20, scale: int = 16, image: str = "raycast") -> None:
        self.path = Path(path)
        f = float(fps)
        if not (math.isfinite(f) and f > 0):
            raise ValueError(f"fps must be a positive number. Got {fps}.")
        if not (isinstance(scale, int) and scale >= 1):
            raise ValueError(f"scale must be a positive integer. Got {scale!r}.")
        if image not in IMAGE_KINDS:
            raise ValueError(f"image must be one of {IMAGE_KINDS}. Got {image!r}.")
        self.image = image
        if not self.path.parent.is_dir():
            raise ValueError(f"path must be in an existing folder. Got {str(path)!r} "
                             f"({str(self.path.parent)!r} does not exist).")
        self.fps, self.scale = f, scale
        self.gif = self.path.suffix.lower() == ".gif"
        self.frames = 0
        self._writer: Any = None
        self._size: tuple[int, int] | None = None
        self._chase_width: int | None = None
        self._closed = False

    def _open(self) -> None:
        # imageio loads only when a video is written
        import imageio

        if self.gif:
            # imageio loads only when a video is written
            import imageio.v3 as iio

            self._writer = iio.imopen(self.path, "w", plugin="pillow")
        else:
            # Frames are already even-sized: a macro block of 2 keeps ffmpeg from rescaling.
            self._writer = imageio.get_writer(self.path, fps=self.fps, codec="libx264",
                                              macro_block_size=2, quality=8,
                                              pixelformat="yuv420p")

    def add_frame(self, observation: Any, saliency: Any = None, guardian_center: Any = None,
                  pilot_gaze: Any = None, intervention: float = 0.0, chase_rgb: Any = None,
                  text: str = "") -> np.ndarray:
        """Compose one frame (:func:`compose_frame`) and append it; returns the frame."""
        if self._closed:
            raise RuntimeError(f"FlightVideoWriter for {str(self.path)!r} is closed.")
        if self._size is not None and chase_rgb is not None and not self._chase_width:
            raise ValueError("chase_rgb must be None on every frame when the first frame had "
                             "none (the video's layout is fixed by its first frame).")
        if self._size is None:
            self._chase_width = self._layout_chase_width(observation, chase_rgb)
        frame = compose_frame(observation, saliency, guardian_center, pilot_gaze,
                              intervention, chase_rgb, text, scale=self.scale,
                              chase_width=self._chase_width, image=self.image)
        if self._size is None:
            self._size = frame.shape[:2]
            self._open()
        elif frame.shape[:2] != self._size:
            raise ValueError(f"observation must keep the shape of the first frame's; the frame "
                             f"came out {frame.shape[:2]}, the video is {self._size}.")
        if self.gif:
            self._writer.write(frame, is_batch=False, duration=1000.0 / self.fps, loop=0)
        else:
            self._writer.append_data(frame)
        self.frames += 1
        return frame

    def _layout_chase_width(self, observation: Any, chase_rgb: Any) -> int:
        """Width of the chase panel, chosen on the first frame so the frame width is even
        without padding (padding would shift with later chase views of other sizes)."""
        if chase_rgb is None:
            return 0
        obs_shape = np.shape(observation)
        chase_shape = np.shape(chase_rgb)
        if len(obs_shape) != 3 or len(chase_shape) != 3 or min(chase_shape[:2]) < 1:
            return 0  # compose_frame reports the bad argument
        left_h = obs_shape[1] * self.scale + 2 * BORDER
        left_w = obs_shape[2] * self.scale + 2 * BORDER
        cw = max(1, round(chase_shape[1] * left_h / chase_shape[0]))
        return cw + (left_w + cw) % 2

    def close(self) -> Path:
        """Finish the file and return its path (idempotent).

        Raises:
            RuntimeError: no frame was added (there is nothing to write).
        """
        if not self._closed:
            self._closed = True
            if self._writer is None:
                raise RuntimeError(f"FlightVideoWriter for {str(self.path)!r} got no frames; "
                                   "call add_frame() at least once.")
            self._writer.close()
        return self.path

    def __enter__(self) -> FlightVideoWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
        else:  # leave the original error alone; just release the file
            self._closed = True
            if self._writer is not None:
                self._writer.close()
