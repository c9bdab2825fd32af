"""numpy backend: kinodynamic RRT and SST on arrays, with periodic KD-trees.

``ompl.control.SST`` is declared by the OMPL 2.0.1 bindings but has no constructor, and planner
parameters cannot be set either (``Planner.params()`` fails to convert ``ParamSet``), so SST
runs here. Nearest neighbours come from :class:`scipy.spatial.cKDTree` (``p=1``, ``boxsize``
periodic in the angle coordinates); a batch of tree extensions is propagated by one batched
``step_state`` call per step. The only randomness is ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial import cKDTree

from gpslab.algos.planners.problem import _Problem


class _Index:
    """Nearest-neighbour index under the weighted, partly periodic L1 metric.

    Points are scaled by the weights (angles shifted to [0, 2 pi w)), so the metric is plain L1
    on a torus x box, which :class:`scipy.spatial.cKDTree` supports (``p=1``, ``boxsize``). New
    points go to a small buffer searched by brute force; the KD-tree is rebuilt when the buffer
    outgrows a quarter of the tree, so inserts stay amortised O(log N). Queries are batched.
    """

    def __init__(self, prob: _Problem, capacity: int):
        self.w = prob.weights
        self.angle = prob.angle
        self.box = np.where(self.angle, 2.0 * np.pi * self.w, 0.0)
        self.pts = np.empty((capacity, prob.x0.size))
        self.size = 0
        self.tree: cKDTree | None = None
        self.in_tree = 0

    def transform(self, x: np.ndarray) -> np.ndarray:
        """States (..., n) -> index coordinates (..., n)."""
        z = np.where(self.angle, np.mod(x + np.pi, 2.0 * np.pi), x) * self.w
        # mod can round up to exactly the period; cKDTree wants [0, box)
        return np.where(self.angle & (z >= self.box), 0.0, z)

    def pairwise(self, za: np.ndarray, zb: np.ndarray) -> np.ndarray:
        """Distances (A, B) between index coordinates za (A, n) and zb (B, n)."""
        d = np.abs(za[:, None, :] - zb[None, :, :])
        d = np.where(self.angle, np.minimum(d, self.box - d), d)
        return d.sum(axis=-1)

    def add(self, x: np.ndarray) -> int:
        if self.size == len(self.pts):
            self.pts = np.concatenate([self.pts, np.empty_like(self.pts)])
        self.pts[self.size] = self.transform(x)
        self.size += 1
        if self.size - self.in_tree > max(32, self.in_tree // 4):
            self.tree = cKDTree(self.pts[:self.size], boxsize=self.box, leafsize=16,
                                balanced_tree=False, compact_nodes=False)
            self.in_tree = self.size
        return self.size - 1

    def within(self, x: np.ndarray, r: float) -> list[np.ndarray]:
        """For each state of x (B, n), the indices of points within distance r."""
        z = self.transform(np.atleast_2d(x))
        out = [np.zeros(0, dtype=np.int64)] * len(z)
        if self.tree is not None:
            out = [np.asarray(o, dtype=np.int64)
                   for o in self.tree.query_ball_point(z, r, p=1.0)]
        if self.size > self.in_tree:
            near = self.pairwise(z, self.pts[self.in_tree:self.size]) <= r
            out = [np.concatenate([o, np.flatnonzero(nr) + self.in_tree])
                   for o, nr in zip(out, near, strict=True)]
        return out

    def nearest(self, x: np.ndarray, mask: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
        """Index (B,) and distance (B,) of the nearest point to each state of x (B, n).

        With ``mask`` only points with ``mask[i]`` True count; index -1 where none does.
        """
        z = self.transform(np.atleast_2d(x))
        B = len(z)
        best = np.full(B, -1, dtype=np.int64)
        best_d = np.full(B, np.inf)
        if self.tree is not None:
            k = 1 if mask is None else min(16, self.in_tree)
            d, i = self.tree.query(z, k=k, p=1.0)
            d, i = d.reshape(B, k), i.reshape(B, k)
            ok = i < self.in_tree
            if mask is not None:
                ok &= mask[np.minimum(i, self.in_tree - 1)]
            has = ok.any(axis=1)
            j = np.argmax(ok, axis=1)
            best[has] = i[has, j[has]]
            best_d[has] = d[has, j[has]]
            if mask is not None and not has.all() and self.in_tree > k:
                # none of the k nearest qualifies: scan all qualifying points of the tree
                cand = np.flatnonzero(mask[:self.in_tree])
                rows = np.flatnonzero(~has)
                if cand.size:
                    dd = self.pairwise(z[rows], self.pts[cand])
                    jj = np.argmin(dd, axis=1)
                    best[rows] = cand[jj]
                    best_d[rows] = dd[np.arange(rows.size), jj]
        if self.size > self.in_tree:
            dd = self.pairwise(z, self.pts[self.in_tree:self.size])
            if mask is not None:
                dd = np.where(mask[self.in_tree:self.size][None], dd, np.inf)
            jj = np.argmin(dd, axis=1)
            dmin = dd[np.arange(B), jj]
            better = dmin < best_d
            best[better] = self.in_tree + jj[better]
            best_d[better] = dmin[better]
        return best, best_d


class _TreePlanner:
    """Kinodynamic RRT and SST (Li, Littlefield & Bekris 2016) on numpy arrays.

    Each iteration samples a target (the goal with probability ``goal_bias``, else uniform in
    the state box), selects a tree node (RRT: the nearest; SST: the lowest-cost active node
    within ``selection_radius``, else the nearest active one), samples a control uniformly in the
    limits and a duration in [min, max] steps, and propagates. SST keeps one representative per
    witness ball of ``pruning_radius`` (the cheapest node reaching it), deactivates the others
    and prunes inactive leaves, so the tree stays sparse. Node cost is the duration from the
    start (s). ``batch_size`` extensions are selected against the same tree and propagated by
    one batched ``step_state`` call per step; they are then inserted one by one. The radii
    are only read for SST (None is fine for RRT).
    """

    def __init__(self, prob: _Problem, *, sst: bool, seed: int, goal_bias: float,
                 selection_radius: float | None, pruning_radius: float | None, batch_size: int,
                 intermediate: bool):
        self.p = prob
        self.sst = sst
        self.rng = np.random.default_rng(seed)
        self.goal_bias = goal_bias
        self.r_sel = selection_radius
        self.r_prune = pruning_radius
        self.batch = batch_size
        self.intermediate = intermediate
        cap = 1024
        n, m = prob.x0.size, prob.u_low.size
        self.x = np.empty((cap, n))
        self.parent = np.full(cap, -1, dtype=np.int64)
        self.u = np.empty((cap, m))
        self.steps = np.zeros(cap, dtype=np.int64)
        self.cost = np.zeros(cap)
        self.children = np.zeros(cap, dtype=np.int64)
        self.active = np.zeros(cap, dtype=bool)
        self.alive = np.zeros(cap, dtype=bool)
        self.size = 0
        self.nodes = _Index(prob, cap)
        self.witness = _Index(prob, cap)
        self.rep = np.full(cap, -1, dtype=np.int64)  # representative node of each witness
        self._add(prob.x0, -1, np.zeros(m), 0)
        if sst:
            self.rep[self.witness.add(prob.x0)] = 0

    def _add(self, x, parent, u, steps) -> int:
        if self.size == len(self.x):
            for name in ("x", "parent", "u", "steps", "cost", "children", "active", "alive"):
                a = getattr(self, name)
                setattr(self, name, np.concatenate([a, np.zeros_like(a)]))
        i = self.size
        self.x[i], self.parent[i], self.u[i], self.steps[i] = x, parent, u, steps
        self.cost[i] = 0.0 if parent < 0 else self.cost[parent] + steps * self.p.dt
        self.active[i] = self.alive[i] = True
        if parent >= 0:
            self.children[parent] += 1
        self.size += 1
        self.nodes.add(x)
        return i

    def _add_witness(self, x) -> int:
        w = self.witness.add(x)
        if w >= len(self.rep):
            self.rep = np.concatenate([self.rep, np.full_like(self.rep, -1)])
        self.rep[w] = -1
        return w

    def _sample_targets(self, k: int) -> np.ndarray:
        p = self.p
        t = self.rng.uniform(p.low, p.high, size=(k, p.x0.size))
        t[self.rng.random(k) < self.goal_bias] = p.goal
        return t

    def _select(self, targets: np.ndarray) -> np.ndarray:
        """Parent node (k,) for each target (k, n)."""
        if not self.sst:
            return self.nodes.nearest(targets)[0]
        active = self.active[:self.size]
        parents = np.full(len(targets), -1, dtype=np.int64)
        for j, near in enumerate(self.nodes.within(targets, self.r_sel)):
            near = near[active[near]]
            if near.size:
                parents[j] = near[np.argmin(self.cost[near])]
        rest = np.flatnonzero(parents < 0)
        if rest.size:
            parents[rest] = self.nodes.nearest(targets[rest], active)[0]
        return parents

    def _propagate(self, parents: np.ndarray):
        """Batched motions from ``parents``: end states, controls, valid steps, goal flags."""
        p = self.p
        k = parents.size
        u = self.rng.uniform(p.u_low, p.u_high, size=(k, p.u_low.size))
        steps = self.rng.integers(p.min_d, p.max_d + 1, size=k)
        x = self.x[parents].copy()
        n_ok = np.zeros(k, dtype=np.int64)      # valid steps taken
        running = np.ones(k, dtype=bool)
        in_goal = np.zeros(k, dtype=bool)
        for s in range(1, int(steps.max()) + 1):
            idx = np.flatnonzero(running)
            if idx.size == 0:
                break
            xn = p.sim.step_state(x[idx], u[idx])
            ok = p.valid(xn)
            running[idx[~ok]] = False  # stop at the last valid state
            idx, xn = idx[ok], xn[ok]
            x[idx] = xn
            n_ok[idx] = s
            if self.intermediate:
                hit = p.goal_distance(xn) <= p.tol
                in_goal[idx[hit]] = True
                running[idx[hit]] = False  # stop the motion in the goal region
            running[idx[steps[idx] <= s]] = False
        if not self.intermediate:
            in_goal = p.goal_distance(x) <= p.tol
        return x, u, n_ok, in_goal

    def _prune(self, i: int):
        """Remove inactive leaf i and, recursively, inactive ancestors left childless."""
        while i > 0 and not self.active[i] and self.children[i] == 0 and self.alive[i]:
            self.alive[i] = False
            par = int(self.parent[i])
            self.children[par] -= 1
            i = par

    def solve(self, *, max_iterations: int, deadline: float, stop_on_first: bool) -> dict:
        p = self.p
        best, best_cost = -1, np.inf
        closest, closest_d = 0, float(p.goal_distance(p.x0)[0])
        if closest_d <= p.tol:
            best, best_cost = 0, 0.0
        it, why = 0, "iterations"
        while it < max_iterations and not (stop_on_first and best >= 0):
            if time.perf_counter() > deadline:
                why = "time"
                break
            k = min(self.batch, max_iterations - it)
            parents = self._select(self._sample_targets(k))
            end, u, n_ok, in_goal = self._propagate(parents)
            dist = p.goal_distance(end)
            it += k
            if self.sst:
                w_near, w_d = self.witness.nearest(end)
                first_new = self.witness.size  # witnesses added in this batch: checked directly
            for j in range(k):
                par = int(parents[j])
                if n_ok[j] < p.min_d and not in_goal[j]:
                    continue  # the motion hit an invalid state too early
                if self.sst:
                    if not self.alive[par]:
                        continue  # pruned by an earlier extension of this batch
                    c_new = self.cost[par] + n_ok[j] * p.dt
                    w, wd = int(w_near[j]), float(w_d[j])
                    if self.witness.size > first_new:
                        dd = self.witness.pairwise(self.witness.transform(end[j:j + 1]),
                                                   self.witness.pts[first_new:self.witness.size])[0]
                        jj = int(np.argmin(dd))
                        if dd[jj] < wd:
                            w, wd = first_new + jj, float(dd[jj])
                    if wd > self.r_prune:
                        w = self._add_witness(end[j])
                    old = int(self.rep[w])
                    if old >= 0 and self.alive[old] and self.cost[old] <= c_new:
                        continue  # the witness's representative is cheaper: drop the motion
                    i = self._add(end[j], par, u[j], int(n_ok[j]))
                    self.rep[w] = i
                    if old >= 0 and self.alive[old]:
                        self.active[old] = False
                        self._prune(old)
                else:
                    i = self._add(end[j], par, u[j], int(n_ok[j]))
                if dist[j] < closest_d:
                    closest, closest_d = i, float(dist[j])
                if in_goal[j] and self.cost[i] < best_cost:
                    best, best_cost = i, float(self.cost[i])
        solved = best >= 0
        leaf = best if solved else closest
        chain = []
        while leaf >= 0:
            chain.append(leaf)
            leaf = int(self.parent[leaf])
        chain.reverse()
        states = self.x[chain]
        return dict(states=states, controls=self.u[chain[1:]],
                    steps=[int(self.steps[c]) for c in chain[1:]], solved=solved,
                    goal_distance=float(p.goal_distance(states[-1])[0]), iterations=it,
                    nodes=int(np.count_nonzero(self.alive[:self.size])),
                    terminated_by="solved" if solved and stop_on_first else why)
