"""Geometry and combinatorics of the ideal six-bar: node positions and :class:`Topology`.

Rod ``i`` has ends (nodes) ``2i`` and ``2i + 1``; cables join each node to its four nearest
nodes on non-parallel rods, which lie on three other rods (both ends of one rod, one end of each
rod of the remaining pair), and the 24 cables partition into the 8 closed faces of the
icosahedron (see :mod:`gpslab.envs.superball.model` for the full description).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

__all__ = ["Topology", "ideal_nodes"]


def ideal_nodes(rod_length: float = 1.684, spacing: float | None = None) -> np.ndarray:
    """Node (rod end) positions of the ideal six-bar, centred at the origin: (12, 3) in m.

    Rod ``i`` runs from node ``2i`` to node ``2i + 1``; rods ``2k, 2k+1`` are parallel to axis
    ``k`` and offset by ``+-spacing / 2`` along axis ``(k + 2) % 3``.
    """
    L = float(rod_length)
    s = L / 2 if spacing is None else float(spacing)
    P = np.zeros((12, 3))
    for k in range(3):
        off = (k + 2) % 3
        for j, sgn in enumerate((1.0, -1.0)):
            i = 2 * k + j
            P[2 * i, k], P[2 * i + 1, k] = -L / 2, L / 2
            P[2 * i, off] = P[2 * i + 1, off] = sgn * s / 2
    return P


@dataclass(frozen=True)
class Topology:
    """Combinatorics of the six-bar (index arrays; nodes are rod ends, see :func:`ideal_nodes`).

    Attributes
    ----------
    rods : (6, 2) node indices of each rod.
    cables : (24, 2) node indices of each cable.
    triangles : (20, 3) node indices of the icosahedron faces; rows 0-7 are the closed faces
        (three cables), rows 8-19 the open ones (two cables and a parallel-rod gap).
    face_cables : (8, 3) cable indices of each closed face.
    passive_faces : (2,) the two opposite all-passive closed faces.
    belt_faces : (6,) the other closed faces, in rolling order around the belt axis.
    belt_cycle : (12,) triangle indices of the belt strip (closed and open faces alternating),
        each sharing an actuated cable with the next, in the positive sense about ``belt_axis``.
    actuated : (24,) bool, which cables are actuated in SUPERball v1.
    belt_axis : (3,) unit vector from passive face 1 to passive face 0 in the ideal geometry.
    """

    rods: np.ndarray
    cables: np.ndarray
    triangles: np.ndarray
    face_cables: np.ndarray
    passive_faces: np.ndarray
    belt_faces: np.ndarray
    belt_cycle: np.ndarray
    actuated: np.ndarray
    belt_axis: np.ndarray

    @staticmethod
    def build(nodes: np.ndarray) -> Topology:
        """Derive the topology from ideal node positions (12, 3)."""
        rods = np.arange(12).reshape(6, 2)
        rod_of = np.repeat(np.arange(6), 2)
        partner_rod = rod_of ^ 1  # rods 2k and 2k+1 are parallel
        D = np.linalg.norm(nodes[:, None] - nodes[None], axis=-1)
        cables = set()
        for i in range(12):
            cand = [j for j in range(12) if rod_of[j] not in (rod_of[i], partner_rod[i])]
            for j in sorted(cand, key=lambda j: D[i, j])[:4]:
                cables.add((min(i, j), max(i, j)))
        cables = np.array(sorted(cables))
        if len(cables) != 24:
            raise RuntimeError(f"six-bar topology: expected 24 cables, found {len(cables)}")
        gaps = set()
        for i in range(12):  # the parallel partner's nearer end
            j = min((j for j in range(12) if rod_of[j] == partner_rod[i]), key=lambda j: D[i, j])
            gaps.add((min(i, j), max(i, j)))
        cable_set = {tuple(c) for c in cables}
        edges = cable_set | gaps
        closed, open_ = [], []
        for tri in itertools.combinations(range(12), 3):
            es = [(tri[0], tri[1]), (tri[0], tri[2]), (tri[1], tri[2])]
            if all(e in edges for e in es):
                (closed if all(e in cable_set for e in es) else open_).append(tri)
        if len(closed) != 8 or len(open_) != 12:
            raise RuntimeError(f"six-bar topology: {len(closed)} closed / {len(open_)} open faces")
        triangles = np.array(closed + open_)
        cable_index = {tuple(c): k for k, c in enumerate(cables)}

        def tri_cables(tri):
            es = [(tri[0], tri[1]), (tri[0], tri[2]), (tri[1], tri[2])]
            return [cable_index[e] for e in es if e in cable_index]

        face_cables = np.array([tri_cables(t) for t in closed])
        if sorted(face_cables.ravel().tolist()) != list(range(24)):
            raise RuntimeError("six-bar topology: closed faces do not partition the cables")
        # passive faces: the opposite pair whose centroid direction is nearest (1, 1, 1)
        cent = nodes[triangles].mean(axis=1)
        f0 = int(np.argmax(cent[:8] @ np.ones(3)))
        f1 = int(np.argmin(np.linalg.norm(cent[:8] + cent[f0], axis=1)))
        passive_faces = np.array([f0, f1])
        axis = cent[f0] - cent[f1]
        axis /= np.linalg.norm(axis)
        cable_open = {}
        for t in range(8, 20):
            for c in tri_cables(triangles[t]):
                cable_open[c] = t
        cap_open = {cable_open[c] for f in passive_faces for c in face_cables[f]}
        actuated = np.zeros(24, dtype=bool)
        for f in range(8):
            if f in passive_faces:
                continue
            for c in face_cables[f]:
                actuated[c] = cable_open[c] not in cap_open
        if actuated.sum() != 12:
            raise RuntimeError(f"six-bar topology: {actuated.sum()} actuated belt cables, not 12")
        # belt strip: triangles touching actuated cables, ordered by azimuth about the axis
        strip = sorted({t for t in range(8, 20) for c in tri_cables(triangles[t]) if actuated[c]}
                       | {f for f in range(8) if f not in passive_faces})
        e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(axis, e1)
        az = np.array([np.arctan2(cent[t] @ e2, cent[t] @ e1) for t in strip])
        belt_cycle = np.array(strip)[np.argsort(az)]
        if len(belt_cycle) != 12:
            raise RuntimeError("six-bar topology: belt strip is not 12 faces")
        belt_faces = np.array([t for t in belt_cycle if t < 8])
        return Topology(rods, cables, triangles, face_cables, passive_faces, belt_faces,
                        belt_cycle, actuated, axis)

    def triangle_cables(self, t: int) -> list[int]:
        """Cable indices on the edges of triangle ``t`` (3 for closed, 2 for open faces)."""
        tri = self.triangles[t]
        es = {(min(a, b), max(a, b)) for a, b in itertools.combinations(tri, 2)}
        return [k for k, c in enumerate(self.cables) if (int(c[0]), int(c[1])) in es]
