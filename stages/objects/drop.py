"""Batched Newton drop simulation: one object per world on a static table, many worlds at once.

Used by the rest-pose stage (drop, settle, check) and by its tests (re-simulate a rest pose).
Device-agnostic: on CUDA the stepping loop is captured in a CUDA graph.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import newton
import warp as wp
from newton import ModelBuilder
from newton.solvers import SolverMuJoCo

from sim.constants import TABLE_HALF_EXTENTS, TABLE_TOP_Z
from sim.solver import mujoco_solver
from stages.objects.artifact import Dataset


@dataclass
class DropSim:
    """Physics settings of the drop worlds."""
    dt: float = field(default=1.0 / 240.0, metadata={"range": "(0, inf)"})
    """Physics step, seconds."""
    friction: float = field(default=1.0, metadata={"range": "[0, inf)"})
    """Object and table friction coefficient."""
    torsional_friction: float = field(default=0.01, metadata={"range": "[0, inf)"})
    """Torsional friction (condim 4), stops objects spinning in place."""
    contacts_per_world: int = field(default=128, metadata={"range": "[1, inf)"})
    """Rigid contact capacity per world (an object of many pieces lying flat needs ~4 per piece)."""
    iterations: int = field(default=30, metadata={"range": "[1, inf)"})
    """MuJoCo solver iterations."""
    gap: float = field(default=0.005, metadata={"range": "[0, inf)"})
    """Speculative contact gap, metres."""


def _table_world(sim: DropSim) -> tuple[ModelBuilder, int]:
    """A world's builder: the static table (top at TABLE_TOP_Z) and an empty free object body."""
    b = ModelBuilder()
    SolverMuJoCo.register_custom_attributes(b)
    hx, hy, hz = TABLE_HALF_EXTENTS
    b.add_shape_box(-1, xform=wp.transform((0.0, 0.0, TABLE_TOP_Z - hz), wp.quat_identity()), hx=hx, hy=hy, hz=hz,
                    cfg=ModelBuilder.ShapeConfig(mu=sim.friction, gap=sim.gap), label="table")
    body = b.add_body(xform=wp.transform((0.0, 0.0, TABLE_TOP_Z + 0.2), wp.quat_identity()), label="object")
    return b, body


def _object_variant(ds: Dataset, i: int, sim: DropSim) -> ModelBuilder:
    """Object i as a one-body builder: its convex pieces, and its mass, centre of mass and inertia
    from objects.json (so overlapping pieces are not double counted)."""
    o = ds.objects[i]
    b = ModelBuilder()
    SolverMuJoCo.register_custom_attributes(b)
    body = b.add_body(mass=o["mass"], com=wp.vec3(*o["com"]), inertia=wp.mat33(*np.ravel(o["inertia"])),
                      lock_inertia=True, label=o["name"])
    cfg = ModelBuilder.ShapeConfig(mu=sim.friction, mu_torsional=sim.torsional_friction, gap=sim.gap, density=0.0)
    for v, f in ds.pieces[i]:
        b.add_shape_convex_hull(body, mesh=newton.Mesh(v.astype(np.float32), f.reshape(-1).astype(np.int32),
                                                       maxhullvert=len(v), compute_inertia=False),
                                cfg=cfg, custom_attributes={"mujoco:condim": 4})
    return b


