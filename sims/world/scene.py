"""Procedural indoor scenes: floor plans from an integer seed, their occupancy grids, pybullet bodies.

A scene id is a non-negative integer seed. Splits own disjoint seed ranges (`scene_seeds`):

    train: 0 - 9999      val: 10000 - 10999      test: 11000 - 11999

A floor plan (`generate_floor_plan`) is pure geometry, computed with numpy only: an 8-15 m wide
building of rooms (binary space partition) around an optional corridor, joined by doorways in the
0.1 m thick walls, with furniture (boxes, cylinders and tables) inside the rooms. All obstacles are
axis-aligned boxes or vertical cylinders in the map frame (x, y in metres, z up from the floor), so
collisions and the occupancy grid are exact. `Scene.build` loads a plan into a pybullet client with
procedurally textured floors, walls, ceiling and furniture so that RGB images carry information;
the geometry is made of scaled unit meshes (sims.world.meshes) so that loading many scenes does not leak.
"""

from __future__ import annotations

import math
import os
import struct
import tempfile
from dataclasses import dataclass
from enum import Enum
from functools import cached_property, lru_cache

import numpy as np

from sims.world import meshes
from sims.world.config import SceneConfig, SimConfig
from sims.world.textures import FLOOR_KINDS, FURNITURE_KINDS, WALL_KINDS, TextureKind, make_texture
from sims.world.types import OccupancyGrid, Split

_SPLIT_SEEDS = {
    Split.TRAIN: range(0, 10000),
    Split.VAL: range(10000, 11000),
    Split.TEST: range(11000, 12000),
}

_MIN_ROOM = 2.6  # m, smallest room side the partition produces
_DOOR_JAMB = 0.25  # m of wall kept on each side of a doorway
_DOOR_KEEPOUT = 1.0  # m in front of a doorway kept free of furniture
_FURNITURE_GAP = 0.5  # m between furniture pieces, so the robot (0.36 m wide) fits between them
_TABLE_FOOTPRINT = (1.5, 1.0, 0.625)  # table/table.urdf at scale 1: x, y extent and height, m
_SQUARE_TABLE_FOOTPRINT = (0.6, 0.6, 0.64)  # table_square/table_square.urdf at scale 1


def scene_seeds(split: Split | str) -> range:
    """The scene seeds owned by `split` (train 0-9999, val 10000-10999, test 11000-11999)."""
    try:
        return _SPLIT_SEEDS[Split(split)]
    except ValueError:
        raise ValueError(f"split must be one of {[s.value for s in Split]}, got {split!r}") from None


def split_of_seed(seed: int) -> Split | None:
    """The split whose seed range contains `seed`, or None if no split owns it."""
    for split, seeds in _SPLIT_SEEDS.items():
        if seed in seeds:
            return split
    return None


@dataclass(frozen=True)
class Rect:
    """Axis-aligned rectangle [x0, x1] x [y0, y1] in the map frame, metres."""

    x0: float
    y0: float
    x1: float
    y1: float

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def height(self) -> float:
        return self.y1 - self.y0

    @property
    def center(self) -> tuple[float, float]:
        return ((self.x0 + self.x1) / 2.0, (self.y0 + self.y1) / 2.0)

    def overlaps(self, other: Rect, gap: float = 0.0) -> bool:
        """True if the rectangles come closer than `gap` (open overlap for gap = 0)."""
        return (self.x0 < other.x1 + gap and other.x0 < self.x1 + gap
                and self.y0 < other.y1 + gap and other.y0 < self.y1 + gap)

    def contains(self, other: Rect) -> bool:
        return (self.x0 <= other.x0 and other.x1 <= self.x1
                and self.y0 <= other.y0 and other.y1 <= self.y1)


class RegionKind(Enum):
    ROOM = "room"
    CORRIDOR = "corridor"


@dataclass(frozen=True)
class Region:
    """A room or corridor; `floor_texture` and `wall_texture` index `FloorPlan.textures`."""

    rect: Rect
    kind: RegionKind
    floor_texture: int
    wall_texture: int


@dataclass(frozen=True)
class Wall:
    """A wall slab (footprint `rect`, from the floor to the wall height)."""

    rect: Rect
    texture: int


