"""Heads-up display of a shared-autonomy flight, drawn with pygame.

Left: the observation (depth in grey, waypoints yellow, obstacles red) with the guardian's
saliency as a translucent overlay, the guardian's attention center (red ring) and the
pilot's (cyan cross); a banner says who flies. Below: the pilot's and the applied stick,
as bars. Right (optional): the env's chase view.
"""

from __future__ import annotations

import numpy as np

from guardian_policy.experiment.video import observation_rgb


class HUD:
    """Draws one frame per step onto a pygame surface.

    Args:
        obs_shape: (H, W) of the observation.
        scale: display pixels per observation pixel.
        chase_size: (W, H) of the chase view, or None.
    """

    BAR_H = 90

    def __init__(self, obs_shape: tuple[int, int], scale: int = 16,
                 chase_size: tuple[int, int] | None = None) -> None:
        # a window and input devices load only when someone flies by hand
        import pygame

        self.pg = pygame
        self.obs_rect = (0, 0, obs_shape[1] * scale, obs_shape[0] * scale)
        width = self.obs_rect[2] + (chase_size[0] if chase_size else 0)
        height = max(self.obs_rect[3] + self.BAR_H, chase_size[1] if chase_size else 0)
        self.size = (width, height)
        self.chase_size = chase_size
        self.font = pygame.font.Font(None, 22)

    def draw(self, surface, image: np.ndarray, sa: dict, text: str, chase: np.ndarray | None = None) -> None:
        """Draw the observation ``image`` (3, H, W), the ``shared_autonomy`` info and ``text``."""
        pg = self.pg
        surface.fill((20, 20, 24))
        x0, y0, w, h = self.obs_rect
        frame = observation_rgb(image, sa.get("saliency"))
        surf = pg.surfarray.make_surface(np.ascontiguousarray(frame.transpose(1, 0, 2)))
        surface.blit(pg.transform.scale(surf, (w, h)), (x0, y0))
        gc, pc = sa.get("guardian_center"), sa.get("pilot_center")
        if gc is not None and np.all(np.isfinite(gc)):
            pg.draw.circle(surface, (255, 60, 60), (int(gc[0] * w), int(gc[1] * h)), 12, 3)
        if pc is not None and np.all(np.isfinite(pc)):
            px, py = int(pc[0] * w), int(pc[1] * h)
            pg.draw.line(surface, (60, 230, 255), (px - 10, py), (px + 10, py), 3)
            pg.draw.line(surface, (60, 230, 255), (px, py - 10), (px, py + 10), 3)
        guardian = sa.get("intervention", 0.0) > 0.5
        label = "GUARDIAN" if guardian else "PILOT"
        color = (255, 150, 30) if guardian else (60, 200, 90)
        pg.draw.rect(surface, color, (x0 + 6, y0 + 6, 120, 26))
        surface.blit(self.font.render(label, True, (0, 0, 0)), (x0 + 14, y0 + 10))
        self._bars(surface, y0 + h + 8, sa)
        surface.blit(self.font.render(text, True, (230, 230, 230)), (x0 + 6, y0 + h + self.BAR_H - 22))
        if chase is not None and self.chase_size:
            c = pg.surfarray.make_surface(np.ascontiguousarray(chase.transpose(1, 0, 2)))
            surface.blit(pg.transform.scale(c, self.chase_size), (w, 0))

    def _bars(self, surface, top: int, sa: dict) -> None:
        pg = self.pg
        w = self.obs_rect[2]
        for row, name in enumerate(("roll", "pitch")):
            y = top + row * 28
            surface.blit(self.font.render(name, True, (200, 200, 200)), (6, y))
            cx, half = w // 2 + 30, w // 2 - 50
            pg.draw.line(surface, (90, 90, 90), (cx - half, y + 8), (cx + half, y + 8), 1)
            for key, color, dy in (("pilot_action", (60, 230, 255), 0), ("applied_action", (255, 255, 255), 8)):
                value = sa.get(key)
                if value is None or not np.isfinite(value[row]):
                    continue
                end = cx + int(float(np.clip(value[row], -1, 1)) * half)
                pg.draw.rect(surface, color, (min(cx, end), y + dy, abs(end - cx) + 1, 6))
