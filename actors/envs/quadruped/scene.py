"""Turn a TerrainMap into MuJoCo geometry and compile the scene (terrain + one Go1).

- Box terrain: the global ``box_height`` grid is cut into maximal runs of equal height along y, merged along
  x into rectangles; each rectangle becomes one static box from a common bottom up to its height. Because
  the rectangles are unions of whole cells, the boxes reproduce the height grid exactly.
- Heightfield tiles: one MuJoCo hfield per tile whose nodes are the tile's cell centres plus one ring of the
  neighbouring cells (so no crack opens at the tile border); node heights are the grid heights.
- Tilted ramp stones: rotated boxes (``Tile.tilted``).
- Planar pyramid slopes (``Tile.slope_profile``): every radial band of the sloped faces not cut by a gap
  becomes four convex wedge meshes (trapezoid footprint, planar top); MuJoCo collides them as convex hulls,
  one contact per foot, where a heightfield makes 5-15.

All terrain geoms are in group ``TERRAIN_GROUP`` with ``contype=1, conaffinity=0`` (robot-terrain contacts
only, see ``robot.py``). A scene holds a single robot: batches step one MjData per environment against the
same MjModel, so robots never collide with one another (as in legged_gym, where each env has its own
collision group).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from .robot import TERRAIN_GROUP, RobotConfig, RobotIndex, build_robot_spec
from .terrain_map import TerrainMap
from .tile import RESOLUTION

_HFIELD_BASE = 0.5  # heightfield thickness below its lowest node [m]
_BOX_FLOOR_MARGIN = 0.5  # boxes reach this far below the lowest terrain point [m]
CHUNK = 2.0  # terrain geoms are grouped into static bodies per CHUNK x CHUNK m (body-level broadphase)
MAX_BOX = None  # no cap on box size: cutting boxes into <= 2 m pieces measured slower (more geoms)
Rect = tuple[int, int, int, int, float]


def grid_boxes(box_height: np.ndarray, max_cells: int | None = None) -> list[Rect]:
    """Rectangles ``(i0, i1, j0, j1, h)`` of equal height covering every non-NaN cell exactly once.

    ``max_cells`` caps the side of a rectangle (longer ones are cut into pieces).
    """
    nx, ny = box_height.shape
    closed: list[Rect] = []
    open_runs: dict[tuple[int, int, float], int] = {}
    for i in range(nx + 1):
        runs: set[tuple[int, int, float]] = set()
        if i < nx:
            row = box_height[i]
            change = np.flatnonzero((row[1:] != row[:-1]) & ~(np.isnan(row[1:]) & np.isnan(row[:-1])))
            starts = np.concatenate([[0], change + 1])
            ends = np.concatenate([change + 1, [ny]])
            for j0, j1 in zip(starts.tolist(), ends.tolist()):
                h = float(row[j0])
                if not np.isnan(h):
                    runs.add((j0, j1, h))
        for key in [k for k in open_runs if k not in runs]:
            j0, j1, h = key
            closed.append((open_runs.pop(key), i, j0, j1, h))
        for key in runs:
            open_runs.setdefault(key, i)
    if max_cells is None:
        return closed
    pieces = []
    for i0, i1, j0, j1, h in closed:
        for a in range(i0, i1, max_cells):
            for b in range(j0, j1, max_cells):
                pieces.append((a, min(a + max_cells, i1), b, min(b + max_cells, j1), h))
    return pieces


def _chunk_body(spec: mujoco.MjSpec, chunks: dict, pos: list[float]) -> mujoco.MjsBody:
    """The static body holding terrain geoms whose centre lies in the same CHUNK x CHUNK metre square."""
    key = (int(np.floor(pos[0] / CHUNK)), int(np.floor(pos[1] / CHUNK)))
    if key not in chunks:
        chunks[key] = spec.worldbody.add_body(name=f"terrain_chunk_{key[0]}_{key[1]}")
    return chunks[key]


def _terrain_geom(
    spec: mujoco.MjSpec, cfg: RobotConfig, name: str, chunks: dict, where: list[float] | None = None,
    **attrs: object,
) -> mujoco.MjsGeom:
    """Add one static terrain geom with the terrain's contact settings, in the chunk body of ``where``.

    ``where`` defaults to the geom's ``pos``; mesh geoms pass it instead of a ``pos`` because MuJoCo places
    a mesh geom at its vertices' own (world) coordinates when no ``pos`` is given.
    """
    where = list(attrs["pos"]) if where is None else where
    geom = _chunk_body(spec, chunks, where).add_geom(name=name, **attrs)
    geom.contype, geom.conaffinity, geom.condim = 1, 0, 3
    geom.group = TERRAIN_GROUP
    geom.friction = [cfg.terrain_friction, 0.005, 0.0001]
    geom.rgba = [0.55, 0.5, 0.45, 1.0]
    return geom


def add_terrain(spec: mujoco.MjSpec, tmap: TerrainMap, cfg: RobotConfig) -> dict[str, int]:
    """Add the geometry of ``tmap`` to ``spec``; returns the number of geoms of each kind."""
    res = RESOLUTION
    x0, y0 = tmap.grid.origin
    finite = tmap.box_height[np.isfinite(tmap.box_height)]
    lows = [float(tmap.grid.heights.min())] + ([float(finite.min())] if finite.size else [])
    bottom = min(lows) - _BOX_FLOOR_MARGIN
    counts = {"boxes": 0, "hfields": 0, "tilted": 0, "wedges": 0}
    chunks: dict = {}
    max_cells = None if MAX_BOX is None else int(round(MAX_BOX / res))
    for k, (i0, i1, j0, j1, h) in enumerate(grid_boxes(tmap.box_height, max_cells)):
        _terrain_geom(
            spec, cfg, f"terrain_box{k}", chunks, type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[x0 + (i0 + i1) * res / 2, y0 + (j0 + j1) * res / 2, (h + bottom) / 2],
            size=[(i1 - i0) * res / 2, (j1 - j0) * res / 2, (h - bottom) / 2],
        )
        counts["boxes"] += 1
    nx, ny = tmap.grid.shape
    for r in range(tmap.rows):
        for c in range(tmap.cols):
            tile = tmap.tile(r, c)
            ti, tj = tmap.tile_cells[r, c]
            if tile.is_heightfield:
                ia, ib = max(ti - 1, 0), min(ti + tile.shape[0] + 1, nx)
                ja, jb = max(tj - 1, 0), min(tj + tile.shape[1] + 1, ny)
                nodes = tmap.grid.heights[ia:ib, ja:jb].astype(np.float64)
                lo, hi = float(nodes.min()), float(nodes.max())
                span = max(hi - lo, 1e-6)
                name = f"terrain_hfield_{r}_{c}"
                # MuJoCo rows run along y, columns along x.
                spec.add_hfield(
                    name=name, nrow=nodes.shape[1], ncol=nodes.shape[0],
                    size=[(nodes.shape[0] - 1) * res / 2, (nodes.shape[1] - 1) * res / 2, span, _HFIELD_BASE],
                    userdata=((nodes - lo) / span).T.ravel().tolist(),
                )
                _terrain_geom(
                    spec, cfg, name, chunks, type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname=name,
                    pos=[x0 + (ia + ib) * res / 2, y0 + (ja + jb) * res / 2, lo],
                )
                counts["hfields"] += 1
            if tile.slope_profile is not None:
                scx, scy, signed_slope, flat_radius, half = tile.slope_profile
                ox, oy = tmap.origins[r, c]
                for a, b in _slope_bands(tile.box_height, flat_radius, half):
                    wedges = pyramid_wedges(ox + scx, oy + scy, signed_slope, half, a, b, bottom)
                    for k, verts in enumerate(wedges):
                        name = f"terrain_wedge_{r}_{c}_{a:.2f}_{k}"
                        spec.add_mesh(name=name, uservert=verts.ravel().tolist())
                        _terrain_geom(spec, cfg, name, chunks, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name,
                                      where=verts.mean(axis=0).tolist())
                        counts["wedges"] += 1
            for k, stone in enumerate(tile.tilted):
                centre = stone.center() + np.array([*tmap.origins[r, c], 0.0])
                _terrain_geom(
                    spec, cfg, f"terrain_stone_{r}_{c}_{k}", chunks, type=mujoco.mjtGeom.mjGEOM_BOX,
                    pos=centre.tolist(), quat=stone.quat().tolist(), size=list(stone.half_sizes()),
                )
                counts["tilted"] += 1
    return counts


def pyramid_wedges(
    cx: float, cy: float, signed_slope: float, half: float, a: float, b: float, bottom: float
) -> list[np.ndarray]:
    """Vertices [8, 3] of the four convex wedges of a pyramid band ``a <= cheb < b`` around ``(cx, cy)``.

    The top of each wedge is the face plane ``z = signed_slope * (half - cheb)``; its footprint is the
    trapezoid between the squares of half-size ``a`` and ``b`` on one side of the diagonals.
    """
    wedges = []
    for ux, uy in ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)):
        tx, ty = -uy, ux
        verts = []
        for r in (a, b):
            z = signed_slope * (half - r)
            for t in (-r, r):
                x, y = cx + ux * r + tx * t, cy + uy * r + ty * t
                verts.extend([(x, y, z), (x, y, bottom)])
        wedges.append(np.array(verts))
    return wedges


def _slope_bands(tile_box_height: np.ndarray, flat_radius: float, half: float) -> list[tuple[float, float]]:
    """Radial bands ``[a, b)`` of a planar pyramid's faces that no gap cuts (read on the +x centre line)."""
    n = tile_box_height.shape[0]
    ray = tile_box_height[n // 2:, tile_box_height.shape[1] // 2]  # cells at cheb [k r, (k+1) r)
    sloped = np.isnan(ray)
    bands, start = [], None
    for k, flag in enumerate(sloped.tolist() + [False]):
        if flag and start is None:
            start = k
        elif not flag and start is not None:
            bands.append((max(start * RESOLUTION, flat_radius), min(k * RESOLUTION, half)))
            start = None
    return bands


@dataclass
class Scene:
    """A compiled terrain scene with one robot."""

    model: mujoco.MjModel
    index: RobotIndex
    terrain: TerrainMap
    geom_counts: dict[str, int]


def build_scene(tmap: TerrainMap, cfg: RobotConfig | None = None) -> Scene:
    """Compile the Go1 on the terrain of ``tmap``."""
    cfg = cfg or RobotConfig()
    spec = build_robot_spec(cfg)
    counts = add_terrain(spec, tmap, cfg)
    x_max = tmap.grid.extent[1]
    spec.stat.extent = max(x_max, 10.0)
    model = spec.compile()
    return Scene(model=model, index=RobotIndex.from_model(model), terrain=tmap, geom_counts=counts)
