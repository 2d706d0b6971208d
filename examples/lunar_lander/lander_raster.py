"""A small numpy rasterizer of the Lunar Lander scene: terrain, pad, flags, lander and legs.

pygame's full-size render (600 x 400, then scaled down) costs milliseconds a frame; this one
draws straight into the guardian's small image from the Box2D bodies' world coordinates, in
tens of microseconds: the static part (sky, ground, pad, flags) once per episode
(:meth:`LanderRaster.background`), the moving bodies each step (:meth:`LanderRaster.draw`).

The view is an orthographic side view of the world box ``x_range x y_range`` (metres) with
square pixels; image rows go down (row 0 is the top of the view), as the package's
normalized image coordinates do: ``(x, y)`` in [0, 1] x [0, 1], origin top-left.
"""

from __future__ import annotations

import numpy as np

#: RGB colours in [0, 1]
SKY = (0.02, 0.02, 0.08)
GROUND = (0.55, 0.55, 0.58)
PAD = (1.0, 0.85, 0.1)
POLE = (1.0, 1.0, 1.0)
FLAG = (0.85, 0.8, 0.0)
BODY = (0.55, 0.45, 0.95)
LEG = (0.75, 0.7, 1.0)

SUPERSAMPLE = 3  # k x k samples a pixel for the moving bodies (the legs are under a pixel wide)