@dataclass(frozen=True)
class Door:
    """A doorway of `width` m centred at (x, y) in a wall along y (`along_y`) or along x."""

    x: float
    y: float
    along_y: bool
    width: float


class FurnitureKind(Enum):
    BOX = "box"  # cabinets, shelves, beds, sofas: a textured box
    CYLINDER = "cylinder"  # bins, pots, stools, columns
    TABLE = "table"  # pybullet_data table/table.urdf, scaled
    SQUARE_TABLE = "square_table"  # pybullet_data table_square/table_square.urdf, scaled


@dataclass(frozen=True)
class Furniture:
    """One piece of furniture standing on the floor.

    `footprint` is its world-axis bounding rectangle (a cylinder's circle lies inside it, radius
    `footprint.width / 2`); `yaw` is 0 or pi/2; `scale` applies to the URDF tables; `colour` is RGB in
    [0, 1]; `texture` indexes `FloorPlan.textures`, -1 for none.
    """

    kind: FurnitureKind
    footprint: Rect
    height: float
    yaw: float
    scale: float
    colour: tuple[float, float, float]
    texture: int


@dataclass(frozen=True)
class FloorPlan:
    """The geometry of one scene, metres, map frame. Rooms tile [0, width] x [0, depth]; every wall
    is centred on a room boundary (the outer walls on x = 0, x = width, y = 0, y = depth), so a
    room's free floor ends `wall_thickness / 2` inside its rectangle. Textures are (kind, seed)
    recipes generated when the scene is loaded."""

    seed: int
    width: float
    depth: float
    wall_height: float
    wall_thickness: float
    regions: tuple[Region, ...]
    walls: tuple[Wall, ...]
    doors: tuple[Door, ...]
    furniture: tuple[Furniture, ...]
    textures: tuple[tuple[TextureKind, int], ...]
    ceiling_texture: int
    light_direction: tuple[float, float, float]

    @cached_property
    def boxes(self) -> np.ndarray:
        """(B, 4) [xmin, ymin, xmax, ymax] of every box obstacle: walls, boxes and tables."""
        rects = [w.rect for w in self.walls]
        rects += [f.footprint for f in self.furniture if f.kind is not FurnitureKind.CYLINDER]
        out = np.array([[r.x0, r.y0, r.x1, r.y1] for r in rects], dtype=np.float64).reshape(-1, 4)
        out.flags.writeable = False
        return out

    @cached_property
    def circles(self) -> np.ndarray:
        """(C, 3) [cx, cy, radius] of every cylinder obstacle."""
        rows = [(*f.footprint.center, f.footprint.width / 2.0)
                for f in self.furniture if f.kind is FurnitureKind.CYLINDER]
        out = np.array(rows, dtype=np.float64).reshape(-1, 3)
        out.flags.writeable = False
        return out

    def clearance(self, xy: np.ndarray) -> np.ndarray:
        """Distance (m) from each point of `xy` (N, 2) to the nearest obstacle; 0 inside one.

        Points outside the building read 0: the outside counts as occupied.
        """
        pts = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        x, y = pts[:, :1], pts[:, 1:]
        best = np.full(len(pts), np.inf)
        if len(self.boxes):
            b = self.boxes
            dx = np.maximum(np.maximum(b[:, 0] - x, x - b[:, 2]), 0.0)
            dy = np.maximum(np.maximum(b[:, 1] - y, y - b[:, 3]), 0.0)
            best = np.minimum(best, np.hypot(dx, dy).min(axis=1))
        if len(self.circles):
            c = self.circles
            d = np.hypot(c[:, 0] - x, c[:, 1] - y) - c[:, 2]
            best = np.minimum(best, np.maximum(d, 0.0).min(axis=1))
        outside = (pts[:, 0] < 0) | (pts[:, 0] > self.width) | (pts[:, 1] < 0) | (pts[:, 1] > self.depth)
        best[outside] = 0.0
        return best

    def is_free(self, xy: np.ndarray, radius: float) -> np.ndarray:
        """True where a disc of `radius` m centred at each point of `xy` (N, 2) touches no obstacle."""
        return self.clearance(xy) >= radius


# ----------------------------------------------------------------------------------------------
# Floor-plan generation (numpy only)


