"""From a family's parts (or an imported mesh) to a finished object: collision pieces, the
watertight visual mesh, normalised to the unit sphere and scaled, validated, with its mass."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import MAX_PIECE_VERTICES, Mesh, check_solid, convex_hull, is_convex, mass_properties, normaliser, union


@dataclass
class ObjectGeometry:
    """One object at its scale, in metres, in its own frame (origin = bounding-box centre)."""
    visual: Mesh
    """The watertight visual mesh."""
    pieces: list[Mesh]
    """Convex collision pieces (outward wound, <= MAX_PIECE_VERTICES vertices each)."""
    mass: dict
    """`geometry.mass_properties` of the visual mesh: volume, mass, com (3,), inertia (3, 3)."""


def _place(mesh: Mesh, centre: np.ndarray, factor: float) -> Mesh:
    return (mesh[0] - centre) * factor, mesh[1]


def finish(visual: Mesh, pieces: list[Mesh], scale: float, density: float, name: str) -> ObjectGeometry:
    """Centre on the visual mesh's bounding-box centre, scale so its farthest vertex lies at
    `scale` metres, validate (watertight, convex pieces, positive mass), and weigh."""
    centre, radius = normaliser(visual[0])
    factor = scale / radius
    visual = _place(visual, centre, factor)
    pieces = [_place(p, centre, factor) for p in pieces]
    check_solid(visual, name)
    for i, p in enumerate(pieces):
        if len(p[0]) > MAX_PIECE_VERTICES:
            raise ValueError(f"{name}: collision piece {i} has {len(p[0])} > {MAX_PIECE_VERTICES} vertices")
        if not is_convex(p):
            raise ValueError(f"{name}: collision piece {i} is not a closed convex outward-wound hull")
    mass = mass_properties(visual, density)
    eig = np.linalg.eigvalsh(mass["inertia"])
    if not (np.isfinite(mass["mass"]) and mass["mass"] > 0 and np.all(np.isfinite(eig)) and eig.min() > 0):
        raise ValueError(f"{name}: mass {mass['mass']:.3g} kg / inertia eigenvalues {eig} not positive")
    return ObjectGeometry(visual=visual, pieces=pieces, mass=mass)


def from_parts(parts: list[np.ndarray], scale: float, density: float, name: str) -> ObjectGeometry:
    """An object whose convex pieces are the hulls of `parts` (point sets) and whose visual
    mesh is their union: the decomposition is exact."""
    pieces = [convex_hull(p) for p in parts]
    return finish(union(pieces), pieces, scale, density, name)
