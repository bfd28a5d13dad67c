"""The batched tabletop grasping environment on Newton/Warp.

`from sim import GraspEnv, EnvConfig, ObjectSet, TaskTable, load_object_set` resolves lazily, so
`sim.constants` does not pull in Newton.
"""

import warp as wp

wp.config.log_level = wp.LOG_WARNING  # else Warp prints a line for every kernel module it loads

__all__ = ["GraspEnv", "EnvConfig", "ObjectSet", "TaskTable", "load_object_set"]


def __getattr__(name):
    if name in ("GraspEnv", "EnvConfig"):
        from sim import env

        return getattr(env, name)
    if name in ("ObjectSet", "TaskTable", "load_object_set"):
        from sim import objects

        return getattr(objects, name)
    raise AttributeError(f"module 'sim' has no attribute {name!r}")
