"""A world of terrain tiles: the terrain registry, the rows x cols tile layout and the global height grid.

Layout: tile ``(r, c)`` occupies ``x in [b + r L, b + (r+1) L)``, ``y in [b + c W, b + (c+1) W)`` with
``L x W`` the tile size of its terrain (8 x 8 m walking, 18 x 4 m parkour) and ``b`` a flat border (2 m) at
height 0 around the whole world. Parkour robots walk along +x, so a column of tiles (fixed ``c``) is a row of
lanes side by side; the TLR evaluation grid puts difficulty levels along the columns. Each tile draws its
random details from its own generator ``default_rng([seed, r, c])``, so tiles are independent and the same
seed rebuilds the same world.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .heightgrid import HeightGrid
from .terrain_parkour import (PARKOUR_LENGTH, PARKOUR_WIDTH, climb_tile, gap_tile, hurdle_tile,
                              tilted_ramp_tile)
from .terrain_walking import WALK_TILE_SIZE, add_ring_gaps, flat_tile, slope_tile, stairs_tile
from .tile import RESOLUTION, Tile, blank_tile, cells

TileBuilder = Callable[..., Tile]
WALKING_TERRAINS: tuple[str, ...] = ("flat", "slope", "stairs")
PARKOUR_TERRAINS: tuple[str, ...] = ("gap", "climb", "hurdle", "tilted_ramp")
TERRAINS: tuple[str, ...] = WALKING_TERRAINS + PARKOUR_TERRAINS
_BUILDERS: dict[str, TileBuilder] = {
    "flat": flat_tile, "slope": slope_tile, "stairs": stairs_tile,
    "gap": gap_tile, "climb": climb_tile, "hurdle": hurdle_tile, "tilted_ramp": tilted_ramp_tile,
}
BORDER: float = 2.0


def is_parkour(terrain: str) -> bool:
    """Whether a terrain is a parkour (walk-forward) terrain rather than a walking one."""
    if terrain not in _BUILDERS:
        raise ValueError(f"unknown terrain {terrain!r}; known: {', '.join(TERRAINS)}")
    return terrain in PARKOUR_TERRAINS


def tile_size(terrain: str) -> tuple[float, float]:
    """(length along x, width along y) of one tile of this terrain."""
    return (PARKOUR_LENGTH, PARKOUR_WIDTH) if is_parkour(terrain) else (WALK_TILE_SIZE, WALK_TILE_SIZE)


def make_tile(
    terrain: str, level: float, rng: np.random.Generator, gaps: bool = False, **options: Any
) -> Tile:
    """Generate one tile of ``terrain`` at difficulty ``level`` in [1, 10].

    ``gaps=True`` adds the Fig. S1 j ring gaps (walking terrains only); ``options`` go to the builder
    (``direction="up" | "down" | "random"`` for slope and stairs; ``shape="planar" | "legged_gym"`` for
    slope).
    """
    if gaps and is_parkour(terrain):
        raise ValueError(f"gaps=True is for the walking terrains {WALKING_TERRAINS}, not {terrain!r}")
    tile = _BUILDERS[terrain](level, rng, **options) if options else _BUILDERS[terrain](level, rng)
    return add_ring_gaps(tile, rng) if gaps else tile


@dataclass
class TerrainMap:
    """All tiles of one world, their placement and the global height grid."""

    terrain: str
    gaps: bool
    tiles: list[list[Tile]]
    origins: np.ndarray  # [rows, cols, 2] world (x, y) of each tile's corner
    grid: HeightGrid
    box_height: np.ndarray  # global [nx, ny]; NaN where a heightfield tile lies
    tile_cells: np.ndarray  # [rows, cols, 2] global index of each tile's first cell

    @property
    def rows(self) -> int:
        """Number of tile rows (along x)."""
        return len(self.tiles)

    @property
    def cols(self) -> int:
        """Number of tile columns (along y)."""
        return len(self.tiles[0])

    @property
    def levels(self) -> np.ndarray:
        """Difficulty level of every tile, [rows, cols]."""
        return np.array([[t.level for t in row] for row in self.tiles])

    @property
    def parkour(self) -> bool:
        """Whether the tiles are parkour tiles."""
        return is_parkour(self.terrain)

    def tile(self, r: int, c: int) -> Tile:
        """The tile at row ``r``, column ``c``."""
        return self.tiles[r][c]

    def to_world(self, r: int, c: int, xy: np.ndarray) -> np.ndarray:
        """Tile coordinates of tile (r, c) to world coordinates."""
        return np.asarray(xy, dtype=np.float64) + self.origins[r, c]


def _level_array(levels: float | np.ndarray | list, rows: int | None, cols: int | None) -> np.ndarray:
    """Broadcast a scalar / per-column / per-tile level specification to [rows, cols]."""
    arr = np.asarray(levels, dtype=np.float64)
    if arr.ndim == 0:
        return np.full((rows or 1, cols or 1), float(arr))
    if arr.ndim == 1:
        return np.tile(arr[None, :], (rows or 1, 1))
    if arr.ndim == 2:
        return arr
    raise ValueError(f"levels must be a scalar, a per-column list or [rows, cols], got shape {arr.shape}")


def build_terrain_map(
    terrain: str,
    levels: float | np.ndarray | list,
    seed: int = 0,
    rows: int | None = None,
    cols: int | None = None,
    gaps: bool = False,
    tile_options: Mapping[str, Any] | None = None,
    border: float = BORDER,
    key_offset: tuple[int, int] = (0, 0),
) -> TerrainMap:
    """Generate a world of ``terrain`` tiles; ``levels`` is a scalar, a per-column list or [rows, cols].

    Tile ``(r, c)`` draws its details from ``default_rng([seed, r + key_offset[0], c + key_offset[1]])``, so
    a world of one column of a bigger map (``key_offset=(0, c)``) holds exactly that column's tiles."""
    level_grid = _level_array(levels, rows, cols)
    if np.any(level_grid < 1.0) or np.any(level_grid > 10.0):
        raise ValueError(f"difficulty levels must lie in [1, 10], got {level_grid.min()}..{level_grid.max()}")
    n_rows, n_cols = level_grid.shape
    length, width = tile_size(terrain)
    nb = cells(border)
    ntx, nty = cells(length), cells(width)
    shape = (2 * nb + n_rows * ntx, 2 * nb + n_cols * nty)
    height = np.zeros(shape)
    box_height = np.zeros(shape)
    pit_rim = np.full(shape, np.nan)
    tiles: list[list[Tile]] = []
    origins = np.zeros((n_rows, n_cols, 2))
    tile_cells = np.zeros((n_rows, n_cols, 2), dtype=np.int64)
    for r in range(n_rows):
        row = []
        for c in range(n_cols):
            rng = np.random.default_rng([seed, r + key_offset[0], c + key_offset[1]])
            tile = make_tile(terrain, level_grid[r, c], rng, gaps=gaps, **dict(tile_options or {}))
            i0, j0 = nb + r * ntx, nb + c * nty
            block = (slice(i0, i0 + ntx), slice(j0, j0 + nty))
            height[block] = tile.height
            pit_rim[block] = tile.pit_rim
            box_height[block] = np.nan if tile.is_heightfield else tile.box_height
            origins[r, c] = (i0 * RESOLUTION, j0 * RESOLUTION)
            tile_cells[r, c] = (i0, j0)
            row.append(tile)
        tiles.append(row)
    grid = HeightGrid(height, origin=(0.0, 0.0), resolution=RESOLUTION, pit_rim=pit_rim)
    return TerrainMap(terrain, gaps, tiles, origins, grid, box_height, tile_cells)


