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
"""The paper's five depth cameras, relative to the table-top centre."""
CAMERA_TARGET = (0.0, 0.0, 0.05)
"""All cameras look at this point, relative to the table-top centre."""
POINT_CLOUD_SIZE = 1024
"""Points in the fused scene cloud P_t."""
CLOUD_CROP_MIN_Z = 0.01
"""Points lower than this above the table top are cropped (removes the table surface)."""
OBJECT_DENSITY = 500.0
"""kg/m^3, the reference's object density."""