def _partition(rect: Rect, rng: np.random.Generator, out: list[Rect]) -> None:
    """Binary space partition of `rect` into rooms with sides >= _MIN_ROOM."""
    w, h = rect.width, rect.height
    can_x, can_y = w >= 2 * _MIN_ROOM, h >= 2 * _MIN_ROOM
    area = w * h
    if not (can_x or can_y) or area < 12.0 or (area < 30.0 and rng.random() < 0.4):
        out.append(rect)
        return
    if can_x and can_y:
        split_x = rng.random() < (0.8 if w > h else 0.2)
    else:
        split_x = can_x
    if split_x:
        pos = rect.x0 + rng.uniform(_MIN_ROOM, w - _MIN_ROOM)
        parts = (Rect(rect.x0, rect.y0, pos, rect.y1), Rect(pos, rect.y0, rect.x1, rect.y1))
    else:
        pos = rect.y0 + rng.uniform(_MIN_ROOM, h - _MIN_ROOM)
        parts = (Rect(rect.x0, rect.y0, rect.x1, pos), Rect(rect.x0, pos, rect.x1, rect.y1))
    for part in parts:
        _partition(part, rng, out)


def _layout(width: float, depth: float, rng: np.random.Generator) -> list[tuple[Rect, RegionKind]]:
    """Tile [0, width] x [0, depth] with rooms and at most one corridor."""
    regions: list[tuple[Rect, RegionKind]] = []
    sides: list[Rect] = []
    if rng.random() < 0.85:
        along_x = (width >= depth) == (rng.random() < 0.8)
        across = depth if along_x else width
        length = width if along_x else depth
        cw = rng.uniform(1.3, 1.8)
        pos = rng.uniform(_MIN_ROOM, across - cw - _MIN_ROOM)
        # A corridor may stop short of one end of the building, where an end room takes over.
        start, stop = 0.0, length
        if rng.random() < 0.5:
            end = rng.uniform(_MIN_ROOM, 4.0)
            if rng.random() < 0.5:
                start = end
            else:
                stop = length - end
        if along_x:
            corridor = Rect(start, pos, stop, pos + cw)
            sides += [Rect(0.0, 0.0, width, pos), Rect(0.0, pos + cw, width, depth)]
            if start > 0.0:
                regions.append((Rect(0.0, pos, start, pos + cw), RegionKind.ROOM))
            if stop < length:
                regions.append((Rect(stop, pos, width, pos + cw), RegionKind.ROOM))
        else:
            corridor = Rect(pos, start, pos + cw, stop)
            sides += [Rect(0.0, 0.0, pos, depth), Rect(pos + cw, 0.0, width, depth)]
            if start > 0.0:
                regions.append((Rect(pos, 0.0, pos + cw, start), RegionKind.ROOM))
            if stop < length:
                regions.append((Rect(pos, stop, pos + cw, depth), RegionKind.ROOM))
        regions.append((corridor, RegionKind.CORRIDOR))
    else:
        sides.append(Rect(0.0, 0.0, width, depth))
    for side in sides:
        rooms: list[Rect] = []
        _partition(side, rng, rooms)
        regions += [(r, RegionKind.ROOM) for r in rooms]
    return regions


def _shared_segment(a: Rect, b: Rect) -> tuple[bool, float, float, float] | None:
    """(along_y, c, lo, hi) of the boundary two tiles share (line x = c or y = c), else None.

    Exact float comparison is intended: neighbouring tiles take their common edge from one split.
    """
    if a.x1 == b.x0 or b.x1 == a.x0:
        lo, hi = max(a.y0, b.y0), min(a.y1, b.y1)
        if hi - lo > 1e-9:
            return True, (a.x1 if a.x1 == b.x0 else a.x0), lo, hi
    if a.y1 == b.y0 or b.y1 == a.y0:
        lo, hi = max(a.x0, b.x0), min(a.x1, b.x1)
        if hi - lo > 1e-9:
            return False, (a.y1 if a.y1 == b.y0 else a.y0), lo, hi
    return None