def column_world(tmap: TerrainMap, col: int) -> TerrainMap:
    """The same world with every tile outside column ``col`` made flat (height 0), for physics only.

    A robot on a tile of column ``col`` that stays in its column meets the same geometry in this world's
    scene as in ``tmap``'s, which holds about ``cols`` times as many geoms (each makes a physics step
    dearer); the TLR evaluation steps each level's robots against its column's world."""
    length, width = tile_size(tmap.terrain)
    ntx, nty = cells(length), cells(width)
    height, box = tmap.grid.heights.copy(), tmap.box_height.copy()
    pit_rim = tmap.grid.pit_rim.copy() if tmap.grid.pit_rim is not None else None
    tiles = []
    for r, row in enumerate(tmap.tiles):
        out = []
        for c, tile in enumerate(row):
            if c == col:
                out.append(tile)
                continue
            out.append(blank_tile(tile.name, tile.level, tile.length, tile.width))
            i0, j0 = tmap.tile_cells[r, c]
            block = (slice(i0, i0 + ntx), slice(j0, j0 + nty))
            height[block], box[block] = 0.0, 0.0
            if pit_rim is not None:
                pit_rim[block] = np.nan
        tiles.append(out)
    grid = HeightGrid(height, origin=tuple(tmap.grid.origin), resolution=tmap.grid.resolution, pit_rim=pit_rim)
    return TerrainMap(tmap.terrain, tmap.gaps, tiles, tmap.origins, grid, box, tmap.tile_cells)
