"""The numpy height grid of a terrain and the scandot pattern read from it (no ray casts at run time).

The grid stores the terrain surface at the centre of every 5 cm cell of the world (see ``tile.py`` for why
that matches MuJoCo's geometry). ``sample`` looks heights up by nearest cell (exact for box terrains, whose
edges lie on cell boundaries) or bilinearly between cell centres (the heightfield nodes).

Scandots: the Extreme Parkour measurement grid, 12 x 11 = 132 points in the robot's yaw frame, x (forward)
in ``-0.45 .. 1.20`` m and y (left) in ``-0.75 .. 0.75`` m, both every 0.15 m (legged_gym's own default is
17 x 11 = 187 points around the robot; the forward-looking parkour grid is what the paper's scandots show).
"""

from __future__ import annotations

import numpy as np

from .tile import RESOLUTION

SCAN_X: np.ndarray = np.round(np.arange(12) * 0.15 - 0.45, 6)
SCAN_Y: np.ndarray = np.round(np.arange(11) * 0.15 - 0.75, 6)
#: [132, 2] scandot offsets (x forward, y left) in the robot's yaw frame, x-major order.
SCAN_POINTS: np.ndarray = np.stack(np.meshgrid(SCAN_X, SCAN_Y, indexing="ij"), axis=-1).reshape(-1, 2)
NUM_SCANDOTS: int = SCAN_POINTS.shape[0]


class HeightGrid:
    """Terrain heights on a grid of cells; cell ``(i, j)`` spans ``origin + [i, i+1) x [j, j+1) * res``."""

    def __init__(
        self,
        heights: np.ndarray,
        origin: tuple[float, float] = (0.0, 0.0),
        resolution: float = RESOLUTION,
        pit_rim: np.ndarray | None = None,
    ) -> None:
        """Wrap a [nx, ny] array of cell-centre heights; ``pit_rim`` (NaN = no pit) has the same shape."""
        self.heights = np.ascontiguousarray(heights, dtype=np.float32)
        self.origin = np.asarray(origin, dtype=np.float64)
        self.resolution = float(resolution)
        if pit_rim is None:
            pit_rim = np.full(self.heights.shape, np.nan, dtype=np.float32)
        if pit_rim.shape != self.heights.shape:
            raise ValueError(f"pit_rim shape {pit_rim.shape} differs from heights {self.heights.shape}")
        self.pit_rim = np.ascontiguousarray(pit_rim, dtype=np.float32)

    @property
    def shape(self) -> tuple[int, int]:
        """Number of cells along x and y."""
        return self.heights.shape

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """World bounds ``(x_min, x_max, y_min, y_max)`` of the grid."""
        nx, ny = self.shape
        x0, y0 = self.origin
        return x0, x0 + nx * self.resolution, y0, y0 + ny * self.resolution

    def cell_index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cell indices (clamped to the grid) containing the points ``xy`` [..., 2]."""
        u = (np.asarray(xy, dtype=np.float64) - self.origin) / self.resolution
        i = np.clip(np.floor(u[..., 0]).astype(np.int64), 0, self.shape[0] - 1)
        j = np.clip(np.floor(u[..., 1]).astype(np.int64), 0, self.shape[1] - 1)
        return i, j

    def cell_center(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """World (x, y) of cell centres, shape [..., 2]."""
        return self.origin + (np.stack([np.asarray(i), np.asarray(j)], axis=-1) + 0.5) * self.resolution

    def sample(self, xy: np.ndarray, method: str = "nearest") -> np.ndarray:
        """Terrain height at points ``xy`` [..., 2] (float32 [...]); outside the grid the edge value."""
        if method == "nearest":
            i, j = self.cell_index(xy)
            return self.heights[i, j]
        if method != "bilinear":
            raise ValueError(f"method must be 'nearest' or 'bilinear', got {method!r}")
        u = (np.asarray(xy, dtype=np.float64) - self.origin) / self.resolution - 0.5
        nx, ny = self.shape
        fx = np.floor(u[..., 0])
        fy = np.floor(u[..., 1])
        wx = (u[..., 0] - fx).astype(np.float32)
        wy = (u[..., 1] - fy).astype(np.float32)
        i0 = np.clip(fx.astype(np.int64), 0, nx - 1)
        j0 = np.clip(fy.astype(np.int64), 0, ny - 1)
        i1 = np.minimum(i0 + 1, nx - 1)
        j1 = np.minimum(j0 + 1, ny - 1)
        h = self.heights
        top = h[i0, j0] * (1 - wy) + h[i0, j1] * wy
        bottom = h[i1, j0] * (1 - wy) + h[i1, j1] * wy
        return top * (1 - wx) + bottom * wx

    def pit_rim_at(self, xy: np.ndarray) -> np.ndarray:
        """Rim height of the gap under each point (NaN where the point is not over a gap)."""
        i, j = self.cell_index(xy)
        return self.pit_rim[i, j]


def scandot_points(base_xy: np.ndarray, yaw: np.ndarray, points: np.ndarray = SCAN_POINTS) -> np.ndarray:
    """World (x, y) of the scandots of E robots: [E, P, 2] from base positions [E, 2] and yaws [E]."""
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    px, py = points[None, :, 0], points[None, :, 1]
    wx = base_xy[:, None, 0] + c * px - s * py
    wy = base_xy[:, None, 1] + s * px + c * py
    return np.stack([wx, wy], axis=-1)
