"""Routes through a building: shortest paths on an occupancy grid from room to room, through the doors.

Random straight waypoints (:func:`.poses.path_poses` on an open floor) almost never thread a 1.2 m
door with the camera's margin on both sides, so a walk in a building stayed in its first room. Here
the free floor is rasterised once, goals are drawn in other rooms, and each leg is Dijkstra's
shortest path on the 8-connected grid (scipy), its cost raised near obstacles so that the route
keeps to the middle of corridors and doors, then pulled taut (straight wherever the grid allows).
"""

from __future__ import annotations

import math

import numpy as np

from .scene import Scene

RESOLUTION = 0.1  # metres per grid cell
_STEPS = ((0, 1), (1, 0), (1, 1), (1, -1))  # each undirected 8-neighbour edge once


class FloorGrid:
    """The free floor of ``scene`` as a grid: cells free at ``margin`` from everything, and their rooms."""

    def __init__(self, scene: Scene, margin: float, height: float, resolution: float = RESOLUTION) -> None:
        from scipy.ndimage import distance_transform_edt

        x0, y0, x1, y1 = scene.site.bounds
        self.origin, self.res = np.array([x0, y0]), resolution
        nx, ny = max(1, int((x1 - x0) / resolution)), max(1, int((y1 - y0) / resolution))
        self.shape = (ny, nx)
        gx, gy = np.meshgrid(x0 + (np.arange(nx) + 0.5) * resolution, y0 + (np.arange(ny) + 0.5) * resolution)
        self.centres = np.column_stack([gx.ravel(), gy.ravel()])
        self.free = scene.is_free(self.centres, margin, height=height).reshape(self.shape)
        self.clearance = distance_transform_edt(self.free) * resolution
        rooms = scene.site.room_of(self.centres) if scene.site.rooms else [None] * len(self.centres)
        names = sorted({r for r in rooms if r is not None})
        self.room_names = names
        self.room = np.array([-1 if r is None else names.index(r) for r in rooms]).reshape(self.shape)
        self._graph = self._build_graph()

    def _build_graph(self):
        from scipy.sparse import coo_matrix

        ny, nx = self.shape
        idx = np.arange(ny * nx).reshape(self.shape)
        # cells near an obstacle cost more, so the route keeps to the middle of corridors and doors
        cost = 1.0 + 2.0 * np.exp(-self.clearance / 0.3)
        rows, cols, weights = [], [], []
        for dy, dx in _STEPS:
            a = (slice(0, ny - dy), slice(max(0, -dx), nx - max(0, dx)))
            b = (slice(dy, ny), slice(max(0, dx), nx - max(0, -dx)))
            ok = self.free[a] & self.free[b]
            length = math.hypot(dx, dy) * self.res
            rows.append(idx[a][ok])
            cols.append(idx[b][ok])
            weights.append(length * 0.5 * (cost[a][ok] + cost[b][ok]))
        r, c, w = np.concatenate(rows), np.concatenate(cols), np.concatenate(weights)
        n = ny * nx
        return coo_matrix((np.r_[w, w], (np.r_[r, c], np.r_[c, r])), shape=(n, n)).tocsr()

    def cell(self, xy: np.ndarray) -> int:
        ij = np.floor((np.asarray(xy, dtype=float) - self.origin) / self.res).astype(int)
        i, j = int(np.clip(ij[1], 0, self.shape[0] - 1)), int(np.clip(ij[0], 0, self.shape[1] - 1))
        return i * self.shape[1] + j

    def leg(self, start: int, rng: np.random.Generator, *, min_clearance: float = 0.25) -> np.ndarray | None:
        """Cell centres ``(K, 2)`` of the shortest route from cell ``start`` to a random goal.

        The goal lies in another room than ``start`` where the building names rooms (the corridor
        and every room are visited in turn), with ``min_clearance`` metres of free floor around it;
        None when no such cell is reachable.
        """
        from scipy.sparse.csgraph import dijkstra

        dist, pred = dijkstra(self._graph, indices=start, return_predecessors=True)
        reach = np.isfinite(dist) & (self.clearance.ravel() >= min_clearance) & (dist > 1.0)
        if self.room_names:
            here = self.room.ravel()[start]
            other = reach & (self.room.ravel() != here) & (self.room.ravel() >= 0)
            if other.any():
                # rooms drawn alike, whatever their size: a small room is visited as often as the corridor
                rooms = np.unique(self.room.ravel()[other])
                pick = rooms[int(rng.integers(len(rooms)))]
                reach = other & (self.room.ravel() == pick)
        cells = np.flatnonzero(reach)
        if not cells.size:
            return None
        node = int(cells[int(rng.integers(cells.size))])
        route = [node]
        while node != start:
            node = int(pred[node])
            route.append(node)
        return self.centres[np.array(route[::-1])]

    def segment_free(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether the straight segment ``a -> b`` crosses free cells only (sampled at half a cell)."""
        k = max(2, int(np.hypot(*(b - a)) / (self.res / 2)) + 1)
        pts = a + np.linspace(0, 1, k)[:, None] * (b - a)
        ij = np.floor((pts - self.origin) / self.res).astype(int)
        inside = (ij[:, 0] >= 0) & (ij[:, 1] >= 0) & (ij[:, 0] < self.shape[1]) & (ij[:, 1] < self.shape[0])
        return bool(inside.all() and self.free[ij[:, 1], ij[:, 0]].all())

    def taut(self, route: np.ndarray) -> np.ndarray:
        """``route`` pulled taut: from each kept point, straight to the farthest point still in sight."""
        keep, i = [route[0]], 0
        while i < len(route) - 1:
            j = i + 1
            step = 1
            while j + step < len(route) and self.segment_free(route[i], route[j + step]):
                j += step
                step *= 2  # gallop, then back off: sight along a grid route is nearly monotone
            while step > 1:
                step //= 2
                if j + step < len(route) and self.segment_free(route[i], route[j + step]):
                    j += step
            keep.append(route[j])
            i = j
        return np.array(keep)


def building_route(
    scene: Scene, rng: np.random.Generator, length: float, margin: float, height: float,
    start: np.ndarray | None = None,
) -> np.ndarray:
    """Waypoints ``(K, 2)`` of a walk of at least ``length`` metres from room to room of ``scene``.

    ``start`` (a free floor point) or a random free cell begins it; legs are appended until the
    route is long enough (a building with one reachable room walks back and forth in it).
    """
    grid = _grid(scene, margin, height)
    free = np.flatnonzero(grid.free.ravel() & (grid.clearance.ravel() >= 0.25))
    if not free.size:
        raise RuntimeError(
            f"site {scene.site.name!r} has no free floor {margin} m away from walls and landmarks."
        )
    node = grid.cell(start) if start is not None else int(free[int(rng.integers(free.size))])
    if not grid.free.ravel()[node]:
        node = int(free[np.argmin(np.hypot(*(grid.centres[free] - grid.centres[node]).T))])
    pts = [grid.centres[node][None]]
    total = 0.0
    while total < length:
        leg = grid.leg(node, rng)
        if leg is None:  # boxed in: nowhere to go, stand still
            pts.append(grid.centres[node][None] + [[1e-3, 0.0]])
            break
        leg = grid.taut(leg)
        pts.append(leg[1:])
        total += float(np.hypot(*np.diff(leg, axis=0).T).sum())
        node = grid.cell(leg[-1])
    return np.vstack(pts)


def _grid(scene: Scene, margin: float, height: float) -> FloorGrid:
    """One grid per scene, margin and height (a path with kidnaps plans several routes on it)."""
    cache = scene.__dict__.setdefault("_route_grids", {})
    key = (round(margin, 6), round(height, 6))
    if key not in cache:
        cache[key] = FloorGrid(scene, margin, height)
    return cache[key]