def lowest_point(ds: Dataset, i: int, quat: np.ndarray) -> np.ndarray:
    """For object i and orientations `quat` (K, 4) xyzw: the lowest vertex z in the object-origin
    frame (K,), metres (negative: below the origin)."""
    v = np.concatenate([p[0] for p in ds.pieces[i]])
    return (v @ quat_to_matrix(quat).transpose(0, 2, 1))[..., 2].min(axis=1)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(K, 4) xyzw unit quaternions -> (K, 3, 3) rotation matrices."""
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], axis=1)


def random_quats(rng: np.random.Generator, n: int) -> np.ndarray:
    """n uniformly random unit quaternions (n, 4) xyzw."""
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


class DropBatch:
    """Worlds `w = 0..W-1`, world w holding object `objects[w]` at pose `poses[w]` (px py pz qx qy qz qw,
    world frame) at rest; `advance(seconds)` steps them all and returns the poses (W, 7).

    Every world is a copy of one builder (table + object body); the objects are body variants
    selected per world, stored once each (notes/newton.md §3.2): building W worlds costs little
    more than building one."""

    def __init__(self, ds: Dataset, objects: np.ndarray, poses: np.ndarray, device: str, sim: DropSim):
        self.sim, self.device = sim, wp.get_device(device)
        self.W = len(objects)
        uniq, variant = np.unique(objects, return_inverse=True)
        proto, body = _table_world(sim)
        proto.add_body_variants(body, [_object_variant(ds, int(i), sim) for i in uniq])
        scene = ModelBuilder()
        SolverMuJoCo.register_custom_attributes(scene)
        scene.replicate(proto, self.W)
        with wp.ScopedDevice(self.device):
            self.model = scene.finalize(device=self.device)
            self.model.select_body_variants(wp.array(variant.astype(np.int32)),
                                            bodies=wp.array(np.arange(self.W, dtype=np.int32) * proto.body_count + body))
            self.solver = mujoco_solver(self.model, iterations=sim.iterations, ls_iterations=30,
                                        nconmax=sim.contacts_per_world, njmax=4 * sim.contacts_per_world, impratio=10.0)
            self.pipe = newton.CollisionPipeline(self.model, rigid_contact_max=sim.contacts_per_world * self.W)
            self.contacts = self.pipe.contacts()
            self.s0, self.s1 = self.model.state(), self.model.state()
            self.control = self.model.control()
        self._graph = None
        self._chunk = 24   # steps per launch (even: keeps the double buffer graph-stable)
        self.restart(poses)

    def restart(self, poses: np.ndarray) -> None:
        """Put every world's object at `poses` (W, 7) at rest; clears solver warm starts."""
        with wp.ScopedDevice(self.device):
            self.model.joint_q.assign(np.ascontiguousarray(poses, dtype=np.float32).reshape(-1))
            self.model.joint_qd.zero_()
            self.solver.reset(self.s0)
            newton.eval_fk(self.model, self.s0.joint_q, self.s0.joint_qd, self.s0)

    def _steps(self) -> None:
        for _ in range(self._chunk):
            self.pipe.collide(self.s0, self.contacts)
            self.s0.clear_forces()
            self.solver.step(self.s0, self.s1, self.control, self.contacts, self.sim.dt)
            self.s0, self.s1 = self.s1, self.s0

    def advance(self, seconds: float) -> np.ndarray:
        """Simulate `seconds` (rounded up to whole chunks); the object poses (W, 7) in input order."""
        n = int(np.ceil(seconds / (self.sim.dt * self._chunk)))
        with wp.ScopedDevice(self.device):
            for _ in range(n):
                if self._graph is not None:
                    wp.capture_launch(self._graph)
                elif self.device.is_cuda:
                    self._steps()           # warm-up: compiles and allocates lazy buffers
                    with wp.ScopedCapture() as cap:
                        self._steps()
                    self._graph = cap.graph
                else:
                    self._steps()
            bq = self.s0.body_q.numpy().reshape(self.W, 7)
        return bq.astype(np.float64)


def place(ds: Dataset, objects: np.ndarray, quat: np.ndarray, clearance: np.ndarray) -> np.ndarray:
    """World poses (K, 7) with the object's lowest point `clearance` (K,) metres above the table top,
    at the table centre."""
    z = np.empty(len(objects))
    for i in np.unique(objects):
        sel = objects == i
        z[sel] = TABLE_TOP_Z + clearance[sel] - lowest_point(ds, int(i), quat[sel])
    return np.concatenate([np.zeros((len(objects), 2)), z[:, None], quat], axis=1)