class LanderRaster:
    """Draws the scene into a float32 ``(3, height, width)`` image in [0, 1].

    Args:
        height, width: image size in pixels.
        x_range: ``(left, right)`` world x of the view (m).
        y_range: ``(bottom, top)`` world y of the view (m). ``width / height`` must equal
            the view's aspect ratio (square pixels).

    Raises:
        ValueError: a non-positive size, an empty range, or non-square pixels.
    """

    def __init__(self, height: int, width: int, x_range: tuple[float, float],
                 y_range: tuple[float, float]) -> None:
        for name, v in (("height", height), ("width", width)):
            if not (isinstance(v, int | np.integer) and v >= 1):
                raise ValueError(f"{name} must be a positive integer. Got {v!r}.")
        (x0, x1), (y0, y1) = (float(v) for v in x_range), (float(v) for v in y_range)
        if not (x1 > x0 and y1 > y0):
            raise ValueError(f"x_range and y_range must be (low, high) with high > low. "
                             f"Got {x_range}, {y_range}.")
        px_x, px_y = (x1 - x0) / width, (y1 - y0) / height
        if abs(px_x - px_y) > 1e-6 * px_x:
            raise ValueError(f"width / height must equal the view's aspect ratio (square pixels): "
                             f"{width}/{height} vs ({x1 - x0:g} m)/({y1 - y0:g} m).")
        self.height, self.width = int(height), int(width)
        self.x0, self.x1, self.y0, self.y1 = x0, x1, y0, y1
        self.pixel = px_x  # metres a pixel
        # pixel centres in world metres: columns (W,), rows (H,) top to bottom
        self.col_x = x0 + (np.arange(self.width) + 0.5) * px_x
        self.row_y = y1 - (np.arange(self.height) + 0.5) * px_y

    # ---------------------------------------------------------------- coordinates

    def normalize(self, x: float, y: float) -> np.ndarray | None:
        """World point (m) -> normalized image ``(x, y)`` float64 (2,), or None out of view."""
        u = (x - self.x0) / (self.x1 - self.x0)
        v = (self.y1 - y) / (self.y1 - self.y0)
        if 0.0 <= u <= 1.0 and 0.0 <= v <= 1.0:
            return np.array([u, v])
        return None

    # ---------------------------------------------------------------- static scene

    def background(self, terrain: np.ndarray, pad: tuple[float, float, float],
                   flag_height: float, flag_size: tuple[float, float]) -> np.ndarray:
        """Sky, ground below the terrain polyline, the pad strip and its two flags.

        Args:
            terrain: ``(N, 2)`` world points (m) of the ground polyline, x increasing.
            pad: ``(x1, x2, y)``: the pad's ends and height (m).
            flag_height: pole height above the pad (m).
            flag_size: ``(length, height)`` of each flag's triangle (m).

        Returns:
            float32 ``(3, H, W)``.
        """
        img = np.empty((3, self.height, self.width), np.float32)
        img[:] = np.asarray(SKY, np.float32)[:, None, None]
        ground_y = np.interp(self.col_x, terrain[:, 0], terrain[:, 1])  # (W,)
        below = self.row_y[:, None] < ground_y[None, :]  # (H, W)
        img[:, below] = np.asarray(GROUND, np.float32)[:, None]
        x1, x2, y = pad
        # the pad: a strip two pixels deep whose top is the pad's surface, so the pixel
        # holding the pad's centre point (info's waypoint) is pad-coloured
        cols = (self.col_x >= x1) & (self.col_x <= x2)
        rows = (self.row_y <= y + 0.5 * self.pixel) & (self.row_y > y - 1.5 * self.pixel)
        img[:, rows[:, None] & cols[None, :]] = np.asarray(PAD, np.float32)[:, None]
        length, size = flag_size
        for x in (x1, x2):
            pole = np.array([[x - 0.5 * self.pixel, y], [x + 0.5 * self.pixel, y],
                             [x + 0.5 * self.pixel, y + flag_height], [x - 0.5 * self.pixel, y + flag_height]])
            top = y + flag_height
            flag = np.array([[x, top], [x, top - size], [x + length, top - 0.5 * size]])
            self.fill(img, [pole, flag], [POLE, FLAG])
        return img

    # ---------------------------------------------------------------- moving bodies

    def draw(self, background: np.ndarray, bodies: list[tuple[np.ndarray, tuple[float, float, float]]]
             ) -> np.ndarray:
        """A copy of ``background`` with each ``(vertices (N, 2) m, colour)`` convex polygon
        filled on top, in order."""
        img = background.copy()
        self.fill(img, [v for v, _ in bodies], [c for _, c in bodies])
        return img

    def fill(self, img: np.ndarray, polygons: list[np.ndarray],
             colours: list[tuple[float, float, float]]) -> None:
        """Blend convex polygons (world vertices ``(N_i, 2)``, either winding) into ``img``
        ``(3, H, W)`` in place, in order, each by its coverage of ``SUPERSAMPLE x
        SUPERSAMPLE`` samples a pixel.

        The polygons share one bounding box and one broadcast (a frame's three bodies cost
        one set of numpy calls): shorter polygons are padded by repeating their last
        vertex, a zero-length edge that every sample passes.
        """
        n = max(len(v) for v in polygons)
        verts = np.stack([np.concatenate([v, np.repeat(v[-1:], n - len(v), axis=0)]) for v in polygons])
        cols = (verts[..., 0] - self.x0) / self.pixel  # fractional column, (P, N)
        rows = (self.y1 - verts[..., 1]) / self.pixel  # fractional row, (P, N)
        c0, c1 = max(int(np.floor(cols.min())), 0), min(int(np.ceil(cols.max())), self.width)
        r0, r1 = max(int(np.floor(rows.min())), 0), min(int(np.ceil(rows.max())), self.height)
        if c0 >= c1 or r0 >= r1:
            return
        k = SUPERSAMPLE
        offsets = (np.arange(k) + 0.5) / k
        sc = (np.arange(c0, c1)[:, None] + offsets[None, :]).reshape(1, 1, 1, -1)  # (1, 1, 1, Wb k)
        sr = (np.arange(r0, r1)[:, None] + offsets[None, :]).reshape(1, 1, -1, 1)  # (1, 1, Hb k, 1)
        nxt = (np.arange(n) + 1) % n
        ac, ar = cols[..., None, None], rows[..., None, None]  # edge starts, (P, N, 1, 1)
        bc, br = ac[:, nxt], ar[:, nxt]  # edge ends
        # sign of the cross product edge x (sample - start): one sign inside a convex polygon
        cross = (bc - ac) * (sr - ar) - (br - ar) * (sc - ac)  # (P, N, Hb k, Wb k)
        inside = (cross >= 0).all(axis=1) | (cross <= 0).all(axis=1)  # (P, Hb k, Wb k)
        coverage = inside.reshape(len(polygons), r1 - r0, k, c1 - c0, k).sum(
            axis=(2, 4), dtype=np.float32) / (k * k)  # (P, Hb, Wb)
        patch = img[:, r0:r1, c0:c1]  # a view: blended in place
        for cover, colour in zip(coverage, colours, strict=True):
            patch += cover[None] * (np.asarray(colour, np.float32)[:, None, None] - patch)
