"""The batched Newton model: per world a static table, the hand and one object body whose shapes are
body variants (one per ObjectSet entry), so a reset can swap the object without a rebuild."""

from __future__ import annotations

from dataclasses import dataclass

import warp as wp

import newton
from newton import ModelBuilder
from newton.solvers import SolverMuJoCo

from sim.constants import HAND_ROOT_HEIGHT, TABLE_HALF_EXTENTS, TABLE_TOP_Z
from sim.hand import HAND_DENSITY, PALM_POINT, DriveConfig, HandLayout, build_hand
from sim.hand_mjcf import HandConfig, build_mjcf_hand
from sim.objects import ObjectAsset, ObjectSet


@dataclass(frozen=True)
class ContactConfig:
    """Contact material and detection settings."""

    object_friction: float = 1.0
    """Object (and table) friction coefficient."""
    condim: int = 4
    """MuJoCo contact dimensionality for hand and object shapes (4 adds torsional friction)."""
    torsional_friction: float = 0.01
    """Torsional friction coefficient (condim 4)."""
    margin: float = 0.0
    """Shape contact margin [m]."""
    gap: float = 0.01
    """Speculative contact gap [m]: contacts closer than this are generated (inactive until touching)."""


HAND_ROOT_POSITION = (-PALM_POINT[0], 0.0, TABLE_TOP_Z + HAND_ROOT_HEIGHT)
"""Initial wrist position: the palm centre above the table centre, HAND_ROOT_HEIGHT above the top."""
PALM_START = (0.0, 0.0, TABLE_TOP_Z + HAND_ROOT_HEIGHT + PALM_POINT[2])
"""Initial palm-centre point of every hand (the built-in one's: HAND_ROOT_POSITION + PALM_POINT)."""


@dataclass
class Scene:
    model: newton.Model
    hand: HandLayout
    bodies_per_world: int
    coords_per_world: int
    dofs_per_world: int
    object_body: int
    """Object body index within a world (the last body)."""
    body_names: list[str]
    """Body names of one world: the hand's (an MJCF hand's own short names), the object."""
    shapes_per_world: int


def _variant(obj: ObjectAsset, cfg: ModelBuilder.ShapeConfig, condim: int) -> ModelBuilder:
    vb = ModelBuilder()
    SolverMuJoCo.register_custom_attributes(vb)
    body = vb.add_body(label=obj.name)
    c = ModelBuilder.ShapeConfig(**{**vars(cfg), "density": obj.density})
    for v, f in obj.pieces:
        vb.add_shape_convex_hull(body, mesh=newton.Mesh(v, f.reshape(-1), maxhullvert=len(v)), cfg=c,
                                 custom_attributes={"mujoco:condim": condim})
    return vb


def build_scene(objects: ObjectSet, num_worlds: int, drive: DriveConfig, contact: ContactConfig, device,
                hand: HandConfig = HandConfig()) -> Scene:
    """Finalize the model for `num_worlds` worlds on `device`; every world starts with object 0.
    `hand` selects the built-in hand or a user MJCF hand (its palm centre starts at PALM_START)."""
    proto = ModelBuilder()
    SolverMuJoCo.register_custom_attributes(proto)
    hand_cfg = ModelBuilder.ShapeConfig(mu=drive.friction, mu_torsional=contact.torsional_friction,
                                        collision_group=-1, margin=contact.margin, gap=contact.gap, density=HAND_DENSITY)
    obj_cfg = ModelBuilder.ShapeConfig(mu=contact.object_friction, mu_torsional=contact.torsional_friction,
                                       collision_group=1, margin=contact.margin, gap=contact.gap)
    root = wp.transform(HAND_ROOT_POSITION, wp.quat_identity())
    layout = (build_hand(proto, root, drive, hand_cfg) if hand.builtin
              else build_mjcf_hand(proto, hand, PALM_START, drive, hand_cfg))
    hx, hy, hz = TABLE_HALF_EXTENTS
    proto.add_shape_box(-1, xform=wp.transform((0.0, 0.0, TABLE_TOP_Z - hz), wp.quat_identity()), hx=hx, hy=hy, hz=hz,
                        cfg=ModelBuilder.ShapeConfig(mu=contact.object_friction, collision_group=1, gap=contact.gap),
                        label="table")
    obj = proto.add_body(xform=wp.transform((0.0, 0.0, TABLE_TOP_Z + 0.1), wp.quat_identity()), label="object")
    proto.add_body_variants(obj, [_variant(o, obj_cfg, contact.condim) for o in objects.objects],
                            labels=[f"{i}:{o.name}" for i, o in enumerate(objects.objects)])
    scene = ModelBuilder()
    SolverMuJoCo.register_custom_attributes(scene)
    scene.replicate(proto, num_worlds)
    scene.add_ground_plane()
    model = scene.finalize(device=device)
    return Scene(model=model, hand=layout, bodies_per_world=proto.body_count, coords_per_world=proto.joint_coord_count,
                 dofs_per_world=proto.joint_dof_count, object_body=obj,
                 body_names=layout.body_names + list(proto.body_label[len(layout.body_names):]),
                 shapes_per_world=proto.shape_count)