def _wall_rects(along_y: bool, c: float, lo: float, hi: float, door_centres: list[float],
                door_w: float, t: float) -> list[Rect]:
    """Wall slabs of the segment [lo, hi] on line c, cut by doorways; ends extended by t/2 to close
    the corners."""
    cuts = [lo - t / 2.0]
    for d in sorted(door_centres):
        cuts += [d - door_w / 2.0, d + door_w / 2.0]
    cuts.append(hi + t / 2.0)
    rects = []
    for s, e in zip(cuts[0::2], cuts[1::2]):
        if e - s > 1e-9:
            rects.append(Rect(c - t / 2, s, c + t / 2, e) if along_y else Rect(s, c - t / 2, e, c + t / 2))
    return rects


class _UnionFind:
    def __init__(self, n: int) -> None:
        self.parent = list(range(n))

    def find(self, i: int) -> int:
        while self.parent[i] != i:
            self.parent[i] = self.parent[self.parent[i]]
            i = self.parent[i]
        return i

    def union(self, i: int, j: int) -> bool:
        ri, rj = self.find(i), self.find(j)
        if ri == rj:
            return False
        self.parent[ri] = rj
        return True


def _place_furniture(region: Region, doors: list[Door], t: float, textures: list[int],
                     rng: np.random.Generator) -> list[Furniture]:
    """Furniture for one room, clear of doorways and at least _FURNITURE_GAP apart."""
    r = region.rect
    inner = Rect(r.x0 + t / 2, r.y0 + t / 2, r.x1 - t / 2, r.y1 - t / 2)
    keepout = []
    for d in doors:
        half = d.width / 2.0 + 0.2
        if d.along_y:
            keepout.append(Rect(d.x - _DOOR_KEEPOUT, d.y - half, d.x + _DOOR_KEEPOUT, d.y + half))
        else:
            keepout.append(Rect(d.x - half, d.y - _DOOR_KEEPOUT, d.x + half, d.y + _DOOR_KEEPOUT))
    area = inner.width * inner.height
    count = int(rng.integers(1, min(5, max(2, int(area / 5.0))) + 1))
    kinds = list(FurnitureKind)
    placed: list[Furniture] = []
    for _ in range(count):
        for _attempt in range(20):
            kind = kinds[rng.choice(len(kinds), p=[0.45, 0.2, 0.25, 0.1])]
            scale, texture = 1.0, -1
            if kind is FurnitureKind.BOX:
                sx, sy, h = rng.uniform(0.4, 1.6), rng.uniform(0.35, 0.9), rng.uniform(0.4, 2.0)
                texture = int(rng.choice(textures))
            elif kind is FurnitureKind.CYLINDER:
                sx = sy = 2.0 * rng.uniform(0.12, 0.35)
                h = rng.uniform(0.3, 1.2)
            else:
                base = _TABLE_FOOTPRINT if kind is FurnitureKind.TABLE else _SQUARE_TABLE_FOOTPRINT
                scale = rng.uniform(0.6, 1.0) if kind is FurnitureKind.TABLE else rng.uniform(0.8, 1.3)
                sx, sy, h = base[0] * scale, base[1] * scale, base[2] * scale
            yaw = 0.0
            if rng.random() < 0.5 and kind is not FurnitureKind.CYLINDER:
                yaw, sx, sy = math.pi / 2.0, sy, sx
            if rng.random() < 0.65:
                # against a wall, 2 cm off it
                side = int(rng.integers(4))
                if side in (0, 1):
                    x = rng.uniform(inner.x0 + sx / 2, max(inner.x0 + sx / 2, inner.x1 - sx / 2))
                    y = inner.y0 + 0.02 + sy / 2 if side == 0 else inner.y1 - 0.02 - sy / 2
                else:
                    y = rng.uniform(inner.y0 + sy / 2, max(inner.y0 + sy / 2, inner.y1 - sy / 2))
                    x = inner.x0 + 0.02 + sx / 2 if side == 2 else inner.x1 - 0.02 - sx / 2
            else:
                # free-standing, with room to pass between it and the walls
                m = 0.6
                lo_x, hi_x = inner.x0 + m + sx / 2, inner.x1 - m - sx / 2
                lo_y, hi_y = inner.y0 + m + sy / 2, inner.y1 - m - sy / 2
                if lo_x > hi_x or lo_y > hi_y:
                    continue
                x, y = rng.uniform(lo_x, hi_x), rng.uniform(lo_y, hi_y)
            fp = Rect(x - sx / 2, y - sy / 2, x + sx / 2, y + sy / 2)
            if not inner.contains(fp) or any(fp.overlaps(k) for k in keepout):
                continue
            if any(fp.overlaps(f.footprint, _FURNITURE_GAP) for f in placed):
                continue
            colour = tuple(float(v) for v in rng.uniform(0.25, 1.0, 3))
            placed.append(Furniture(kind, fp, float(h), yaw, float(scale), colour, texture))
            break
    return placed


