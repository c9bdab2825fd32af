"""OMPL backend: kinodynamic RRT through ``ompl.control.RRT`` (the ``ompl`` PyPI wheel).

A Python state propagator calls the env's ``step_state`` one ``dt`` at a time, and a
``GoalSampleableRegion`` subclass defines the goal (so goal biasing works). One SO2 or 1-D
real-vector subspace per coordinate, weighted, makes OMPL's compound distance exactly the
weighted L1 metric of the goal region.

Determinism: OMPL draws from a process-wide seed generator; it is reseeded
(``ompl.util.RNG.setSeed``) before each problem is built, OMPL's control RRT runs in the
calling thread (its termination condition is evaluated inline, not by a timer thread), and a
lock serialises OMPL plans started from several threads, which would otherwise interleave the
generator's draws. (OMPL's multi-threaded planners are not used.)
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

from gpslab.algos.planners.problem import _Problem

# OMPL's seed generator is process-wide: plans from several threads would interleave its draws.
_OMPL_LOCK = threading.Lock()


def _plan_ompl_rrt(prob: _Problem, *, seed: int, goal_bias: float, max_iterations: int,
                   deadline: float, intermediate: bool) -> dict[str, Any]:
    """Kinodynamic RRT through ``ompl.control.RRT``; returns the raw segment list."""
    try:
        import ompl.base as ob
        import ompl.control as oc
        import ompl.util as ou
    except ImportError as exc:  # pragma: no cover - ompl is a dependency
        raise ImportError("backend='ompl' needs the ompl package (pip install ompl); "
                          "backend='numpy' works without it") from exc

    with _OMPL_LOCK:
        return _ompl_rrt_locked(prob, ob, oc, ou, seed=seed, goal_bias=goal_bias,
                                max_iterations=max_iterations, deadline=deadline,
                                intermediate=intermediate)


def _ompl_rrt_locked(prob: _Problem, ob, oc, ou, *, seed, goal_bias, max_iterations, deadline,
                     intermediate) -> dict[str, Any]:
    sim, n, m = prob.sim, prob.x0.size, prob.u_low.size
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)  # setSeed logs an error once any RNG exists; it reseeds anyway
    try:
        # OMPL rejects seed 0; the generator hands out the per-object seeds from here on.
        ou.RNG.setSeed(seed + 1)
        # One SO2 or 1-D real-vector subspace per coordinate, weighted, makes OMPL's compound
        # distance exactly the weighted L1 metric of the goal region.
        space = ob.CompoundStateSpace()
        keep = [space]  # nanobind: keep every Python-side object alive until the end
        for i in range(n):
            if prob.angle[i]:
                sub = ob.SO2StateSpace()
            else:
                sub = ob.RealVectorStateSpace(1)
                b = ob.RealVectorBounds(1)
                b.setLow(float(prob.low[i]))
                b.setHigh(float(prob.high[i]))
                sub.setBounds(b)
                keep.append(b)
            space.addSubspace(sub, float(prob.weights[i]))
            keep.append(sub)
        space.setup()
        cspace = oc.RealVectorControlSpace(space, m)
        cb = ob.RealVectorBounds(m)
        for j in range(m):
            cb.setLow(j, float(prob.u_low[j]))
            # OMPL needs high > low; a pinned control gets a sliver that the env clips away.
            cb.setHigh(j, float(max(prob.u_high[j], prob.u_low[j] + 1e-12)))
        cspace.setBounds(cb)
        si = oc.SpaceInformation(space, cspace)
        keep += [cspace, cb, si]

        def to_x(s) -> np.ndarray:
            return np.array([space.getValueAddressAtIndex(s, i) for i in range(n)])

        def propagate(s, c, duration, result):
            x = to_x(s)[None]
            u = np.array([[c[j] for j in range(m)]])
            for _ in range(max(1, int(round(duration / prob.dt)))):
                x = sim.step_state(x, u)
            space.copyFromReals(result, [float(v) for v in x[0]])

        def is_valid(s) -> bool:
            return bool(prob.valid(to_x(s))[0])

        si.setStatePropagator(propagate)
        si.setStateValidityChecker(is_valid)
        si.setPropagationStepSize(prob.dt)
        si.setMinMaxControlDuration(prob.min_d, prob.max_d)
        si.setup()

        class _Goal(ob.GoalSampleableRegion):
            def distanceGoal(self, s):
                return float(prob.goal_distance(to_x(s))[0])

            def sampleGoal(self, s):
                space.copyFromReals(s, [float(v) for v in prob.goal])

            def maxSampleCount(self):
                return 1

        goal = _Goal(si)
        goal.setThreshold(prob.tol)
        ss = oc.SimpleSetup(si)
        start = space.allocState()
        space.copyFromReals(start, [float(v) for v in prob.x0])
        ss.setStartState(start)
        ss.setGoal(goal)
        rrt = oc.RRT(si)
        rrt.setGoalBias(goal_bias)
        rrt.setIntermediateStates(bool(intermediate))
        ss.setPlanner(rrt)
        keep += [goal, ss, rrt]

        count = [0, ""]

        def stop() -> bool:  # evaluated once per RRT iteration, in this thread
            if count[0] >= max_iterations:
                count[1] = "iterations"
                return True
            if time.perf_counter() > deadline:
                count[1] = "time"
                return True
            count[0] += 1
            return False

        ptc = ob.PlannerTerminationCondition(stop)
        keep.append(ptc)
        ss.solve(ptc)
        solved = bool(ss.haveExactSolutionPath())
        if ss.haveSolutionPath():
            path = ss.getSolutionPath()
            states = np.array([to_x(path.getState(i)) for i in range(path.getStateCount())])
            ctrl = path.getControls()
            controls = np.array([[c[j] for j in range(m)] for c in ctrl]).reshape(-1, m)
            steps = [int(round(d / prob.dt)) for d in path.getControlDurations()]
        else:  # stopped before the first extension: not even an approximate path
            states, controls, steps = prob.x0[None].copy(), np.zeros((0, m)), []
        data = ob.PlannerData(si)
        ss.getPlannerData(data)
        nodes = int(data.numVertices())

        keep.append(data)
    finally:
        ou.setLogLevel(level)
    dist = float(prob.goal_distance(states[-1])[0])
    return dict(states=states, controls=controls, steps=steps, solved=solved,
                goal_distance=dist, iterations=int(count[0]), nodes=nodes,
                terminated_by="solved" if solved else (count[1] or "iterations"))
