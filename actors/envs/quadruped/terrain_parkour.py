"""Parkour terrains (paper Appendix B, Fig. S1 f-i): gap crossing, box climbing, hurdles and tilted ramps.

Layout follows Extreme Parkour (Cheng et al., 2024): an 18 m x 4 m tile (``terrain_length = 18``,
``terrain_width = 4``), a 2.5 m start platform at height 0 on which the robot spawns 1 m from the start
facing +x, six obstacles (``num_goals = 8`` minus the first and last goal) with one waypoint each, and a
finish line after the last obstacle. Only the numeric parameters are taken from Extreme Parkour (its code is
CC BY-NC 4.0); the code below is our own. With ``f`` the difficulty fraction (``tile.level_fraction``):

- gap: gap length ``0.1 + 0.7 f`` m along x, ``U(0.8, 1.5)`` m of ground between gaps, gap depth
  ``U(0.2, 1.0)`` m, walkable path half-width ``U(0.6, 1.2)`` m (outside it is pit), lateral path offset
  per segment ``U(-0.4, 0.4)`` m (its ``y_range``).
- climb (Extreme Parkour's "parkour_step"): box step height ``0.1 + 0.35 f`` m, step length
  ``U(0.3, 1.5) + step height`` m; heights rise for three steps, hold, then fall (1, 2, 3, 3, 2, 1 steps);
  path half-width ``U(0.5, 1.0)`` m (outside it is ground).
- hurdle: hurdle thickness ``0.1 + 0.3 f`` m, height ``U(0.1 + 0.1 f, 0.15 + 0.25 f)`` m per hurdle,
  spacing ``U(1.2, 2.2)`` m, hurdle half-width ``U(0.4, 0.8)`` m around the path.
- tilted ramp (Extreme Parkour's "parkour" terrain): stones 1.0 m wide, ``U(0.9 - 0.3 f, 1 - 0.2 f)`` m long
  rounded to 0.2 m, tilted across the direction of travel so their outer edge is ``0.25 f`` m above and
  their inner edge ``0.25 f`` m below the platform level (roll ``atan(0.5 f)``), alternating left and right
  of the centre line by ``U(0.2, 0.3 + 0.1 f)`` m, with ``U(-0.1, 0.1 + 0.3 f)`` m between stones; the last
  stone is 1.6 m long with edge height ``0.25 f + 0.1 - 0.1 f``; everything but stones and platforms is a
  pit ``U(0.2, 1.0)`` m deep. Stones are rotated boxes.
"""

from __future__ import annotations

import numpy as np

from .tile import RESOLUTION, Tile, TiltedBox, blank_tile, cells, level_fraction, paint

PARKOUR_LENGTH: float = 18.0
PARKOUR_WIDTH: float = 4.0
START_PLATFORM: float = 2.5
SPAWN_X: float = 1.0
NUM_OBSTACLES: int = 6
Y_RANGE: tuple[float, float] = (-0.4, 0.4)
PIT_DEPTH: tuple[float, float] = (0.2, 1.0)


def gap_length(level: float) -> float:
    """Extreme Parkour gap size for a difficulty level: ``0.1 + 0.7 f`` metres."""
    return 0.1 + 0.7 * level_fraction(level)


def climb_step_height(level: float) -> float:
    """Extreme Parkour box-climb step height: ``0.1 + 0.35 f`` metres."""
    return 0.1 + 0.35 * level_fraction(level)


def hurdle_height_range(level: float) -> tuple[float, float]:
    """Extreme Parkour hurdle height range: ``[0.1 + 0.1 f, 0.15 + 0.25 f]`` metres."""
    f = level_fraction(level)
    return 0.1 + 0.1 * f, 0.15 + 0.25 * f


def ramp_incline(level: float) -> float:
    """Extreme Parkour tilted-stone edge height: ``0.25 f`` metres above/below the stone's centre line."""
    return 0.25 * level_fraction(level)


def _snap(x: float) -> float:
    """Round a coordinate to the nearest cell boundary."""
    return cells(x) * RESOLUTION


def _parkour_tile(name: str, level: float) -> Tile:
    """A flat parkour tile with the start platform and the spawn point, facing +x."""
    tile = blank_tile(name, level, PARKOUR_LENGTH, PARKOUR_WIDTH)
    tile.spawn = np.array([SPAWN_X, PARKOUR_WIDTH / 2])
    tile.random_yaw = False
    return tile


def _finish(tile: Tile, goals: list[tuple[float, float]], end_x: float) -> Tile:
    """Store the waypoints and the finish line (kept 0.5 m inside the tile)."""
    end_x = min(end_x, tile.length - 0.5)
    goals.append((end_x, tile.width / 2))
    tile.goals = np.array(goals)
    tile.course_end = end_x
    return tile


def gap_tile(level: float, rng: np.random.Generator) -> Tile:
    """Gap crossing: six gaps across a path that is bounded by pits on both sides."""
    tile = _parkour_tile("gap", level)
    gap = _snap(gap_length(level))
    depth = rng.uniform(*PIT_DEPTH)
    half_valid = _snap(rng.uniform(0.6, 1.2))
    mid = tile.width / 2
    xs, ys = tile.cell_centers()
    pit = np.zeros(tile.shape, dtype=bool)
    x = START_PLATFORM
    goals = [(START_PLATFORM - RESOLUTION, mid)]
    for _ in range(NUM_OBSTACLES):
        segment = _snap(rng.uniform(0.8, 1.5)) + gap
        offset = _snap(rng.uniform(*Y_RANGE))
        seg_x = (xs >= x) & (xs < x + segment)
        off_path = np.abs(ys - (mid + offset)) >= half_valid
        pit |= np.outer(seg_x, off_path)
        gap_x = (xs >= x + segment - gap) & (xs < x + segment)
        pit |= np.outer(gap_x, np.ones_like(ys, dtype=bool))
        goals.append((x + (segment - gap) / 2, mid + offset))
        x += segment
    tile.carve_pit(pit, depth)
    tile.params = {"f": level_fraction(level), "gap_length": gap, "depth": depth, "half_valid": half_valid}
    return _finish(tile, goals, x + _snap(rng.uniform(0.8, 1.5)))


