"""Walking terrains (paper Appendix B, Fig. S1 a-e and j): flat ground, hills (pyramid slopes) and stairs.

The robot starts in the middle of an 8 m x 8 m tile (legged_gym's ``terrain_length = terrain_width = 8``)
on a 3 m platform and follows random velocity commands; reaching the tile's edge counts as crossing it.
Parameters per difficulty fraction ``f`` (see ``tile.level_fraction``), from legged_gym's ``terrain.py``
(Rudin et al., 2021), reimplemented here:

- slope: gradient ``0.4 f`` (rise over run; 21.8 degrees at f = 1) of a pyramid whose top (hill, the robot
  walks down: "descending") or bottom (pit, the robot walks up: "climbing") is the centre plateau; the
  sign is drawn per tile (``direction="random"``) or fixed. The plateau height is legged_gym's
  (``pyramid_sloped_terrain`` clipped at its 3 m platform corner). Default faces are planar (convex wedges);
  ``shape="legged_gym"`` gives its curved ``s L/2 tx ty`` surface on a MuJoCo heightfield (slower, see
  ``slope_tile``).
- stairs: pyramid stairs, step width 0.30 m (legged_gym asks 0.31 m and truncates to its grid, which gives
  0.30 m), step height ``0.05 + 0.18 f`` (0.05-0.23 m), up or down per tile, 3 m platform. Built from boxes.
- flat: height 0 everywhere (boxes).
- ``gaps=True`` (Fig. S1 j, "identical gaps were also added on flat and hill terrains"): square rings
  around the platform whose width is the parkour gap width ``0.1 + 0.7 f`` (Extreme Parkour's gap terrain),
  spaced ``U(0.8, 1.5) m`` apart (its ``x_range``), first ring ``U(0.1, 0.5) m`` outside the platform,
  depth ``U(0.2, 1.0) m`` below the ring's lowest rim (its ``gap_depth``); on hills they are cut into the
  heightfield, elsewhere they are missing boxes.
"""

from __future__ import annotations

import numpy as np

from .tile import RESOLUTION, Tile, blank_tile, cells, level_fraction

WALK_TILE_SIZE: float = 8.0
PLATFORM_SIZE: float = 3.0
STEP_WIDTH: float = 0.30
GAP_SPACING: tuple[float, float] = (0.8, 1.5)
GAP_DEPTH: tuple[float, float] = (0.2, 1.0)


def slope_gradient(level: float) -> float:
    """legged_gym's slope for a difficulty level: ``0.4 f`` (rise over run)."""
    return 0.4 * level_fraction(level)


def step_height(level: float) -> float:
    """legged_gym's stair step height for a difficulty level: ``0.05 + 0.18 f`` metres."""
    return 0.05 + 0.18 * level_fraction(level)


def walking_gap_width(level: float) -> float:
    """Width of the gaps added to walking tiles: Extreme Parkour's gap size ``0.1 + 0.7 f`` metres."""
    return 0.1 + 0.7 * level_fraction(level)


def _sign(direction: str, rng: np.random.Generator) -> float:
    """+1 for a hill / stairs up to the centre (robot descends), -1 for a pit (robot climbs)."""
    if direction == "random":
        return 1.0 if rng.random() < 0.5 else -1.0
    if direction in ("down", "descend"):
        return 1.0
    if direction in ("up", "climb"):
        return -1.0
    raise ValueError(f"direction must be 'random', 'up' or 'down', got {direction!r}")


def flat_tile(level: float, rng: np.random.Generator, size: float = WALK_TILE_SIZE) -> Tile:
    """Flat ground (the difficulty only matters when gaps are added)."""
    tile = blank_tile("flat", level, size, size)
    tile.params = {"f": level_fraction(level)}
    return tile


