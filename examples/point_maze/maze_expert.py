"""MazeExpert: a planner on the maze's map (breadth-first search over its cells) and a
pure-pursuit velocity tracker, with privileged information (the map, the goal).

- plan: the shortest route of free cells from the ball's cell to the goal's cell
  (4-connected breadth-first search on ``maze_map``, :func:`route`), as a polyline through
  the cells' centres ending at the goal;
- track: pure pursuit (Coulter 1992) along that polyline, a carrot ``lookahead`` metres
  ahead of the ball's projection on it; the desired velocity points at the carrot with
  speed ``min(max_speed, k_goal * distance to the goal along the route)``; the force is
  proportional to the velocity error, ``clip(k_v (v* - v), -1, 1)`` on each axis.

At a right-angle corner the chord to a carrot 0.35 m ahead passes 0.25 m inside the corner
cell's centre, 0.46 m from the inner wall corner: more than the ball's 0.1 m radius with
room for the tracker's lag. Tuned on the env's expert-tuning seeds 10000..10199 only
(README).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np

NEIGHBOURS = ((-1, 0), (1, 0), (0, -1), (0, 1))


def cell_centre(maze_map: Sequence[Sequence[int]], cell: Sequence[int]) -> np.ndarray:
    """The centre (x, y) in metres of cell (row, column): gymnasium-robotics' layout, 1 m
    cells, the map centred on the origin, row 0 at the top (largest y). float64 (2,)."""
    rows, cols = len(maze_map), len(maze_map[0])
    return np.array([cell[1] + 0.5 - cols / 2.0, rows / 2.0 - cell[0] - 0.5])


def cell_of(maze_map: Sequence[Sequence[int]], xy: Sequence[float]) -> tuple[int, int]:
    """The cell (row, column) holding the point ``xy`` (m), clipped to the map."""
    rows, cols = len(maze_map), len(maze_map[0])
    r = int(np.floor(rows / 2.0 - xy[1]))
    c = int(np.floor(xy[0] + cols / 2.0))
    return min(max(r, 0), rows - 1), min(max(c, 0), cols - 1)


def route(maze_map: Sequence[Sequence[int]], start: tuple[int, int], goal: tuple[int, int]
          ) -> list[tuple[int, int]]:
    """The shortest 4-connected route of free cells (``maze_map`` value 0) from ``start`` to
    ``goal``, both included: a list of (row, column).

    Ties between routes of the same length go to the neighbour order ``NEIGHBOURS`` (up,
    down, left, right), so the route is a function of the map and the two cells.

    Raises:
        ValueError: a cell outside the map or in a wall, or no route between them.
    """
    rows, cols = len(maze_map), len(maze_map[0])
    for name, (r, c) in (("start", start), ("goal", goal)):
        if not (0 <= r < rows and 0 <= c < cols) or maze_map[r][c] == 1:
            raise ValueError(f"{name} cell {(r, c)} is outside the {rows}x{cols} map or in a wall.")
    # search from the goal, so each cell's parent is its next step towards the goal
    parent: dict[tuple[int, int], tuple[int, int] | None] = {goal: None}
    queue = deque([goal])
    while queue:
        cell = queue.popleft()
        if cell == start:
            break
        for dr, dc in NEIGHBOURS:
            nxt = (cell[0] + dr, cell[1] + dc)
            if (0 <= nxt[0] < rows and 0 <= nxt[1] < cols and maze_map[nxt[0]][nxt[1]] != 1
                    and nxt not in parent):
                parent[nxt] = cell
                queue.append(nxt)
    if start not in parent:
        raise ValueError(f"no route from cell {start} to cell {goal} in the map.")
    out, cell = [start], start
    while (step := parent[cell]) is not None:
        out.append(step)
        cell = step
    return out


def _pursuit_point(polyline: np.ndarray, point: np.ndarray, lookahead: float) -> tuple[np.ndarray, float]:
    """The carrot ``lookahead`` metres past ``point``'s projection on ``polyline`` (K, 2),
    and the distance along the polyline from the projection to its end."""
    seg = polyline[1:] - polyline[:-1]
    length = np.linalg.norm(seg, axis=1)
    if len(seg) == 0:
        return polyline[-1].copy(), 0.0
    safe = np.maximum(length, 1e-9)
    t = np.clip(np.einsum("kd,kd->k", point - polyline[:-1], seg) / safe**2, 0.0, 1.0)
    proj = polyline[:-1] + t[:, None] * seg
    k = int(np.argmin(np.linalg.norm(proj - point, axis=1)))
    # distance along the polyline: from the projection to segment k's end, then the rest
    remaining = (1.0 - t[k]) * length[k] + float(length[k + 1:].sum())
    ahead = t[k] * length[k] + lookahead
    while k < len(seg) - 1 and ahead > length[k]:
        ahead -= length[k]
        k += 1
    carrot = polyline[k] + min(ahead / safe[k], 1.0) * seg[k]
    return carrot, float(remaining)


class MazeExpert:
    """Flies the ball to the goal along the map's shortest route (privileged: ``info``'s
    ``maze_map``, ``ball_cell``, ``goal_cell``, ``goal``, ``position``, ``velocity``).

    Keyword Args:
        max_speed: cruise speed (m/s).
        lookahead: pure-pursuit carrot distance (m).
        k_v: force per velocity error (action units per m/s).
        k_goal: the speed limit per metre of route left (1/s): the ball slows into the goal.

    Raises:
        ValueError: a gain that is not a positive finite number (the message names it).

    Examples:
        >>> expert = MazeExpert()
        >>> expert.reset(0)
        >>> action = expert.act(observation, info)  # float32 (2,): (force_x, force_y) in [-1, 1]
    """

    def __init__(self, *, max_speed: float = 2.0, lookahead: float = 0.35, k_v: float = 0.5,
                 k_goal: float = 2.0) -> None:
        params = {"max_speed": max_speed, "lookahead": lookahead, "k_v": k_v, "k_goal": k_goal}
        for name, value in params.items():
            if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value) or value <= 0:
                raise ValueError(f"MazeExpert {name} must be a positive finite number. Got {value!r}.")
        self.max_speed, self.lookahead, self.k_v, self.k_goal = (float(max_speed), float(lookahead),
                                                                 float(k_v), float(k_goal))
        self._key: tuple | None = None
        self._polyline = np.zeros((1, 2))

    def reset(self, seed: int | None = None) -> None:
        """Forget the route (deterministic: the seed is not used)."""
        self._key = None

    def plan(self, info: dict[str, Any]) -> np.ndarray:
        """The route's polyline (K, 2) in metres: where the ball was when it was planned, the
        centres of the route's cells but the goal's, then the goal. Replanned when the ball's or the goal's cell changes."""
        key = (tuple(info["ball_cell"]), tuple(info["goal_cell"]))
        if key != self._key:
            cells = route(info["maze_map"], key[0], key[1])
            # the ball's own cell's centre first: a chord from a cell's edge to the next
            # cell's centre would cut the corner of a turning cell
            centres = np.array([cell_centre(info["maze_map"], c) for c in cells[:-1]]).reshape(-1, 2)
            self._polyline = np.vstack([np.asarray(info["position"], float)[None], centres,
                                        np.asarray(info["goal"], float)[None]])
            self._key = key
        return self._polyline

    def act(self, observation: Any, info: dict[str, Any]) -> np.ndarray:
        position = np.asarray(info["position"], dtype=float)
        velocity = np.asarray(info["velocity"], dtype=float)
        carrot, remaining = _pursuit_point(self.plan(info), position, self.lookahead)
        direction = carrot - position
        norm = float(np.linalg.norm(direction))
        speed = min(self.max_speed, self.k_goal * remaining)
        desired = direction / norm * speed if norm > 1e-9 else np.zeros(2)
        return np.clip(self.k_v * (desired - velocity), -1.0, 1.0).astype(np.float32)
