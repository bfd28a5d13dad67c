"""The one SolverMuJoCo configuration every dexforge simulation uses (grasping and rest-pose drops)."""

from __future__ import annotations

from newton import Model
from newton.solvers import SolverMuJoCo


def mujoco_solver(model: Model, *, iterations: int, ls_iterations: int, njmax: int, nconmax: int,
                  impratio: float) -> SolverMuJoCo:
    """Newton solver, implicit-fast integrator, elliptic cones, contacts from Newton's collision
    pipeline; the solver's per-world overflow printf is off (130k lines in 63 iterations at 16384
    worlds). Overflows still set the solver's overflow observable, which GraspEnv reports."""
    solver = SolverMuJoCo(model, solver="newton", integrator="implicitfast", cone="elliptic", impratio=impratio,
                          iterations=iterations, ls_iterations=ls_iterations, njmax=njmax, nconmax=nconmax,
                          use_mujoco_contacts=False)
    solver.mjw_model.opt.warn_overflow = 0
    return solver