def slope_tile(
    level: float, rng: np.random.Generator, size: float = WALK_TILE_SIZE, direction: str = "random",
    shape: str = "planar",
) -> Tile:
    """Pyramid hill or pit with legged_gym's slope and plateau height.

    ``shape="planar"`` (default): faces are planes, ``h = sign * s * (L/2 - max(cheb, r_flat))`` with ``cheb``
    the Chebyshev distance from the centre; along the two centre lines this is exactly legged_gym's profile
    (``s L/2 tx`` clipped at its plateau ``s L/2 ((L/2 - 1.5) / (L/2))^2``), and the contour lines are
    squares. Simulated as convex wedges (one contact per foot). ``shape="legged_gym"``: legged_gym's curved
    ``s L/2 tx ty`` surface on a MuJoCo heightfield (exact shape, but the heightfield generates 5-15
    contacts per foot and steps 2-3x slower).
    """
    if shape not in ("planar", "legged_gym"):
        raise ValueError(f"shape must be 'planar' or 'legged_gym', got {shape!r}")
    sign = _sign(direction, rng)
    slope = slope_gradient(level)
    half = size / 2
    tile = blank_tile("slope", level, size, size, heightfield=shape == "legged_gym")
    xs, ys = tile.cell_centers()
    top = slope * half
    ratio = (half - PLATFORM_SIZE / 2) / half
    plateau = top * ratio * ratio
    if shape == "legged_gym":
        tx = 1.0 - np.abs(xs - half) / half
        ty = 1.0 - np.abs(ys - half) / half
        bounds = sorted((sign * plateau, 0.0))
        tile.height[:] = np.clip(sign * top * np.outer(tx, ty), *bounds)
    else:
        flat_radius = cells(half - plateau / slope) * RESOLUTION if slope > 0 else half
        cheb = np.maximum.outer(np.abs(xs - half), np.abs(ys - half))
        tile.height[:] = sign * slope * (half - np.maximum(cheb, flat_radius))
        tile.box_height[:] = np.where(cheb < flat_radius, tile.height, np.nan)
        tile.slope_profile = (half, half, sign * slope, flat_radius, half)
        plateau = slope * (half - flat_radius)
    tile.params = {"f": level_fraction(level), "slope": slope, "sign": sign, "plateau": sign * plateau}
    return tile


def stairs_tile(
    level: float, rng: np.random.Generator, size: float = WALK_TILE_SIZE, direction: str = "random",
    step_width: float = STEP_WIDTH,
) -> Tile:
    """Pyramid stairs (up or down towards the centre platform) with legged_gym's step height."""
    tile = blank_tile("stairs", level, size, size)
    sign = _sign(direction, rng)
    rise = step_height(level)
    n = tile.shape[0]
    width = cells(step_width)
    platform = cells(PLATFORM_SIZE)
    rings = 0
    while n - 2 * width * rings > platform:
        rings += 1
    idx = np.arange(n)
    border_dist = np.minimum(idx, n - 1 - idx)
    level_of_cell = np.minimum(np.minimum.outer(border_dist, border_dist) // width, rings)
    height = sign * rise * level_of_cell
    tile.height[:] = height
    tile.box_height[:] = height
    tile.params = {"f": level_fraction(level), "step_height": rise, "step_width": width * RESOLUTION,
                   "num_steps": float(rings), "sign": sign}
    return tile


def add_ring_gaps(tile: Tile, rng: np.random.Generator) -> Tile:
    """Cut square ring gaps around the centre platform of a walking tile (Fig. S1 j); returns the tile."""
    width = walking_gap_width(tile.level)
    xs, ys = tile.cell_centers()
    cx, cy = tile.length / 2, tile.width / 2
    cheb = np.maximum.outer(np.abs(xs - cx), np.abs(ys - cy))
    limit = min(cx, cy) - 0.3  # keep an outer rim so the tile edge stays walkable
    radius = PLATFORM_SIZE / 2 + rng.uniform(0.1, 0.5)
    radius = cells(radius) * RESOLUTION
    gap_cells = cells(width)
    num_gaps = 0
    while radius + gap_cells * RESOLUTION <= limit:
        mask = (cheb >= radius) & (cheb < radius + gap_cells * RESOLUTION)
        tile.carve_pit(mask, rng.uniform(*GAP_DEPTH))
        num_gaps += 1
        radius += gap_cells * RESOLUTION + cells(rng.uniform(*GAP_SPACING)) * RESOLUTION
    tile.params.update({"gap_width": gap_cells * RESOLUTION, "num_gaps": float(num_gaps)})
    tile.name = f"{tile.name}+gaps"
    return tile
