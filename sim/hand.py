"""The built-in five-finger hand: Shadow Hand kinematics at human dimensions, built in code (a user
MJCF hand is `sim.hand_mjcf`'s).

Hand frame (the palm link's frame at zero joint angles): x points from the wrist along the fingers,
y towards the thumb, z out of the back of the hand, so the palm (grasping side) faces -z. Every link
frame is parallel to the hand frame at zero angles; joint axes below are written in that frame.

`JOINTS` is the one table of dimensions and limits. A row is one joint with one or two DoFs (a
two-DoF row is a knuckle: a D6 joint with two angular axes). Each DoF is (Shadow name, axis,
lower, upper) in radians. `coupled` DoFs (the distal J1 joints of the four fingers) carry no
actuator: a Newton mimic constraint (MuJoCo joint equality) keeps them equal to the PIP (J2),
as the Shadow Hand's J1/J2 tendon does. That leaves 18 finger actuators + 6 root = 24.

The root is a D6 joint (3 slides + 3 Euler hinges) driven by position servos; the environment
moves its targets by a bounded delta per control step (see `sim.env`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from newton import JointTargetMode, ModelBuilder

from sim.layout import ROOT_DOFS

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Dof:
    name: str
    axis: Vec3
    lower: float
    upper: float
    coupled_to: str | None = None
    """Shadow name of the DoF this one follows 1:1 (no actuator of its own)."""


@dataclass(frozen=True)
class Link:
    """A capsule segment from the joint origin along `direction` (unit, hand frame)."""

    name: str
    parent: str
    origin: Vec3
    """Joint origin in the hand frame at zero angles [m]."""
    direction: Vec3
    length: float
    radius: float
    dofs: tuple[Dof, ...]


_D = math.radians
_THUMB_DIR = (0.4226183, 0.9063078, 0.0)   # 65 deg from the fingers, in the palm plane
_THUMB_FLEX = (-0.9063078, 0.4226183, 0.0)   # z x thumb direction: positive flexes towards the palm
_X, _FLEX, _ABD = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
_LF_J5_AXIS = (0.8191520, 0.5735764, 0.0)   # Shadow LFJ5 axis (55 deg from the finger axis)

PALM_HALF_EXTENTS = (0.0475, 0.042, 0.0115)
"""Palm box half extents [m] (x along the fingers, y across, z thickness); box centre at x = 0.0475."""
HAND_DENSITY = 1000.0
"""Hand link density [kg/m^3] (human tissue); masses and inertias follow from the shapes. The links are
gravity compensated, so mass only sets the dynamics, not a load on the drives."""


def _finger(p: str, knuckle: Vec3, lengths: tuple[float, float, float], radius: float, parent: str) -> list[Link]:
    """Index/middle/ring/little finger: knuckle J4 (abduction) + J3 (MCP), PIP J2, DIP J1 = J2."""
    P = p.upper()
    x, y, z = knuckle
    l0, l1, l2 = lengths
    return [
        Link(f"{p}proximal", parent, knuckle, _X, l0, radius,
             (Dof(f"{P}J4", _ABD, _D(-20), _D(20)), Dof(f"{P}J3", _FLEX, _D(-15), _D(90)))),
        Link(f"{p}middle", f"{p}proximal", (x + l0, y, z), _X, l1, radius,
             (Dof(f"{P}J2", _FLEX, 0.0, _D(90)),)),
        Link(f"{p}distal", f"{p}middle", (x + l0 + l1, y, z), _X, l2, radius,
             (Dof(f"{P}J1", _FLEX, 0.0, _D(90), coupled_to=f"{P}J2"),)),
    ]


def _thumb() -> list[Link]:
    """Thumb: base THJ5 (rotation under the palm) + THJ4, THJ3 + THJ2 at the proximal end, THJ1."""
    b = (0.005, 0.030, -0.012)
    l0, l1, l2 = 0.038, 0.032, 0.0275
    d = np.array(_THUMB_DIR)
    m = tuple(float(v) for v in np.array(b) + l0 * d)
    t = tuple(float(v) for v in np.array(b) + (l0 + l1) * d)
    return [
        Link("thproximal", "palm", b, _THUMB_DIR, l0, 0.011,
             (Dof("THJ5", (-1.0, 0.0, 0.0), _D(-60), _D(60)), Dof("THJ4", _THUMB_FLEX, 0.0, _D(70)))),
        Link("thmiddle", "thproximal", m, _THUMB_DIR, l1, 0.010,
             (Dof("THJ3", _THUMB_FLEX, _D(-12), _D(12)), Dof("THJ2", (0.0, 0.0, -1.0), _D(-40), _D(40)))),
        Link("thdistal", "thmiddle", t, _THUMB_DIR, l2, 0.009,
             (Dof("THJ1", _THUMB_FLEX, _D(-15), _D(90)),)),
    ]


JOINTS: tuple[Link, ...] = (
    *_finger("ff", (0.095, 0.033, 0.0), (0.045, 0.025, 0.026), 0.0095, "palm"),
    *_finger("mf", (0.099, 0.011, 0.0), (0.045, 0.025, 0.026), 0.0095, "palm"),
    *_finger("rf", (0.095, -0.011, 0.0), (0.045, 0.025, 0.026), 0.0095, "palm"),
    Link("lfmetacarpal", "palm", (0.020, -0.022, 0.0), (0.9857, -0.1685, 0.0), 0.0676, 0.009,
         (Dof("LFJ5", _LF_J5_AXIS, 0.0, _D(45)),)),
    *_finger("lf", (0.0866, -0.033, 0.0), (0.038, 0.022, 0.024), 0.009, "lfmetacarpal"),
    *_thumb(),
)
"""The hand's links and joints, Shadow Hand order (FF, MF, RF, LF, TH); lengths are a human hand's."""

FINGERTIP_LINKS = ("ffdistal", "mfdistal", "rfdistal", "lfdistal", "thdistal")
"""Distal links whose tips feed the reward, the observations and the contact sensors."""
TIP_OFFSET = 0.02
"""Tip point = distal link origin + TIP_OFFSET along the link (the reference's 0.02 m)."""
PALM_POINT = (0.08, 0.0, -0.02)
"""Palm-centre point in the hand frame (the reference's +0.08 along the fingers, 0.02 palm-side)."""

POWER_GRASP_DEG = {"FFJ3": 60, "FFJ2": 60, "MFJ3": 60, "MFJ2": 60, "RFJ3": 60, "RFJ2": 60, "LFJ3": 60, "LFJ2": 60,
                   "THJ5": 60, "THJ4": 70}
"""A closed power grasp of the built-in hand [deg] (J1 follows J2; the rest at 0): scripted grasps' target."""
ROOT_LINEAR_LIMITS = ((-0.35, 0.35), (-0.35, 0.35), (-0.25, 0.35))
"""Root slide limits [m] about the initial root position, x/y/z."""
ROOT_ANGULAR_LIMITS = ((-_D(100), _D(100)), (-_D(100), _D(100)), (-math.pi, math.pi))
"""Root Euler hinge limits [rad] about the initial orientation."""


@dataclass(frozen=True)
class DriveConfig:
    """Servo gains of the hand (SolverMuJoCo position actuators)."""

    root_linear_ke: float = 4000.0
    """Root slide stiffness [N/m]."""
    root_linear_kd: float = 200.0
    """Root slide damping [N s/m]."""
    root_linear_effort: float = 300.0
    """Root slide force limit [N]."""
    root_angular_ke: float = 60.0
    """Root hinge stiffness [N m/rad]. At 300 the light hand's rotation servo rang at the 1/240 s
    substep and the swinging hand flung objects at up to 30 m/s: 14 % of them off the table within
    190 steps of drifting random actions, against 0 % at 60 (`python scripts/probe_ejection.py`)."""
    root_angular_kd: float = 6.0
    """Root hinge damping [N m s/rad] (scaled with sqrt(ke) from 15 at 300)."""
    root_angular_effort: float = 60.0
    """Root hinge torque limit [N m]."""
    finger_ke: float = 20.0
    """Finger joint stiffness [N m/rad] (what the Isaac Lab Shadow port needed under Newton)."""
    finger_kd: float = 1.0
    """Finger joint damping [N m s/rad]."""
    finger_effort: float = 3.0
    """Finger joint torque limit [N m]."""
    armature: float = 1e-3
    """Finger joint armature [kg m^2]."""
    hold_ke: float = 60.0
    """Stiffness of the servos holding an MJCF hand's unmapped joints at rest [N m/rad or N/m]: the root
    rotation's, as a held wrist carries the hand's contact loads like the root does."""
    hold_kd: float = 6.0
    """Damping of the holding servos [N m s/rad or N s/m]."""
    hold_effort: float = 60.0
    """Torque (force) limit of the holding servos [N m or N]."""
    friction: float = 1.0
    """Hand shape friction coefficient."""


@dataclass
class HandLayout:
    """Indices of one hand inside a single-world builder, the same in every world."""

    dof_names: list[str]
    """All hand DoF names in joint_q order (6 root + finger DoFs)."""
    actuated: np.ndarray
    """(24,) int: joint_q coordinate of each action channel (root x,y,z,rx,ry,rz, then fingers)."""
    lower: np.ndarray
    """(24,) lower limit of each action channel [m or rad] (root: relative to the initial pose)."""
    upper: np.ndarray
    """(24,) upper limit of each action channel."""
    coord_count: int
    """Hand joint coordinates (the object's free joint follows)."""
    body_names: list[str]
    """Hand link labels in body order."""
    palm_body: int
    tip_bodies: list[int]
    tip_offsets: np.ndarray
    """(5, 3) tip offset in each distal link's frame [m]."""
    observed: np.ndarray
    """Hand-local joint_q coordinates of the finger DoFs the observations report (the actuated ones and
    those that follow them; an MJCF hand's held joints are left out), joint order."""
    grasp_pose_deg: dict[str, float]
    """A closed power grasp, finger DoF name -> degrees (others at 0): the scripted grasps' target."""
    palm_point: np.ndarray = field(default_factory=lambda: np.array(PALM_POINT))
    """(3,) palm-centre point in the palm link's frame [m]."""


def _dof(axis: Vec3, lo: float, hi: float, ke: float, kd: float, effort: float, arm: float,
         actuated: bool = True) -> ModelBuilder.JointDofConfig:
    mode = JointTargetMode.POSITION if actuated else JointTargetMode.NONE
    return ModelBuilder.JointDofConfig(axis=axis, limit_lower=lo, limit_upper=hi, target_ke=ke if actuated else 0.0,
                                       target_kd=kd if actuated else 0.0, armature=arm, effort_limit=effort,
                                       actuator_mode=mode)


def root_dofs(drive: DriveConfig) -> tuple[list, list]:
    """The root D6 joint's 3 linear and 3 angular servo DoFs."""
    axes = ((1, 0, 0), (0, 1, 0), (0, 0, 1))
    lin = [_dof(a, lo, hi, drive.root_linear_ke, drive.root_linear_kd, drive.root_linear_effort, 0.0)
           for a, (lo, hi) in zip(axes, ROOT_LINEAR_LIMITS)]
    ang = [_dof(a, lo, hi, drive.root_angular_ke, drive.root_angular_kd, drive.root_angular_effort, 0.0)
           for a, (lo, hi) in zip(axes, ROOT_ANGULAR_LIMITS)]
    return lin, ang


def root_limits() -> tuple[list[float], list[float]]:
    """Lower and upper limits of the root channels (x, y, z, rx, ry, rz) about the initial pose."""
    lim = ROOT_LINEAR_LIMITS + ROOT_ANGULAR_LIMITS
    return [l for l, _ in lim], [h for _, h in lim]


def build_hand(b: ModelBuilder, root: wp.transform, drive: DriveConfig, shape_cfg: ModelBuilder.ShapeConfig) -> HandLayout:
    """Add the procedural hand to builder `b` with its wrist at `root` (world frame); returns its layout."""
    gc = {"mujoco:gravcomp": 1.0}
    body0, coord0 = b.body_count, b.joint_coord_count
    palm = b.add_link(xform=root, label="palm", custom_attributes=gc)
    hx, hy, hz = PALM_HALF_EXTENTS
    b.add_shape_box(palm, xform=wp.transform((hx, 0.0, 0.0), wp.quat_identity()), hx=hx, hy=hy, hz=hz, cfg=shape_cfg)
    lin, ang = root_dofs(drive)
    joints = [b.add_joint_d6(-1, palm, parent_xform=root, linear_axes=lin, angular_axes=ang, label="root")]
    links = {"palm": (palm, (0.0, 0.0, 0.0))}
    joint_of_dof: dict[str, int] = {}
    names = ["root_x", "root_y", "root_z", "root_rx", "root_ry", "root_rz"]
    for row in JOINTS:
        parent, parent_origin = links[row.parent]
        rel = tuple(o - p for o, p in zip(row.origin, parent_origin))
        xf = wp.transform_multiply(root, wp.transform(row.origin, wp.quat_identity()))
        link = b.add_link(xform=xf, label=row.name, custom_attributes=gc)
        d = np.array(row.direction)
        half = row.length / 2
        q = wp.quat_between_vectors(wp.vec3(0.0, 0.0, 1.0), wp.vec3(*d))
        b.add_shape_capsule(link, xform=wp.transform(tuple(d * half), q), radius=row.radius, half_height=half, cfg=shape_cfg)
        dofs = [_dof(f.axis, f.lower, f.upper, drive.finger_ke, drive.finger_kd, drive.finger_effort, drive.armature,
                     actuated=f.coupled_to is None) for f in row.dofs]
        pxf = wp.transform(rel, wp.quat_identity())
        if len(dofs) == 1:
            j = b.add_joint_revolute(parent, link, axis=dofs[0], parent_xform=pxf, label=row.dofs[0].name)
        else:
            j = b.add_joint_d6(parent, link, angular_axes=dofs, parent_xform=pxf, label=row.name + "_knuckle")
        joints.append(j)
        for f in row.dofs:
            joint_of_dof[f.name] = j
            names.append(f.name)
        links[row.name] = (link, row.origin)
    for row in JOINTS:
        for f in row.dofs:
            if f.coupled_to:
                b.set_joint_mimic(joint_of_dof[f.name], joint_of_dof[f.coupled_to], coeffs=(0.0, 1.0))
    b.add_articulation(joints, label="hand")
    all_dofs = [f for row in JOINTS for f in row.dofs]
    act = list(range(ROOT_DOFS)) + [ROOT_DOFS + k for k, f in enumerate(all_dofs) if f.coupled_to is None]
    lo, hi = root_limits()
    lo += [f.lower for f in all_dofs if f.coupled_to is None]
    hi += [f.upper for f in all_dofs if f.coupled_to is None]
    tip_offsets = np.array([np.array(next(r.direction for r in JOINTS if r.name == n)) * TIP_OFFSET for n in FINGERTIP_LINKS])
    return HandLayout(
        dof_names=names, actuated=np.array(act) + coord0, lower=np.array(lo), upper=np.array(hi),
        coord_count=b.joint_coord_count - coord0, body_names=["palm"] + [r.name for r in JOINTS],
        palm_body=palm - body0, tip_bodies=[links[n][0] - body0 for n in FINGERTIP_LINKS], tip_offsets=tip_offsets,
        observed=np.arange(ROOT_DOFS, ROOT_DOFS + len(all_dofs)), grasp_pose_deg=dict(POWER_GRASP_DEG))