def generate_floor_plan(seed: int, config: SceneConfig | None = None) -> FloorPlan:
    """The floor plan of scene `seed` (deterministic: the same seed gives the same plan)."""
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    cfg = config or SceneConfig()
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5CE4E]))
    t, door_w = cfg.wall_thickness, cfg.door_width
    width = round(float(rng.uniform(8.0, 15.0)), 2)
    depth = round(float(rng.uniform(8.0, 15.0)), 2)

    textures: list[tuple[TextureKind, int]] = []

    def new_texture(kinds: tuple[TextureKind, ...]) -> int:
        textures.append((kinds[int(rng.integers(len(kinds)))], int(rng.integers(2**31))))
        return len(textures) - 1

    floor_tex = [new_texture(FLOOR_KINDS) for _ in range(int(rng.integers(2, 4)))]
    wall_tex = [new_texture(WALL_KINDS) for _ in range(int(rng.integers(2, 4)))]
    furn_tex = [new_texture(FURNITURE_KINDS) for _ in range(2)]
    ceiling_tex = new_texture((TextureKind.PLASTER,))

    layout = _layout(width, depth, rng)
    regions = [Region(rect, kind, int(rng.choice(floor_tex)), int(rng.choice(wall_tex)))
               for rect, kind in layout]

    # Adjacent regions and the doorways that join them: corridor doors first, then a random
    # spanning tree so every region is reachable, then a few extra doors that make loops.
    min_len = door_w + 2.0 * (t / 2.0 + _DOOR_JAMB)
    adjacent = []
    for i in range(len(regions)):
        for j in range(i + 1, len(regions)):
            seg = _shared_segment(regions[i].rect, regions[j].rect)
            if seg is not None:
                adjacent.append((i, j, seg))
    door_at: dict[int, list[float]] = {k: [] for k in range(len(adjacent))}
    uf = _UnionFind(len(regions))

    def add_door(k: int) -> None:
        i, j, (_, _, lo, hi) = adjacent[k]
        margin = t / 2.0 + _DOOR_JAMB + door_w / 2.0
        door_at[k].append(float(rng.uniform(lo + margin, hi - margin)))
        uf.union(i, j)

    feasible = [k for k, (_, _, seg) in enumerate(adjacent) if seg[3] - seg[2] >= min_len]
    corridor = {i for i, r in enumerate(regions) if r.kind is RegionKind.CORRIDOR}
    for k in feasible:
        i, j, _ = adjacent[k]
        if (i in corridor or j in corridor) and rng.random() < 0.75:
            add_door(k)
    for k in rng.permutation(feasible):
        i, j, _ = adjacent[int(k)]
        if uf.find(i) != uf.find(j):
            add_door(int(k))
    for k in feasible:
        if not door_at[k] and rng.random() < 0.15:
            add_door(k)

    walls: list[Wall] = []
    doors: list[Door] = []
    for k, (i, j, (along_y, c, lo, hi)) in enumerate(adjacent):
        texture = regions[i if rng.random() < 0.5 else j].wall_texture
        walls += [Wall(r, texture) for r in _wall_rects(along_y, c, lo, hi, door_at[k], door_w, t)]
        doors += [Door(c, d, True, door_w) if along_y else Door(d, c, False, door_w) for d in door_at[k]]
    # Outer walls, one slab per region edge on the boundary, in that region's wall texture.
    for reg in regions:
        r = reg.rect
        edges = [(True, 0.0, r.x0 == 0.0, r.y0, r.y1), (True, width, r.x1 == width, r.y0, r.y1),
                 (False, 0.0, r.y0 == 0.0, r.x0, r.x1), (False, depth, r.y1 == depth, r.x0, r.x1)]
        for along_y, c, on_boundary, lo, hi in edges:
            if on_boundary:
                walls += [Wall(w, reg.wall_texture) for w in _wall_rects(along_y, c, lo, hi, [], door_w, t)]

    furniture: list[Furniture] = []
    for reg in regions:
        if reg.kind is RegionKind.ROOM:
            mine = [d for d in doors if _door_touches(d, reg.rect)]
            furniture += _place_furniture(reg, mine, t, furn_tex, rng)

    azimuth = rng.uniform(-math.pi, math.pi)
    elevation = rng.uniform(0.6, 1.2)
    light = (math.cos(azimuth) * math.cos(elevation), math.sin(azimuth) * math.cos(elevation),
             math.sin(elevation))
    return FloorPlan(int(seed), width, depth, cfg.wall_height, t, tuple(regions), tuple(walls),
                     tuple(doors), tuple(furniture), tuple(textures), ceiling_tex, light)


