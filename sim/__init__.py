"""The batched tabletop grasping environment on Newton/Warp."""
