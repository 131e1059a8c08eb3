"""Terrain generators, the height grid and the MuJoCo geometry built from them (checked with mj_ray)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from actors.envs.quadruped.scene import build_scene, grid_boxes
from actors.envs.quadruped.terrain_map import (PARKOUR_TERRAINS, TERRAINS, WALKING_TERRAINS,
                                              build_terrain_map, make_tile)
from actors.envs.quadruped.terrain_parkour import (climb_step_height, gap_length, hurdle_height_range,
                                                  ramp_incline)
from actors.envs.quadruped.terrain_walking import slope_gradient, step_height, walking_gap_width
from actors.envs.quadruped.tile import RESOLUTION, level_fraction

_TERRAIN_GROUPS = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)


def _ray_heights(model: mujoco.MjModel, xy: np.ndarray, top: float = 10.0) -> np.ndarray:
    """Terrain surface under each (x, y) by casting a ray straight down onto the terrain geoms."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    geom = np.zeros(1, dtype=np.int32)
    out = np.empty(len(xy))
    for k, (x, y) in enumerate(xy):
        dist = mujoco.mj_ray(model, data, np.array([x, y, top]), np.array([0.0, 0.0, -1.0]), _TERRAIN_GROUPS,
                             1, -1, geom)
        out[k] = top - dist if dist >= 0 else np.nan
    return out


def _sample_points(tmap, n: int, seed: int) -> np.ndarray:
    """Uniform points over the tiles (not the border)."""
    rng = np.random.default_rng(seed)
    lo = tmap.origins[0, 0]
    hi = tmap.origins[-1, -1] + np.array([tmap.tile(0, 0).length, tmap.tile(0, 0).width])
    return rng.uniform(lo, hi, size=(n, 2))


@pytest.mark.parametrize("terrain", TERRAINS)
@pytest.mark.parametrize("level", [1.0, 5.0, 10.0])
def test_grid_matches_mujoco_geometry(terrain: str, level: float) -> None:
    tmap = build_terrain_map(terrain, level, seed=11, rows=1, cols=2)
    scene = build_scene(tmap)
    grid = tmap.grid
    assert np.isfinite(grid.heights).all()
    # (1) cell centres, nudged off the wedge diagonals and hfield nodes: exact for every terrain
    pts = _sample_points(tmap, 150, seed=1)
    centres = grid.cell_center(*grid.cell_index(pts)) + np.array([1.3e-4, 0.7e-4])
    ray = _ray_heights(scene.model, centres)
    np.testing.assert_allclose(ray, grid.sample(centres, "nearest"), atol=2e-3)
    # (2) arbitrary points: exact on axis-aligned boxes; on slopes and tilted stones within the slope times
    # half a cell (nearest) except close to stone side faces
    pts = _sample_points(tmap, 150, seed=2)
    ray = _ray_heights(scene.model, pts)
    err = np.abs(ray - grid.sample(pts, "nearest"))
    if terrain in ("slope", "tilted_ramp"):
        assert np.quantile(err, 0.95) <= 0.5 * RESOLUTION * 0.5 + 1e-3
        bil = np.abs(ray - grid.sample(pts, "bilinear"))
        assert np.median(bil) <= np.median(err) + 1e-6
    else:
        np.testing.assert_allclose(ray, grid.sample(pts, "nearest"), atol=1e-4)


@pytest.mark.parametrize("terrain", WALKING_TERRAINS)
def test_walking_gaps_cut_into_terrain(terrain: str) -> None:
    tmap = build_terrain_map(terrain, 10.0, seed=5, rows=1, cols=1, gaps=True)
    tile = tmap.tile(0, 0)
    assert tile.params["num_gaps"] >= 1 and tile.params["gap_width"] == pytest.approx(0.8)
    pit = np.isfinite(tile.pit_rim)
    assert pit.any() and np.all(tile.height[pit] < tile.pit_rim[pit] - 0.19)
    centre = tile.shape[0] // 2
    assert not pit[centre - 25:centre + 25, centre - 25:centre + 25].any()  # spawn platform intact
    scene = build_scene(tmap)
    i, j = np.nonzero(pit)
    pick = np.random.default_rng(0).choice(len(i), 50, replace=False)
    xy = tmap.grid.cell_center(i[pick] + tmap.tile_cells[0, 0, 0], j[pick] + tmap.tile_cells[0, 0, 1])
    xy = xy + np.array([1.3e-4, 0.7e-4])
    np.testing.assert_allclose(_ray_heights(scene.model, xy), tmap.grid.sample(xy), atol=2e-3)


def test_grid_boxes_tile_the_grid_exactly() -> None:
    rng = np.random.default_rng(0)
    heights = rng.choice([0.0, 0.1, -0.4, np.nan], size=(37, 23))
    rebuilt = np.full(heights.shape, np.inf)
    for i0, i1, j0, j1, h in grid_boxes(heights):
        assert np.all(np.isinf(rebuilt[i0:i1, j0:j1])), "boxes overlap"
        rebuilt[i0:i1, j0:j1] = h
    np.testing.assert_array_equal(np.isinf(rebuilt), np.isnan(heights))
    mask = ~np.isnan(heights)
    np.testing.assert_array_equal(rebuilt[mask], heights[mask])


