"""The terrain tile: one square of terrain in its own coordinates, as the generators produce it.

A tile is described on a regular grid of ``RESOLUTION`` (5 cm) cells; cell ``(i, j)`` covers
``[i r, (i+1) r) x [j r, (j+1) r)`` in tile coordinates (x along the tile's length, the parkour direction of
travel; y across it). Every obstacle edge lies on a cell boundary, so the axis-aligned boxes MuJoCo simulates
and the numpy height grid the scandots read describe exactly the same surface. Heightfield tiles (slopes) use
the cell centres as heightfield nodes; tilted ramp stones are rotated boxes whose cell-centre heights are
computed analytically from the same box.

Difficulty: a level in [1, 10] (continuous) maps to the fraction ``f = (level - 1) / 9`` in [0, 1] that the
published parameter formulas (legged_gym, Extreme Parkour) use for their ten curriculum rows.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

RESOLUTION: float = 0.05  # metres per grid cell (Extreme Parkour's horizontal_scale)
MIN_LEVEL: float = 1.0
MAX_LEVEL: float = 10.0


def level_fraction(level: float) -> float:
    """Map a difficulty level in [1, 10] to the formula fraction f in [0, 1] (clipped)."""
    return float(np.clip((float(level) - MIN_LEVEL) / (MAX_LEVEL - MIN_LEVEL), 0.0, 1.0))


def cells(metres: float) -> int:
    """Number of grid cells closest to a length in metres."""
    return int(round(metres / RESOLUTION))


@dataclass(frozen=True)
class TiltedBox:
    """A box rotated about the x axis (a tilted ramp stone), in tile coordinates.

    ``top_center`` is the centre of the top face, ``length`` its x extent, ``width`` its horizontal y extent
    and ``roll`` the tilt angle (positive: the +y edge is higher). ``depth`` is the box thickness.
    """

    top_center: tuple[float, float, float]
    length: float
    width: float
    roll: float
    depth: float

    def half_sizes(self) -> tuple[float, float, float]:
        """Half sizes of the box in its own frame."""
        return (self.length / 2, self.width / 2 / np.cos(self.roll), self.depth / 2)

    def center(self) -> np.ndarray:
        """Centre of the box: half its depth below the top face along the box's own z axis."""
        hz = self.depth / 2
        x, y, z = self.top_center
        return np.array([x, y + hz * np.sin(self.roll), z - hz * np.cos(self.roll)])

    def quat(self) -> np.ndarray:
        """Orientation as a MuJoCo quaternion (w, x, y, z)."""
        return np.array([np.cos(self.roll / 2), np.sin(self.roll / 2), 0.0, 0.0])

    def top_height(self, y: np.ndarray) -> np.ndarray:
        """Highest point of the box's cross-section above each y (``-inf`` outside it)."""
        hx, hy, hz = self.half_sizes()
        c = self.center()
        u = np.array([np.cos(self.roll), np.sin(self.roll)])  # box y axis in the (y, z) plane
        v = np.array([-np.sin(self.roll), np.cos(self.roll)])  # box z axis
        centre = c[1:]
        corners = [centre + sy * hy * u + sz * hz * v for sy, sz in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
        out = np.full(np.shape(y), -np.inf)
        for a, b in zip(corners, corners[1:] + corners[:1]):
            lo, hi = min(a[0], b[0]), max(a[0], b[0])
            if hi - lo < 1e-12:
                continue
            t = (y - a[0]) / (b[0] - a[0])
            z = a[1] + t * (b[1] - a[1])
            inside = (y >= lo) & (y <= hi)
            out = np.where(inside, np.maximum(out, z), out)
        return out


@dataclass
class Tile:
    """One generated terrain tile (tile coordinates; see the module docstring).

    ``height`` is the surface at every cell centre (what scandots read). ``box_height`` is what the
    axis-aligned boxes are built from (``None`` for heightfield tiles); it differs from ``height`` under
    tilted stones, and is NaN on the sloped faces of planar pyramids. ``pit_rim`` holds, for cells at the
    bottom of a gap or pit, the height of the surface the gap was cut into (NaN elsewhere); it is used to
    detect a fall into a gap.
    """

    name: str
    level: float
    length: float
    width: float
    height: np.ndarray
    box_height: np.ndarray | None
    pit_rim: np.ndarray
    spawn: np.ndarray  # (x, y) in tile coordinates
    random_yaw: bool  # walking tiles spawn with a random heading, parkour tiles face +x
    goals: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # parkour waypoints (x, y)
    course_end: float | None = None  # parkour: x of the finish line; walking: None (radial progress)
    tilted: list[TiltedBox] = field(default_factory=list)
    #: planar pyramid slopes: (centre x, centre y, signed slope, flat radius, half size); the cells of the
    #: sloped band are NaN in ``box_height`` and become convex wedge meshes (see ``scene.py``)
    slope_profile: tuple[float, float, float, float, float] | None = None
    params: dict[str, float] = field(default_factory=dict)

    @property
    def is_heightfield(self) -> bool:
        """Whether MuJoCo simulates this tile as a heightfield (else as boxes)."""
        return self.box_height is None

    @property
    def shape(self) -> tuple[int, int]:
        """Grid shape (cells along x, cells along y)."""
        return self.height.shape

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell-centre coordinates along x and along y."""
        nx, ny = self.shape
        return (np.arange(nx) + 0.5) * RESOLUTION, (np.arange(ny) + 0.5) * RESOLUTION

    def carve_pit(self, mask: np.ndarray, depth: float) -> None:
        """Cut a gap into the surface where ``mask`` holds: its floor lies ``depth`` below the lowest rim."""
        mask = mask & np.isnan(self.pit_rim)
        if not mask.any():
            return
        floor = float(self.height[mask].min()) - depth
        self.pit_rim[mask] = self.height[mask]
        self.height[mask] = floor
        if self.box_height is not None:
            self.box_height[mask] = floor


def blank_tile(name: str, level: float, length: float, width: float, heightfield: bool = False) -> Tile:
    """A flat tile at height 0 with its spawn point in the middle."""
    shape = (cells(length), cells(width))
    height = np.zeros(shape, dtype=np.float64)
    return Tile(
        name=name,
        level=float(level),
        length=length,
        width=width,
        height=height,
        box_height=None if heightfield else height.copy(),
        pit_rim=np.full(shape, np.nan),
        spawn=np.array([length / 2, width / 2]),
        random_yaw=True,
    )


def paint(tile: Tile, x0: float, x1: float, y0: float, y1: float, value: float) -> None:
    """Set the surface height of the cells in ``[x0, x1) x [y0, y1)`` (snapped to the grid)."""
    nx, ny = tile.shape
    i0, i1 = np.clip([cells(x0), cells(x1)], 0, nx)
    j0, j1 = np.clip([cells(y0), cells(y1)], 0, ny)
    tile.height[i0:i1, j0:j1] = value
    if tile.box_height is not None:
        tile.box_height[i0:i1, j0:j1] = value
