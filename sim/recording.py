"""Body and shape descriptions of one world for recorded episodes (docs/design.md, Recorded episodes)."""

from __future__ import annotations

import numpy as np

from newton import GeoType

from sim.hand_shapes import shape_triangles

_TYPES = {int(GeoType.CAPSULE): "capsule", int(GeoType.BOX): "box", int(GeoType.SPHERE): "sphere",
          int(GeoType.CONVEX_MESH): "mesh", int(GeoType.MESH): "mesh", int(GeoType.CYLINDER): "mesh",
          int(GeoType.ELLIPSOID): "mesh"}


def describe_bodies(env, world: int) -> list[dict]:
    """`[{"body": name, "shapes": [{"type", "size", "xform", "vertices"?, "faces"?}]}]` for every body of
    `world` (hand links, then the object with its current variant's pieces), shapes in body frames.
    Capsule size = [radius, half_height] (along local z); box size = half extents; sphere = [radius]."""
    m, sc = env.model, env.scene
    B = sc.bodies_per_world
    body_of = m.shape_body.numpy()
    types, scale, xf = m.shape_type.numpy(), m.shape_scale.numpy(), m.shape_transform.numpy()
    flags = m.shape_flags.numpy()
    out = []
    obj = env.objects.objects[int(env.task_object[env.task_id[world]])]
    for b in range(B):
        gb = world * B + b
        shapes = []
        if b == sc.object_body:
            for v, f in obj.pieces:
                shapes.append({"type": "mesh", "size": [1.0, 1.0, 1.0], "xform": [0, 0, 0, 0, 0, 0, 1],
                               "vertices": v.tolist(), "faces": f.tolist()})
        else:
            for s in np.nonzero(body_of == gb)[0]:
                kind = _TYPES.get(int(types[s]))
                if kind is None or flags[s] == 0:
                    continue
                size = {"capsule": scale[s][:2], "box": scale[s], "sphere": scale[s][:1]}.get(kind, np.ones(3))
                shape = {"type": kind, "size": [float(x) for x in size], "xform": [float(x) for x in xf[s]]}
                if kind == "mesh":        # an MJCF hand's meshes, cylinders, ellipsoids, in the shape frame
                    v, f = shape_triangles(int(types[s]), scale[s].astype(np.float64), m.shape_source[s])
                    shape.update(vertices=v.tolist(), faces=np.asarray(f).tolist())
                shapes.append(shape)
        out.append({"body": sc.body_names[b], "shapes": shapes})
    return out
