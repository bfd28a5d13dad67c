"""Scene constants shared by the environment, the rest-pose drops and the point clouds.

Values follow the reference implementation (UniDexGrasp/UniDexGrasp++, see
docs/sim.md, "Deviations", for where we differ). Units: metres, seconds, z up.
"""

TABLE_HALF_EXTENTS = (0.5, 0.5, 0.3)
"""The table is a static 1 x 1 x 0.6 m box (the reference's table was a dynamic body: a bug)."""
TABLE_TOP_Z = 0.6
"""Height of the table top above the ground plane."""
TABLE_CENTRE = (0.0, 0.0, TABLE_TOP_Z)
"""Centre of the table top; objects are placed here (x, y) and cameras are relative to it."""
OBJECT_SPAWN_CLEARANCE = 0.1
"""Reference spawn height of the object above the table top (we place it at its rest height)."""
HAND_ROOT_HEIGHT = 0.2
"""Initial palm root height above the table top (the reference's root at z = 0.8)."""
GOAL_HEIGHT = 0.3
"""The goal point lies this far above the table-top centre."""
SUCCESS_RADIUS = 0.05
"""Success: the object centre comes within this distance of the goal point."""
EPISODE_LENGTH = 200
"""Control steps per episode (60 Hz, 3.33 s)."""
CONTROL_DT = 1.0 / 60.0
"""Policy period in seconds."""
CAMERA_EYES = ((0.5, 0.0, 0.05), (-0.5, 0.0, 0.05), (0.0, 0.5, 0.05), (0.0, -0.5, 0.05), (0.0, 0.0, 0.55))
"""The reference's five fixed depth cameras (4 side views, 1 top-down), m, relative to the table-top centre."""
CAMERA_TARGETS = ((0.0, 0.0, 0.05),) * 4 + ((0.01, 0.0, 0.05),)
"""The point each camera looks at, relative to the table-top centre (the reference's top camera looks
1 cm off the vertical, which also keeps its up vector defined)."""
CAMERA_RESOLUTION = 256
"""Pixels per side of every camera image (the reference's 256 x 256)."""
CAMERA_FOV_DEG = 90.0
"""Field of view of every camera, degrees: Isaac Gym's CameraProperties default (the reference sets none)."""
CAMERA_MAX_DEPTH = 1.2
"""m along the optical axis beyond which pixels are dropped (the reference keeps depth > -1.2)."""
CLOUD_CROP_BOX = ((-1.0, 1.0), (-1.0, 1.0), (0.01, 0.7))
"""(min, max) per axis, m, table frame: the reference's crop x, y in (-1, 1), z in (0.61, 1.3) of the world
(the table top at z = 0.6), which drops the table surface."""
POINT_CLOUD_SIZE = 1024
"""Points in the fused scene cloud P_t."""
OBJECT_DENSITY = 500.0
"""kg/m^3, the reference's object density."""
