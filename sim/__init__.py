"""The batched tabletop grasping environment on Newton/Warp.

Import from the modules (`from sim.env import GraspEnv`, `from sim.objects import ObjectSet`): this
file re-exports nothing, so a stage importing `sim.constants` depends on that file alone, not on
the whole environment (workflow/sources.py follows every import a package's `__init__` makes).
"""

import warp as wp

wp.config.log_level = wp.LOG_WARNING  # else Warp prints a line for every kernel module it loads