def _door_touches(door: Door, rect: Rect) -> bool:
    """True if the doorway lies on the boundary of `rect`."""
    if door.along_y:
        return door.x in (rect.x0, rect.x1) and rect.y0 < door.y < rect.y1
    return door.y in (rect.y0, rect.y1) and rect.x0 < door.x < rect.x1


# ----------------------------------------------------------------------------------------------
# Occupancy grids


def _grid_frame(plan: FloorPlan, resolution: float) -> tuple[tuple[float, float], tuple[int, int]]:
    """Origin and (rows, cols) of a grid that covers the building and its outer walls."""
    pad = plan.wall_thickness / 2.0 + 2.0 * resolution
    x0 = math.floor(-pad / resolution) * resolution
    y0 = math.floor(-pad / resolution) * resolution
    cols = int(math.ceil((plan.width + pad - x0) / resolution))
    rows = int(math.ceil((plan.depth + pad - y0) / resolution))
    return (x0, y0), (rows, cols)


def _cell_range(lo: float, hi: float, origin: float, res: float, n: int) -> tuple[int, int]:
    """Half-open index range of the cells whose interval overlaps (lo, hi)."""
    a = int(math.floor((lo - origin) / res))
    b = int(math.ceil((hi - origin) / res))
    return max(a, 0), min(b, n)


def occupancy_grid(plan: FloorPlan, resolution: float = 0.05) -> OccupancyGrid:
    """The exact occupancy of `plan`: a cell is occupied if any obstacle overlaps it.

    Cells whose centre lies outside the building count as occupied too.
    """
    if resolution <= 0:
        raise ValueError(f"resolution must be positive, got {resolution}")
    (x0, y0), (rows, cols) = _grid_frame(plan, resolution)
    occ = np.zeros((rows, cols), dtype=bool)
    for xmin, ymin, xmax, ymax in plan.boxes:
        r0, r1 = _cell_range(ymin, ymax, y0, resolution, rows)
        c0, c1 = _cell_range(xmin, xmax, x0, resolution, cols)
        occ[r0:r1, c0:c1] = True
    for cx, cy, rad in plan.circles:
        r0, r1 = _cell_range(cy - rad, cy + rad, y0, resolution, rows)
        c0, c1 = _cell_range(cx - rad, cx + rad, x0, resolution, cols)
        ex0 = x0 + np.arange(c0, c1) * resolution
        ey0 = y0 + np.arange(r0, r1) * resolution
        # nearest point of each cell to the circle centre
        qx = np.clip(cx, ex0, ex0 + resolution)[None, :]
        qy = np.clip(cy, ey0, ey0 + resolution)[:, None]
        occ[r0:r1, c0:c1] |= np.hypot(qx - cx, qy - cy) < rad
    xc = x0 + (np.arange(cols) + 0.5) * resolution
    yc = y0 + (np.arange(rows) + 0.5) * resolution
    occ[:, (xc < 0) | (xc > plan.width)] = True
    occ[(yc < 0) | (yc > plan.depth), :] = True
    occ.flags.writeable = False
    return OccupancyGrid(occ, resolution, (x0, y0))


