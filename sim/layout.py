"""The action and state layout every hand shares: the one place the counts and slices are named.

Actions (W, NUM_ACTIONS): channels ROOT (x, y, z, rx, ry, rz of the 6-DoF root) then FINGERS (the
18 finger actuators in Shadow order FF, MF, RF, LF, TH; the thumb's THUMB_ACTIONS come last).
Per world, `joint_q` holds the hand's coordinates first and the object's free joint last:
OBJECT_POS (3) then OBJECT_QUAT (4, xyzw). No Newton import here, so algorithms can use the counts.
"""

from __future__ import annotations

ROOT_DOFS = 6
"""Root servo DoFs: 3 slides + 3 Euler hinges."""
FINGER_ACTIONS = 18
"""Finger action channels (FF/MF/RF J4-J2, LF J5-J2, TH J5-J1; the J1 of four fingers follow J2)."""
NUM_ACTIONS = ROOT_DOFS + FINGER_ACTIONS
"""Action size of every grasp env (24)."""
NUM_FINGERTIPS = 5
"""Fingertip bodies, FF, MF, RF, LF, TH: tip points, tip states, tip contact sensors."""
FINGER_DOFS = 22
"""Finger DoFs the `robot` observation reports for the built-in and the Shadow hands: the 18 actuated
and the 4 coupled J1 (another MJCF hand reports its own count)."""
THUMB_ACTIONS = 5
"""The thumb's finger channels, the last of FINGERS."""

ROOT = slice(0, ROOT_DOFS)
"""Root channels of an action, of `joint_q` and of the joint targets (the root D6 comes first)."""
ROOT_LINEAR = slice(0, 3)
"""Root translation channels (x, y, z)."""
ROOT_Z = 2
"""The root's upward channel (a_z of the lift reward)."""
FINGERS = slice(ROOT_DOFS, NUM_ACTIONS)
"""Finger channels of an action."""
THUMB = slice(FINGER_ACTIONS - THUMB_ACTIONS, FINGER_ACTIONS)
"""The thumb's channels within the finger channels."""

OBJECT_COORDS = 7
"""The object's free-joint coordinates at the end of each world's joint_q: position 3, quaternion 4."""
OBJECT_POS = slice(-OBJECT_COORDS, -4)
"""The object's position in a world's joint_q row."""
OBJECT_Z = -5
"""The object's height coordinate in a world's joint_q row."""
OBJECT_QUAT = slice(-4, None)
"""The object's orientation (xyzw) in a world's joint_q row."""
