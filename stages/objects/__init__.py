"""Object datasets: procedural families, mesh import and repair, convex decomposition, and the
dataset artifact format."""