def inflated_grid(plan: FloorPlan, radius: float, resolution: float = 0.05) -> OccupancyGrid:
    """Configuration-space grid of a disc robot of `radius` m: a cell is occupied if the robot
    centred at the cell centre would touch an obstacle, or if the cell itself is occupied."""
    base = occupancy_grid(plan, resolution)
    (x0, y0) = base.origin
    rows, cols = base.occupied.shape
    clear = np.full((rows, cols), np.inf)
    reach = radius + resolution
    for xmin, ymin, xmax, ymax in plan.boxes:
        r0, r1 = _cell_range(ymin - reach, ymax + reach, y0, resolution, rows)
        c0, c1 = _cell_range(xmin - reach, xmax + reach, x0, resolution, cols)
        xc = x0 + (np.arange(c0, c1) + 0.5) * resolution
        yc = y0 + (np.arange(r0, r1) + 0.5) * resolution
        dx = np.maximum(np.maximum(xmin - xc, xc - xmax), 0.0)[None, :]
        dy = np.maximum(np.maximum(ymin - yc, yc - ymax), 0.0)[:, None]
        np.minimum(clear[r0:r1, c0:c1], np.hypot(dx, dy), out=clear[r0:r1, c0:c1])
    for cx, cy, rad in plan.circles:
        r0, r1 = _cell_range(cy - rad - reach, cy + rad + reach, y0, resolution, rows)
        c0, c1 = _cell_range(cx - rad - reach, cx + rad + reach, x0, resolution, cols)
        xc = x0 + (np.arange(c0, c1) + 0.5) * resolution
        yc = y0 + (np.arange(r0, r1) + 0.5) * resolution
        d = np.hypot(xc[None, :] - cx, yc[:, None] - cy) - rad
        np.minimum(clear[r0:r1, c0:c1], d, out=clear[r0:r1, c0:c1])
    occ = base.occupied | (clear < radius)
    occ.flags.writeable = False
    return OccupancyGrid(occ, resolution, (x0, y0))


@lru_cache(maxsize=64)
def _cached_grids(seed: int, scene_config: SceneConfig, radius: float) -> tuple[FloorPlan, OccupancyGrid, OccupancyGrid]:
    plan = generate_floor_plan(seed, scene_config)
    res = scene_config.grid_resolution
    return plan, occupancy_grid(plan, res), inflated_grid(plan, radius, res)


def scene_geometry(seed: int, config: SimConfig | None = None) -> tuple[FloorPlan, OccupancyGrid, OccupancyGrid]:
    """(plan, occupancy, inflated) of scene `seed` without pybullet; cached, arrays read-only."""
    cfg = config or SimConfig()
    return _cached_grids(int(seed), cfg.scene, cfg.robot.radius)


# ----------------------------------------------------------------------------------------------
# Loading into pybullet


def _write_tga(path: str, rgb: np.ndarray) -> None:
    """Uncompressed 24-bit TGA, top-left origin (pybullet's texture loader reads it)."""
    h, w, _ = rgb.shape
    header = struct.pack("<BBBHHBHHHHBB", 0, 0, 2, 0, 0, 0, 0, 0, w, h, 24, 0x20)
    with open(path, "wb") as f:
        f.write(header + np.ascontiguousarray(rgb[..., ::-1]).tobytes())


@lru_cache(maxsize=256)
def _texture_pixels(kind: TextureKind, seed: int, size: int) -> np.ndarray:
    img = make_texture(kind, np.random.default_rng(seed), size)
    img.flags.writeable = False
    return img


