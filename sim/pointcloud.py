"""The fused scene point cloud P_t: ray casting from the paper's five camera eyes on the device.

Per world, each of the 5 cameras (sim.constants.CAMERA_EYES, relative to the table-top centre) casts
an n x n pinhole grid of rays aimed at the world's region of interest: a sphere around the object
(its bounding radius + `CloudConfig.roi_margin`), so the pixel budget lands on the object and the
fingers around it wherever the object is. Each ray takes the nearest hit among the hand's capsules
and boxes (analytic), the object's visual mesh (`wp.mesh_query_ray` on a BVH, one wp.Mesh per object)
and the table top, so the hand occludes the object and vice versa. Hits below the crop height above
the table, on the table, or missing are dropped; the rest are sampled uniformly without replacement
to 1024 points (repeating points only when fewer than 1024 are visible). Labels: 0 hand, 1 object.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import warp as wp

from newton import GeoType

from sim.constants import CAMERA_EYES, CLOUD_CROP_MIN_Z, POINT_CLOUD_SIZE, TABLE_HALF_EXTENTS, TABLE_TOP_Z

_MISS = 1.0e6


@dataclass(frozen=True)
class CloudConfig:
    """Point-cloud settings."""

    resolution: int = 32
    """Rays per camera side (n x n rays per camera, 5 cameras)."""
    roi_margin: float = 0.1
    """m added to the object's bounding radius for the cameras' region of interest."""
    crop_min_z: float = CLOUD_CROP_MIN_Z
    """m above the table top below which points are dropped."""
    points: int = POINT_CLOUD_SIZE
    """Points per cloud."""
    backend: str = "raycast"
    """"raycast" (the Warp kernel below) or "sensor_camera" (Newton's SensorCamera depth + shape index,
    back-projected; one fixed field of view, the object's convex pieces instead of its visual mesh)."""

    def __post_init__(self):
        if self.backend not in ("raycast", "sensor_camera"):
            raise ValueError(f"CloudConfig.backend must be 'raycast' or 'sensor_camera', got {self.backend!r}")


@wp.func
def _ray_capsule(o: wp.vec3, d: wp.vec3, r: float, h: float) -> float:
    """Nearest t > 0 of the ray o + t d (local frame, |d| = 1) on a capsule along z (radius r, half height h)."""
    best = float(_MISS)
    a = d[0] * d[0] + d[1] * d[1]
    if a > 1.0e-12:
        b = o[0] * d[0] + o[1] * d[1]
        c = o[0] * o[0] + o[1] * o[1] - r * r
        disc = b * b - a * c
        if disc >= 0.0:
            t = (-b - wp.sqrt(disc)) / a
            z = o[2] + t * d[2]
            if t > 0.0 and wp.abs(z) <= h:
                best = t
    for s in range(2):
        cz = h
        if s == 1:
            cz = -h
        oc = o - wp.vec3(0.0, 0.0, cz)
        b = wp.dot(oc, d)
        c = wp.dot(oc, oc) - r * r
        disc = b * b - c
        if disc >= 0.0:
            t = -b - wp.sqrt(disc)
            if t > 0.0 and t < best:
                best = t
    return best


@wp.func
def _ray_box(o: wp.vec3, d: wp.vec3, he: wp.vec3) -> float:
    """Nearest t > 0 of the ray on an axis-aligned box of half extents he (local frame)."""
    tmin = float(-_MISS)
    tmax = float(_MISS)
    for i in range(3):
        if wp.abs(d[i]) < 1.0e-12:
            if wp.abs(o[i]) > he[i]:
                return float(_MISS)
        else:
            t1 = (-he[i] - o[i]) / d[i]
            t2 = (he[i] - o[i]) / d[i]
            tmin = wp.max(tmin, wp.min(t1, t2))
            tmax = wp.min(tmax, wp.max(t1, t2))
    if tmax < tmin or tmax <= 0.0:
        return float(_MISS)
    if tmin > 0.0:
        return tmin
    return float(_MISS)


@wp.func
def _aim_frame(eye: wp.vec3, centre: wp.vec3) -> wp.mat33:
    """Columns: right, up, forward of a camera at `eye` looking at `centre` (z-up world)."""
    fwd = wp.normalize(centre - eye)
    up = wp.vec3(0.0, 0.0, 1.0)
    if wp.abs(fwd[2]) > 0.9:
        up = wp.vec3(1.0, 0.0, 0.0)
    right = wp.normalize(wp.cross(fwd, up))
    up = wp.cross(right, fwd)
    return wp.matrix_from_cols(right, up, fwd)


@wp.kernel
def _shape_frames(body_q: wp.array(dtype=wp.transform), bodies_per_world: int, shape_body: wp.array(dtype=int),
                  shape_xform: wp.array(dtype=wp.transform),
                  # outputs
                  inv_xform: wp.array(dtype=wp.transform, ndim=2), centre: wp.array(dtype=wp.vec3, ndim=2)):
    """World-to-shape transforms and world centres of the hand shapes, per (world, shape)."""
    w, s = wp.tid()
    xf = body_q[w * bodies_per_world + shape_body[s]] * shape_xform[s]
    inv_xform[w, s] = wp.transform_inverse(xf)
    centre[w, s] = wp.transform_get_translation(xf)


@wp.kernel
def _cast(body_q: wp.array(dtype=wp.transform), bodies_per_world: int, object_body: int,
          inv_xform: wp.array(dtype=wp.transform, ndim=2), centre_ws: wp.array(dtype=wp.vec3, ndim=2),
          shape_radius: wp.array(dtype=float), shape_kind: wp.array(dtype=int),
          shape_size: wp.array(dtype=wp.vec3), world_object: wp.array(dtype=wp.int32), mesh_ids: wp.array(dtype=wp.uint64),
          roi_radius: wp.array(dtype=float),
          eyes: wp.array(dtype=wp.vec3), table_top: float, table_half: wp.vec2, crop_z: float, res: int,
          # outputs
          points: wp.array(dtype=wp.vec3, ndim=2), labels: wp.array(dtype=wp.int8, ndim=2)):
    w, cam, pix = wp.tid()
    base = w * bodies_per_world
    obj_xf = body_q[base + object_body]
    eye = eyes[cam]
    centre = wp.transform_get_translation(obj_xf)
    f = _aim_frame(eye, centre)
    right = wp.vec3(f[0, 0], f[1, 0], f[2, 0])
    up = wp.vec3(f[0, 1], f[1, 1], f[2, 1])
    fwd = wp.vec3(f[0, 2], f[1, 2], f[2, 2])
    obj = world_object[w]
    half = wp.min(roi_radius[obj] / wp.length(centre - eye), 0.95)
    tan_half = wp.tan(wp.asin(half))
    u = (2.0 * (float(pix % res) + 0.5) / float(res) - 1.0) * tan_half
    v = (2.0 * (float(pix / res) + 0.5) / float(res) - 1.0) * tan_half
    d = wp.normalize(fwd + u * right + v * up)
    best = float(_MISS)
    label = int(-1)
    # table top (an occluder; its own hits are dropped)
    if d[2] < 0.0:
        t = (table_top - eye[2]) / d[2]
        p = eye + t * d
        if t > 0.0 and wp.abs(p[0]) <= table_half[0] and wp.abs(p[1]) <= table_half[1]:
            best = t
    # hand shapes: bounding-sphere cull, then the exact test in the shape frame
    for s in range(shape_kind.shape[0]):
        oc = centre_ws[w, s] - eye
        tca = wp.dot(oc, d)
        rad = shape_radius[s]
        if tca + rad < 0.0 or tca - rad > best or wp.dot(oc, oc) - tca * tca > rad * rad:
            continue
        inv = inv_xform[w, s]
        lo = wp.transform_point(inv, eye)
        ld = wp.transform_vector(inv, d)
        sz = shape_size[s]
        t = float(_MISS)
        if shape_kind[s] == 0:
            t = _ray_capsule(lo, ld, sz[0], sz[1])
        else:
            t = _ray_box(lo, ld, sz)
        if t < best:
            best = t
            label = 0
    # object mesh
    inv = wp.transform_inverse(obj_xf)
    q = wp.mesh_query_ray(mesh_ids[obj], wp.transform_point(inv, eye), wp.transform_vector(inv, d), best)
    if q.result and q.t < best:
        best = q.t
        label = 1
    p = eye + best * d
    if label < 0 or p[2] < table_top + crop_z:
        label = -1
    points[w, cam * res * res + pix] = p
    labels[w, cam * res * res + pix] = wp.int8(label)


@wp.kernel
def _aim_cameras(body_q: wp.array(dtype=wp.transform), bodies_per_world: int, object_body: int,
                 eyes: wp.array(dtype=wp.vec3),
                 # outputs
                 cam_xf: wp.array(dtype=wp.transformf)):
    """SensorCamera poses (looking along local -z, +y up) of every (world, camera), aimed at the object."""
    w, cam = wp.tid()
    eye = eyes[cam]
    f = _aim_frame(eye, wp.transform_get_translation(body_q[w * bodies_per_world + object_body]))
    rot = wp.matrix_from_cols(wp.vec3(f[0, 0], f[1, 0], f[2, 0]), wp.vec3(f[0, 1], f[1, 1], f[2, 1]),
                              -wp.vec3(f[0, 2], f[1, 2], f[2, 2]))
    cam_xf[w * eyes.shape[0] + cam] = wp.transformf(eye, wp.quat_from_matrix(rot))


@wp.kernel
def _backproject(depth: wp.array3d(dtype=wp.float32), shape_index: wp.array3d(dtype=wp.uint32),
                 cam_xf: wp.array(dtype=wp.transformf), rays: wp.array4d(dtype=wp.vec3f),
                 shape_label: wp.array(dtype=wp.int8), cams: int, table_top: float, crop_z: float,
                 # outputs
                 points: wp.array(dtype=wp.vec3, ndim=2), labels: wp.array(dtype=wp.int8, ndim=2)):
    """World points and labels of SensorCamera pixels (view v = world * cams + camera)."""
    v, y, x = wp.tid()
    h, wd = depth.shape[1], depth.shape[2]
    s = shape_index[v, y, x]
    dist = depth[v, y, x]
    label = int(-1)
    if s < wp.uint32(shape_label.shape[0]) and dist > 0.0:
        label = int(shape_label[int(s)])
    xf = cam_xf[v]
    o = wp.transform_point(xf, rays[y, x, 0, 0])
    p = o + dist * wp.normalize(wp.transform_vector(xf, rays[y, x, 0, 1]))
    if p[2] < table_top + crop_z:
        label = -1
    i = (v % cams) * h * wd + y * wd + x
    points[v / cams, i] = p
    labels[v / cams, i] = wp.int8(label)


class SceneCloud:
    """Point clouds of a GraspEnv's worlds; `compute()` returns ((W, 1024, 3) table frame, (W, 1024) int8)."""

    def __init__(self, env, config: CloudConfig | None = None):
        self.env, self.cfg = env, config or CloudConfig()
        dev = env.wp_device
        m, sc = env.model, env.scene
        S = sc.shapes_per_world
        hand = [s for s in range(S) if m.shape_body.numpy()[s] < sc.object_body and m.shape_body.numpy()[s] >= 0]
        types = m.shape_type.numpy()[hand]
        scale = m.shape_scale.numpy()[hand]
        kinds = np.array([0 if t == int(GeoType.CAPSULE) else 1 for t in types], np.int32)
        bad = [int(t) for t in types if t not in (int(GeoType.CAPSULE), int(GeoType.BOX))]
        if bad:
            raise ValueError(f"point clouds support capsule and box hand shapes only; got shape types {bad}")
        with wp.ScopedDevice(dev):
            self.shape_body = wp.array(m.shape_body.numpy()[hand], dtype=int)
            self.shape_xform = wp.array(m.shape_transform.numpy()[hand], dtype=wp.transform)
            self.shape_kind = wp.array(kinds, dtype=int)
            self.shape_size = wp.array(scale.astype(np.float32), dtype=wp.vec3)
            radius = np.where(kinds == 0, scale[:, 0] + scale[:, 1], np.linalg.norm(scale[:, :3], axis=1))
            self.shape_radius = wp.array(radius.astype(np.float32), dtype=float)
            self.inv_xform = wp.zeros((env.num_worlds, len(hand)), dtype=wp.transform)
            self.centre = wp.zeros((env.num_worlds, len(hand)), dtype=wp.vec3)
            self.meshes = [wp.Mesh(points=wp.array(o.visual[0], dtype=wp.vec3), indices=wp.array(o.visual[1].reshape(-1), dtype=int))
                           for o in env.objects.objects]
            centre = np.array([0.0, 0.0, TABLE_TOP_Z])
            self.eyes = wp.array(np.array(CAMERA_EYES) + centre, dtype=wp.vec3)
        W, n = env.num_worlds, len(CAMERA_EYES) * self.cfg.resolution ** 2
        self.rays = n
        tdev = env.device
        radius = [float(np.linalg.norm(o.visual[0], axis=1).max()) + self.cfg.roi_margin for o in env.objects.objects]
        self.mesh_table = wp.array([mm.id for mm in self.meshes], dtype=wp.uint64, device=dev)
        self.radius_table = wp.array(radius, dtype=float, device=dev)
        self.world_object = torch.zeros(W, dtype=torch.int32, device=tdev)
        self.points = torch.zeros(W, n, 3, device=tdev)
        self.labels = torch.zeros(W, n, dtype=torch.int8, device=tdev)
        self._wp = [wp.from_torch(self.world_object), wp.from_torch(self.points, dtype=wp.vec3),
                    wp.from_torch(self.labels, dtype=wp.int8)]
        self.generator = torch.Generator(device=tdev).manual_seed(env.cfg.seed + 1)
        if self.cfg.backend == "sensor_camera":
            self._init_camera(radius)

    def _init_camera(self, radius: list[float]):
        from newton.sensors import SensorCamera

        env, res, C = self.env, self.cfg.resolution, len(CAMERA_EYES)
        m, sc = env.model, env.scene
        body = m.shape_body.numpy()
        local = np.where(body >= 0, body % sc.bodies_per_world, -1)
        label = np.where(local == sc.object_body, 1, np.where((local >= 0) & (local < sc.object_body), 0, -1))
        with wp.ScopedDevice(env.wp_device):
            self.camera = SensorCamera(m, load_textures=False)
            fov = 2.0 * np.arcsin(min(max(radius) / 0.5, 0.95))   # the nominal eye distance is 0.5 m
            self.cam_rays = SensorCamera.compute_camera_rays_pinhole(res, res, camera_fov=float(fov))
            self.cam_xf = wp.zeros(env.num_worlds * C, dtype=wp.transformf)
            self.views = wp.array(np.repeat(np.arange(env.num_worlds), C).astype(np.int32), dtype=wp.int32)
            self.depth = self.camera.allocate_image_depth(env.num_worlds * C, res, res)
            self.shape_index = self.camera.allocate_image_shape_index(env.num_worlds * C, res, res)
            self.shape_label = wp.array(label.astype(np.int8), dtype=wp.int8)

    def _render(self):
        env = self.env
        state, res = env.states[0], self.cfg.resolution
        wp.launch(_aim_cameras, dim=(env.num_worlds, len(CAMERA_EYES)), device=env.wp_device,
                  inputs=[state.body_q, env.scene.bodies_per_world, env.scene.object_body, self.eyes], outputs=[self.cam_xf])
        env.model.bvh_refit_shapes(state)
        self.camera.update(state, self.cam_xf, self.cam_rays, depth_image=self.depth, shape_index_image=self.shape_index,
                           world_indices=self.views)
        wp.launch(_backproject, dim=(env.num_worlds * len(CAMERA_EYES), res, res), device=env.wp_device,
                  inputs=[self.depth, self.shape_index, self.cam_xf, self.cam_rays, self.shape_label, len(CAMERA_EYES),
                          TABLE_TOP_Z, self.cfg.crop_min_z], outputs=[self._wp[1], self._wp[2]])

    def cast(self) -> tuple[torch.Tensor, torch.Tensor]:
        """All ray hits (W, rays, 3) world frame and labels (W, rays) int8 (-1 = dropped)."""
        env = self.env
        if self.cfg.backend == "sensor_camera":
            with wp.ScopedDevice(env.wp_device):
                self._render()
            return self.points, self.labels
        self.world_object.copy_(env.task_object[env.task_id])
        hx, hy, _ = TABLE_HALF_EXTENTS
        res = self.cfg.resolution
        body_q, B = env.states[0].body_q, env.scene.bodies_per_world
        wp.launch(_shape_frames, dim=self.inv_xform.shape, device=env.wp_device,
                  inputs=[body_q, B, self.shape_body, self.shape_xform], outputs=[self.inv_xform, self.centre])
        wp.launch(_cast, dim=(env.num_worlds, len(CAMERA_EYES), res * res), device=env.wp_device,
                  inputs=[body_q, B, env.scene.object_body, self.inv_xform, self.centre, self.shape_radius, self.shape_kind, self.shape_size, self._wp[0], self.mesh_table, self.radius_table, self.eyes,
                          TABLE_TOP_Z, wp.vec2(hx, hy), self.cfg.crop_min_z, res],
                  outputs=[self._wp[1], self._wp[2]])
        return self.points, self.labels

    def compute(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(W, N, 3) points in the table frame and (W, N) int8 labels, N = CloudConfig.points."""
        pts, lab = self.cast()
        N = self.cfg.points
        valid = lab >= 0
        keys = torch.rand(lab.shape, device=lab.device, generator=self.generator) + (~valid).float() * 2.0
        idx = torch.topk(keys, N, dim=1, largest=False, sorted=True).indices
        n_valid = valid.sum(1, keepdim=True).clamp(min=1)
        j = torch.arange(N, device=lab.device)[None] % n_valid
        idx = torch.gather(idx, 1, j)
        out = torch.gather(pts, 1, idx[..., None].expand(-1, -1, 3)) - self.env.table_centre
        labels = torch.gather(lab, 1, idx).clamp(min=0)
        return out, labels