def test_difficulty_formulas_grow_with_level() -> None:
    levels = np.arange(1, 11)
    for fn in (slope_gradient, step_height, walking_gap_width, gap_length, climb_step_height, ramp_incline):
        values = np.array([fn(lv) for lv in levels])
        assert np.all(np.diff(values) > 0), fn.__name__
    lo_hi = np.array([hurdle_height_range(lv) for lv in levels])
    assert np.all(np.diff(lo_hi, axis=0) > 0)
    assert step_height(1) == pytest.approx(0.05) and step_height(10) == pytest.approx(0.23)
    assert gap_length(10) == pytest.approx(0.8) and climb_step_height(10) == pytest.approx(0.45)
    assert level_fraction(1.0) == 0.0 and level_fraction(10.0) == 1.0 and level_fraction(5.5) == 0.5


def _realised(terrain: str, level: float) -> float:
    """A measured size of the generated obstacles (same seed at every level)."""
    options = {"direction": "up"} if terrain in ("stairs", "slope") else {}
    tile = make_tile(terrain, level, np.random.default_rng(3), **options)
    h = tile.height
    if terrain == "stairs":
        return float(np.max(np.abs(np.diff(h[:, h.shape[1] // 2]))))  # largest step on the centre line
    if terrain == "slope":
        return float(np.ptp(h))
    if terrain == "gap":  # longest run of pit cells on the path's centre row within the course
        row = np.isfinite(tile.pit_rim[:, h.shape[1] // 2])
        runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], row.astype(int), [0]]))))[::2]
        return float(runs.max() * RESOLUTION)
    if terrain == "hurdle":
        return float(np.mean(tile.params["mean_height"]))
    if terrain in ("climb", "tilted_ramp"):
        return float(h.max())
    raise AssertionError(terrain)


@pytest.mark.parametrize("terrain", ["stairs", "slope", "gap", "hurdle", "climb", "tilted_ramp"])
def test_generated_obstacles_grow_with_level(terrain: str) -> None:
    sizes = [_realised(terrain, lv) for lv in (1.0, 4.0, 7.0, 10.0)]
    assert np.all(np.diff(sizes) > 0), sizes


def test_parkour_tiles_have_platform_goals_and_finish() -> None:
    for terrain in PARKOUR_TERRAINS:
        tile = make_tile(terrain, 6.0, np.random.default_rng(0))
        assert tile.length == 18.0 and tile.width == 4.0 and not tile.random_yaw
        assert len(tile.goals) == 8 and np.all(np.diff(tile.goals[:, 0]) > 0)
        assert 2.5 < tile.course_end <= 17.5
        platform = tile.height[: int(2.5 / RESOLUTION)]
        assert np.all(platform == 0.0), terrain  # start platform flat at height 0


def test_same_seed_same_world_and_tiles_differ() -> None:
    a = build_terrain_map("hurdle", 5.0, seed=4, rows=2, cols=1)
    b = build_terrain_map("hurdle", 5.0, seed=4, rows=2, cols=1)
    np.testing.assert_array_equal(a.grid.heights, b.grid.heights)
    assert not np.array_equal(a.tile(0, 0).height, a.tile(1, 0).height)
    with pytest.raises(ValueError):
        build_terrain_map("hurdle", 11.0)
    with pytest.raises(ValueError):
        make_tile("gap", 5.0, np.random.default_rng(0), gaps=True)


def test_legged_gym_heightfield_slope_matches_grid() -> None:
    tmap = build_terrain_map("slope", 10.0, seed=2, rows=1, cols=2, tile_options={"shape": "legged_gym"})
    assert tmap.tile(0, 0).is_heightfield
    # make the surface asymmetric in x and y so that a transposed or shifted heightfield cannot pass
    i0, j0 = tmap.tile_cells[0, 0]
    nx, ny = tmap.tile(0, 0).shape
    ramp = 0.3 * np.linspace(0.0, 1.0, nx)[:, None] * np.linspace(0.2, 1.0, ny)[None, :] ** 2
    tmap.grid.heights[i0:i0 + nx, j0:j0 + ny] += ramp.astype(np.float32)
    scene = build_scene(tmap)
    assert scene.geom_counts["hfields"] == 2
    pts = _sample_points(tmap, 150, seed=3)
    centres = tmap.grid.cell_center(*tmap.grid.cell_index(pts)) + np.array([1.3e-4, 0.7e-4])
    np.testing.assert_allclose(_ray_heights(scene.model, centres), tmap.grid.sample(centres), atol=2e-3)
    ray = _ray_heights(scene.model, pts)
    assert np.max(np.abs(ray - tmap.grid.sample(pts, "bilinear"))) < 0.01