class Scene:
    """A floor plan loaded into a pybullet client, with its exact and inflated occupancy grids."""

    FLOOR_TILE = 1.0  # m covered by one repeat of a floor texture
    WALL_TILE = 1.25  # m covered by one repeat of a wall texture
    CEILING_TILE = 2.5  # m covered by one repeat of the ceiling texture
    FURNITURE_TILE = 0.5  # m covered by one repeat of a furniture texture

    def __init__(self, plan: FloorPlan, occupancy: OccupancyGrid, inflated: OccupancyGrid,
                 body_ids: tuple[int, ...]) -> None:
        self.plan = plan
        self.occupancy = occupancy
        self.inflated = inflated
        self.body_ids = body_ids

    @property
    def seed(self) -> int:
        return self.plan.seed

    @classmethod
    def build(cls, client, seed: int, config: SimConfig | None = None) -> Scene:
        """Generate scene `seed` and add its bodies to `client` (a pybullet BulletClient).

        The caller owns the client and clears it (resetSimulation) before building another scene.
        """
        import pybullet as p
        import pybullet_data

        cfg = config or SimConfig()
        plan, occupancy, inflated = scene_geometry(seed, cfg)
        tex_ids = cls._load_textures(client, plan, cfg.scene.texture_size)
        bodies: list[int] = []

        def add(path: str, corner: tuple[float, float, float], scale: tuple[float, float, float],
                texture: int, rgba=(1.0, 1.0, 1.0, 1.0)) -> None:
            shape = client.createVisualShape(p.GEOM_MESH, fileName=path, meshScale=list(scale))
            body = client.createMultiBody(baseMass=0.0, baseVisualShapeIndex=shape, basePosition=list(corner))
            client.changeVisualShape(body, -1, textureUniqueId=tex_ids[texture], rgbaColor=list(rgba))
            bodies.append(body)

        h = plan.wall_height
        for reg in plan.regions:
            r = reg.rect
            add(meshes.unit_quad(meshes.repeats(r.width, cls.FLOOR_TILE), meshes.repeats(r.height, cls.FLOOR_TILE)),
                (r.x0, r.y0, 0.0), (r.width, r.height, 1.0), reg.floor_texture)
            add(meshes.unit_quad(meshes.repeats(r.width, cls.CEILING_TILE),
                                 meshes.repeats(r.height, cls.CEILING_TILE), up=False),
                (r.x0, r.y0, h), (r.width, r.height, 1.0), plan.ceiling_texture)
        nz = meshes.repeats(h, cls.WALL_TILE)
        for wall in plan.walls:
            r = wall.rect
            path = meshes.unit_box(meshes.repeats(r.width, cls.WALL_TILE), meshes.repeats(r.height, cls.WALL_TILE), nz)
            add(path, (r.x0, r.y0, 0.0), (r.width, r.height, h), wall.texture)

        data = pybullet_data.getDataPath()
        for f in plan.furniture:
            cx, cy = f.footprint.center
            rgba = (*f.colour, 1.0)
            if f.kind is FurnitureKind.BOX:
                r, tile = f.footprint, cls.FURNITURE_TILE
                path = meshes.unit_box(meshes.repeats(r.width, tile), meshes.repeats(r.height, tile),
                                       meshes.repeats(f.height, tile))
                add(path, (r.x0, r.y0, 0.0), (r.width, r.height, f.height), f.texture, rgba)
            elif f.kind is FurnitureKind.CYLINDER:
                shape = client.createVisualShape(p.GEOM_CYLINDER, radius=f.footprint.width / 2.0,
                                                 length=f.height, rgbaColor=list(rgba))
                bodies.append(client.createMultiBody(baseMass=0.0, baseVisualShapeIndex=shape,
                                                     basePosition=[cx, cy, f.height / 2.0]))
            else:
                urdf = "table/table.urdf" if f.kind is FurnitureKind.TABLE else "table_square/table_square.urdf"
                body = client.loadURDF(os.path.join(data, urdf), basePosition=[cx, cy, 0.0],
                                       baseOrientation=client.getQuaternionFromEuler([0.0, 0.0, f.yaw]),
                                       globalScaling=f.scale, useFixedBase=True)
                client.changeVisualShape(body, -1, rgbaColor=list(rgba))
                bodies.append(body)
        return cls(plan, occupancy, inflated, tuple(bodies))

    @staticmethod
    def _load_textures(client, plan: FloorPlan, size: int) -> list[int]:
        """Generate the plan's textures and hand them to pybullet (which only loads from files)."""
        ids = []
        with tempfile.TemporaryDirectory(prefix="sims_tex_") as tmp:
            for k, (kind, tex_seed) in enumerate(plan.textures):
                path = os.path.join(tmp, f"{k}.tga")
                _write_tga(path, _texture_pixels(kind, tex_seed, size))
                ids.append(client.loadTexture(path))
        return ids