def climb_tile(level: float, rng: np.random.Generator) -> Tile:
    """Box climbing: a staircase of boxes up and back down along the path."""
    tile = _parkour_tile("climb", level)
    step = round(climb_step_height(level), 3)
    half_valid = _snap(rng.uniform(0.5, 1.0))
    mid = tile.width / 2
    x = START_PLATFORM
    goals = [(START_PLATFORM - 1.0, mid)]
    stair = 0.0
    for k in range(NUM_OBSTACLES):
        length = _snap(rng.uniform(0.3 + step, 1.5 + step))
        offset = _snap(rng.uniform(*Y_RANGE))
        if k < NUM_OBSTACLES // 2:
            stair += step
        elif k > NUM_OBSTACLES // 2:
            stair -= step
        paint(tile, x, x + length, mid + offset - half_valid, mid + offset + half_valid, stair)
        goals.append((x + length / 2, mid + offset))
        x += length
    tile.params = {"f": level_fraction(level), "step_height": step, "max_height": 3 * step,
                   "half_valid": half_valid}
    return _finish(tile, goals, x + _snap(rng.uniform(0.3 + step, 1.5 + step)))


def hurdle_tile(level: float, rng: np.random.Generator) -> Tile:
    """Hurdles: six bars across the path with ground between them."""
    tile = _parkour_tile("hurdle", level)
    f = level_fraction(level)
    thickness = max(_snap(0.1 + 0.3 * f), 2 * RESOLUTION)
    lo, hi = hurdle_height_range(level)
    half_valid = _snap(rng.uniform(0.4, 0.8))
    mid = tile.width / 2
    x = START_PLATFORM
    goals = [(START_PLATFORM - RESOLUTION, mid)]
    heights = []
    for _ in range(NUM_OBSTACLES):
        spacing = _snap(rng.uniform(1.2, 2.2))
        offset = _snap(rng.uniform(*Y_RANGE))
        height = lo + (hi - lo) * rng.random()
        x += spacing
        y0, y1 = mid + offset - half_valid, mid + offset + half_valid
        paint(tile, x - thickness / 2, x + thickness / 2, y0, y1, height)
        heights.append(height)
        goals.append((x - spacing / 2, mid + offset))
    tile.params = {"f": f, "hurdle_min": lo, "hurdle_max": hi, "thickness": thickness,
                   "mean_height": float(np.mean(heights)), "half_valid": half_valid}
    return _finish(tile, goals, x + _snap(rng.uniform(1.2, 2.2)))


def tilted_ramp_tile(level: float, rng: np.random.Generator) -> Tile:
    """Tilted ramps: stones tilted across the direction of travel, alternating sides, over a pit."""
    tile = _parkour_tile("tilted_ramp", level)
    f = level_fraction(level)
    depth = rng.uniform(*PIT_DEPTH)
    incline = ramp_incline(level)
    last_incline = incline + 0.1 - 0.1 * f
    stone_len = max(2 * round(rng.uniform(0.9 - 0.3 * f, 1.0 - 0.2 * f) / 2, 1), 0.2)
    mid = tile.width / 2
    xs, ys = tile.cell_centers()
    floor = np.zeros(tile.shape, dtype=bool)
    side = 1.0 if rng.random() < 0.5 else -1.0
    x = START_PLATFORM
    goals = [(START_PLATFORM - stone_len / 2, mid)]
    stones: list[TiltedBox] = []
    for k in range(NUM_OBSTACLES):
        last = k == NUM_OBSTACLES - 1
        length = 1.6 if last else stone_len
        edge = last_incline if last else incline
        x += _snap(rng.uniform(-0.1, 0.1 + 0.3 * f)) if k else _snap(rng.uniform(0.0, 0.1 + 0.3 * f))
        y = mid + side * _snap(rng.uniform(0.2, 0.3 + 0.1 * f))
        stones.append(TiltedBox((x + length / 2, y, 0.0), length, 1.0, side * np.arctan2(2 * edge, 1.0),
                                depth + edge + 0.5))
        goals.append((x + length / 2, y))
        x += length
        side = -side
    final_start = x + RESOLUTION
    floor |= np.outer(xs >= START_PLATFORM, np.ones_like(ys, dtype=bool))
    floor &= ~np.outer(xs >= final_start, np.ones_like(ys, dtype=bool))
    tile.carve_pit(floor, depth)
    for stone in stones:
        in_x = np.abs(xs - stone.top_center[0]) < stone.length / 2
        top = stone.top_height(ys)
        on_stone = np.outer(in_x, np.ones_like(ys, dtype=bool)) & (top[None, :] > tile.height)
        tile.height[on_stone] = np.broadcast_to(top[None, :], tile.shape)[on_stone]
        tile.pit_rim[on_stone] = np.nan
    tile.tilted = stones
    tile.params = {"f": f, "incline": incline, "roll": float(np.arctan2(2 * incline, 1.0)),
                   "stone_length": stone_len, "depth": depth}
    return _finish(tile, goals, x + 2 * _snap(rng.uniform(0.0, 0.1 + 0.3 * f)) + 1.0)
