"""The fused scene point cloud P_t: the paper's five fixed depth cameras, on the device.

The cameras never depend on the object: eyes `sim.constants.CAMERA_EYES` looking at
`CAMERA_TARGETS` (relative to the table-top centre), a square pinhole image of
`CloudConfig.resolution` pixels a side with a `CloudConfig.fov_deg` field of view, depth up to
`CloudConfig.max_depth` along the optical axis, and the crop box `CLOUD_CROP_BOX` (table frame).
Each pixel's ray takes the nearest hit among the hand's collision shapes (`sim.hand_shapes`:
capsules and boxes analytic, meshes on a BVH), the object's visual mesh (`wp.mesh_query_ray` on a
BVH, one wp.Mesh per object) and the table top, so the hand occludes the object and vice versa. A
pixel is valid when its hit is on the hand or the object, inside the crop box and within the depth
range; table hits and misses are not. One thread per image row casts only the pixels whose rays can
meet a sphere bounding the hand and the object.

The cloud is `CloudConfig.points` of the valid pixels drawn uniformly without replacement (a valid
pixel is repeated only when fewer are valid). A world with no valid pixel at all (everything out of
view) gets points at 0 labelled `INVALID`: labels are 0 hand, 1 object, -1 no point, and the vision
backbone masks out the -1 points. Sampling needs no per-pixel buffer: a first pass counts each
world's valid pixels, a second keeps each valid pixel with probability 2 N / count (all when fewer)
under a random key, and the N smallest keys are the sample.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
import warp as wp

from sim.constants import (CAMERA_EYES, CAMERA_FOV_DEG, CAMERA_MAX_DEPTH, CAMERA_RESOLUTION, CAMERA_TARGETS,
                           CLOUD_CROP_BOX, POINT_CLOUD_SIZE, TABLE_CENTRE, TABLE_HALF_EXTENTS, TABLE_TOP_Z)
from sim.hand_shapes import MISS as _MISS
from sim.hand_shapes import HandShapes, ray_shape

HAND, OBJECT, INVALID = 0, 1, -1
"""Point labels: a hand point, an object point, no point (the world had no valid pixel; its xyz is 0)."""
_OVERSAMPLE = 2
"""The second pass keeps about this many times `points` valid pixels per world."""
_KEY_RANGE = 1 << 30
"""Random keys are drawn from [0, _KEY_RANGE); the pixel index breaks ties (key * 2^32 + ray)."""


@dataclass(frozen=True)
class CloudConfig:
    """Point-cloud settings; the defaults are the reference's cameras (docs/sim.md, Point clouds)."""

    resolution: int = CAMERA_RESOLUTION
    """Pixels per image side (resolution^2 rays per camera, 5 cameras)."""
    fov_deg: float = CAMERA_FOV_DEG
    """Field of view of every camera, degrees (horizontal = vertical: square images)."""
    max_depth: float = CAMERA_MAX_DEPTH
    """m along each camera's optical axis beyond which hits are dropped."""
    points: int = POINT_CLOUD_SIZE
    """Points per cloud."""
    backend: str = "raycast"
    """"raycast" (the Warp kernel below) or "sensor_camera" (Newton's SensorCamera depth + shape index,
    back-projected; the object's convex pieces instead of its visual mesh)."""

    def __post_init__(self):
        if self.backend not in ("raycast", "sensor_camera"):
            raise ValueError(f"CloudConfig.backend must be 'raycast' or 'sensor_camera', got {self.backend!r}")
        if self.resolution < 1 or not 0.0 < self.fov_deg <= 170.0 or self.max_depth <= 0.0 or self.points < 1:
            raise ValueError(f"CloudConfig needs resolution >= 1, 0 < fov_deg <= 170, max_depth > 0 and points >= 1; "
                             f"got {self}")


@dataclass(frozen=True)
class Cameras:
    """The fixed pinhole cameras, world frame: pixel (row y, column x) of camera c looks along
    normalize(forward + u right + v up), u = (2 (x + 0.5) / n - 1) tan_half, v = (1 - 2 (y + 0.5) / n)
    tan_half; ray index = c n^2 + y n + x."""

    eyes: np.ndarray
    """(C, 3) camera centres, m."""
    frames: np.ndarray
    """(C, 3, 3) columns right, up, forward (unit, world axes)."""
    tan_half: float
    """tan(fov / 2)."""
    resolution: int
    """n, pixels per image side."""
    crop: np.ndarray
    """(3, 2) table-frame box (min, max) per axis that valid points lie in, m."""
    max_depth: float
    """m along the optical axis."""

    @classmethod
    def fixed(cls, cfg: CloudConfig) -> Cameras:
        """The paper's cameras for `cfg`'s resolution, field of view and depth range."""
        centre = np.asarray(TABLE_CENTRE)
        eyes = np.asarray(CAMERA_EYES, float) + centre
        frames = np.stack([_look_at(e, np.asarray(t) + centre) for e, t in zip(eyes, CAMERA_TARGETS)])
        return cls(eyes, frames, math.tan(math.radians(cfg.fov_deg) / 2.0), cfg.resolution,
                   np.asarray(CLOUD_CROP_BOX, float), cfg.max_depth)


def _look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(3, 3) columns right, up, forward of a camera at `eye` looking at `target` (z-up world)."""
    fwd = (target - eye) / np.linalg.norm(target - eye)
    ref = np.array([1.0, 0.0, 0.0]) if abs(fwd[2]) > 0.9 else np.array([0.0, 0.0, 1.0])
    right = np.cross(fwd, ref)
    right /= np.linalg.norm(right)
    return np.stack([right, np.cross(right, fwd), fwd], axis=1)


@wp.func
def _misses_sphere(eye: wp.vec3, d: wp.vec3, centre: wp.vec3, r: float, t_max: float) -> bool:
    """Whether the ray eye + t d (|d| = 1, 0 < t < t_max) surely misses the sphere (centre, r)."""
    oc = centre - eye
    tca = wp.dot(oc, d)
    return tca + r < 0.0 or tca - r > t_max or wp.dot(oc, oc) - tca * tca > r * r


@wp.func
def _keep(p: wp.vec3, label: int, eye: wp.vec3, fwd: wp.vec3, crop_lo: wp.vec3, crop_hi: wp.vec3,
          max_depth: float) -> int:
    """`label` if the hit p (world) is on the hand or object, inside the crop box and within the depth range, else -1."""
    q = p - wp.vec3(0.0, 0.0, TABLE_TOP_Z)
    if label < 0 or wp.dot(p - eye, fwd) > max_depth:
        return -1
    for i in range(3):
        if q[i] <= crop_lo[i] or q[i] >= crop_hi[i]:
            return -1
    return label


@wp.func
def _draw(mode: int, seed: int, w: int, ray: int, count: wp.array(dtype=wp.int32), quota: float) -> wp.int64:
    """Second pass (mode 1): the pixel's random key, or -1 when it is not offered (kept with prob. quota / count)."""
    if mode == 0:
        return wp.int64(0)
    state = wp.rand_init(seed, w)
    state = wp.rand_init(wp.randi(state), ray)
    r = wp.randi(state, 0, _KEY_RANGE)
    if float(r) * float(count[w]) >= quota * float(_KEY_RANGE):
        return wp.int64(-1)
    return wp.int64(r) * wp.int64(4294967296) + wp.int64(ray)


@wp.func
def _offer(mode: int, w: int, key: wp.int64, p: wp.vec3, label: int, count: wp.array(dtype=wp.int32),
           kept: wp.array(dtype=wp.int32), points: wp.array(dtype=wp.vec3, ndim=2),
           labels: wp.array(dtype=wp.int8, ndim=2), keys: wp.array(dtype=wp.int64, ndim=2)):
    """Count a valid pixel (mode 0) or store it with its key in the world's candidate slots (mode 1)."""
    if label < 0:
        return
    if mode == 0:
        wp.atomic_add(count, w, 1)
        return
    slot = wp.atomic_add(kept, w, 1)
    if slot < keys.shape[1]:
        points[w, slot] = p - wp.vec3(0.0, 0.0, TABLE_TOP_Z)
        labels[w, slot] = wp.int8(label)
        keys[w, slot] = key


@wp.kernel
def _frames(body_q: wp.array(dtype=wp.transform), bodies_per_world: int, object_body: int,
            shape_body: wp.array(dtype=int), shape_xform: wp.array(dtype=wp.transform),
            shape_radius: wp.array(dtype=float), world_object: wp.array(dtype=wp.int32),
            object_radius: wp.array(dtype=float),
            # outputs
            inv_xform: wp.array(dtype=wp.transform, ndim=2), centre: wp.array(dtype=wp.vec3, ndim=2),
            bound: wp.array(dtype=wp.vec4)):
    """Per world: world-to-shape transforms and centres of the hand shapes, and a sphere (centre, radius)
    bounding the hand and the object (a ray that misses it sees neither)."""
    w = wp.tid()
    base = w * bodies_per_world
    o = wp.transform_get_translation(body_q[base + object_body])
    ro = object_radius[world_object[w]]
    lo = o - wp.vec3(ro, ro, ro)
    hi = o + wp.vec3(ro, ro, ro)
    for s in range(shape_body.shape[0]):
        xf = body_q[base + shape_body[s]] * shape_xform[s]
        inv_xform[w, s] = wp.transform_inverse(xf)
        c = wp.transform_get_translation(xf)
        centre[w, s] = c
        r = shape_radius[s]
        lo = wp.min(lo, c - wp.vec3(r, r, r))
        hi = wp.max(hi, c + wp.vec3(r, r, r))
    mid = 0.5 * (lo + hi)
    rad = wp.length(o - mid) + ro
    for s in range(shape_body.shape[0]):
        rad = wp.max(rad, wp.length(centre[w, s] - mid) + shape_radius[s])
    bound[w] = wp.vec4(mid[0], mid[1], mid[2], rad)


@wp.func
def _span(a: float, z: float, r: float, tan_half: float, res: int, flip: float) -> tuple[int, int]:
    """Pixel index range [lo, hi] along one image axis whose rays can meet a sphere at camera coordinates
    (a along that axis, z forward) of radius r: the exact extent of a / z over the sphere, which is that of
    its disk in the (a, z) plane (empty: lo > hi). `flip` -1 for rows (row 0 on top)."""
    rho = wp.sqrt(a * a + z * z)
    if z + r <= 0.0:
        return 1, 0
    if rho <= r:
        return 0, res - 1
    phi = wp.atan2(a, z)
    dlt = wp.asin(r / rho)
    lo_ang = wp.max(phi - dlt, -1.5)
    hi_ang = wp.min(phi + dlt, 1.5)
    if lo_ang >= hi_ang:
        return 1, 0
    lo = (flip * wp.tan(lo_ang) / tan_half + 1.0) * 0.5 * float(res) - 0.5
    hi = (flip * wp.tan(hi_ang) / tan_half + 1.0) * 0.5 * float(res) - 0.5
    if phi - dlt <= -1.5:
        lo = -flip * float(_MISS)
    if phi + dlt >= 1.5:
        hi = flip * float(_MISS)
    first = wp.max(int(wp.floor(wp.max(wp.min(lo, hi), -1.0))), 0)
    last = wp.min(int(wp.ceil(wp.min(wp.max(lo, hi), float(res)))), res - 1)
    return first, last


@wp.func
def _trace(eye: wp.vec3, d: wp.vec3, w: int, obj_xf: wp.transform, mesh: wp.uint64,
           inv_xform: wp.array(dtype=wp.transform, ndim=2), centre_ws: wp.array(dtype=wp.vec3, ndim=2),
           shape_radius: wp.array(dtype=float), shape_kind: wp.array(dtype=int), shape_size: wp.array(dtype=wp.vec3),
           shape_mesh: wp.array(dtype=wp.uint64), table_half: wp.vec2) -> tuple[wp.vec3, int]:
    """Nearest hit of the ray eye + t d (|d| = 1) among table top, hand shapes and object mesh: the point
    and its label (0 hand, 1 object, -1 table or nothing)."""
    best = float(_MISS)
    label = int(-1)
    # table top (an occluder; its own hits are dropped)
    if d[2] < 0.0:
        t = (TABLE_TOP_Z - eye[2]) / d[2]
        p = eye + t * d
        if t > 0.0 and wp.abs(p[0]) <= table_half[0] and wp.abs(p[1]) <= table_half[1]:
            best = t
    # hand shapes: bounding-sphere cull, then the exact test in the shape frame
    for s in range(shape_kind.shape[0]):
        if _misses_sphere(eye, d, centre_ws[w, s], shape_radius[s], best):
            continue
        inv = inv_xform[w, s]
        lo = wp.transform_point(inv, eye)
        ld = wp.transform_vector(inv, d)
        t = ray_shape(shape_kind[s], shape_size[s], shape_mesh[s], lo, ld, best)
        if t < best:
            best = t
            label = 0
    inv = wp.transform_inverse(obj_xf)
    q = wp.mesh_query_ray(mesh, wp.transform_point(inv, eye), wp.transform_vector(inv, d), best)
    if q.result and q.t < best:
        best = q.t
        label = 1
    return eye + best * d, label


@wp.kernel
def _cast(mode: int, seed: int, quota: float, body_q: wp.array(dtype=wp.transform), bodies_per_world: int,
          object_body: int, inv_xform: wp.array(dtype=wp.transform, ndim=2), centre_ws: wp.array(dtype=wp.vec3, ndim=2),
          bound: wp.array(dtype=wp.vec4), shape_radius: wp.array(dtype=float), shape_kind: wp.array(dtype=int),
          shape_size: wp.array(dtype=wp.vec3), shape_mesh: wp.array(dtype=wp.uint64), world_object: wp.array(dtype=wp.int32),
          mesh_ids: wp.array(dtype=wp.uint64), eyes: wp.array(dtype=wp.vec3), cam_frames: wp.array(dtype=wp.mat33),
          tan_half: float, res: int,
          max_depth: float, crop_lo: wp.vec3, crop_hi: wp.vec3, table_half: wp.vec2,
          count: wp.array(dtype=wp.int32),
          # outputs
          kept: wp.array(dtype=wp.int32), points: wp.array(dtype=wp.vec3, ndim=2),
          labels: wp.array(dtype=wp.int8, ndim=2), keys: wp.array(dtype=wp.int64, ndim=2)):
    """One image row per thread (world, camera, row y), over the pixels whose rays can meet the world's
    bounding sphere (the others see neither hand nor object): pass `mode` 0 counts valid pixels, 1
    offers the drawn ones."""
    w, cam, y = wp.tid()
    eye = eyes[cam]
    f = cam_frames[cam]
    right = wp.vec3(f[0, 0], f[1, 0], f[2, 0])
    up = wp.vec3(f[0, 1], f[1, 1], f[2, 1])
    fwd = wp.vec3(f[0, 2], f[1, 2], f[2, 2])
    b = bound[w]
    centre = wp.vec3(b[0], b[1], b[2])
    rel = centre - eye
    y0, y1 = _span(wp.dot(rel, up), wp.dot(rel, fwd), b[3], tan_half, res, -1.0)
    if y < y0 or y > y1:
        return
    x0, x1 = _span(wp.dot(rel, right), wp.dot(rel, fwd), b[3], tan_half, res, 1.0)
    obj_xf = body_q[w * bodies_per_world + object_body]
    mesh = mesh_ids[world_object[w]]
    v = (1.0 - 2.0 * (float(y) + 0.5) / float(res)) * tan_half
    for x in range(x0, x1 + 1):
        u = (2.0 * (float(x) + 0.5) / float(res) - 1.0) * tan_half
        d = wp.normalize(fwd + u * right + v * up)
        if _misses_sphere(eye, d, centre, b[3], float(_MISS)):
            continue
        key = _draw(mode, seed, w, (cam * res + y) * res + x, count, quota)
        if key < wp.int64(0):
            continue
        p, label = _trace(eye, d, w, obj_xf, mesh, inv_xform, centre_ws, shape_radius, shape_kind, shape_size,
                          shape_mesh, table_half)
        _offer(mode, w, key, p, _keep(p, label, eye, fwd, crop_lo, crop_hi, max_depth), count, kept, points,
               labels, keys)


@wp.kernel
def _backproject(mode: int, seed: int, quota: float, depth: wp.array3d(dtype=wp.float32),
                 shape_index: wp.array3d(dtype=wp.uint32), cam_xf: wp.array(dtype=wp.transformf),
                 rays: wp.array4d(dtype=wp.vec3f), shape_label: wp.array(dtype=wp.int8), cams: int,
                 max_depth: float, crop_lo: wp.vec3, crop_hi: wp.vec3, count: wp.array(dtype=wp.int32),
                 # outputs
                 kept: wp.array(dtype=wp.int32), points: wp.array(dtype=wp.vec3, ndim=2),
                 labels: wp.array(dtype=wp.int8, ndim=2), keys: wp.array(dtype=wp.int64, ndim=2)):
    """SensorCamera pixels (view v = world * cams + camera) through the same two passes as `_cast`."""
    v, y, x = wp.tid()
    h, wd = depth.shape[1], depth.shape[2]
    w = v / cams
    key = _draw(mode, seed, w, (v % cams) * h * wd + y * wd + x, count, quota)
    if key < wp.int64(0):
        return
    s = shape_index[v, y, x]
    dist = depth[v, y, x]
    label = int(-1)
    if s < wp.uint32(shape_label.shape[0]) and dist > 0.0:
        label = int(shape_label[int(s)])
    xf = cam_xf[v]
    eye = wp.transform_point(xf, rays[y, x, 0, 0])
    p = eye + dist * wp.normalize(wp.transform_vector(xf, rays[y, x, 0, 1]))
    fwd = wp.transform_vector(xf, wp.vec3(0.0, 0.0, -1.0))
    _offer(mode, w, key, p, _keep(p, label, eye, fwd, crop_lo, crop_hi, max_depth), count, kept, points, labels, keys)


class SceneCloud:
    """Point clouds of a batch of worlds seen by the fixed cameras (`cameras`).

    Inputs are explicit: the scene layout (`sim.scene.Scene`: model, bodies and shapes per world, the
    object body), the objects' visual meshes, and per call the state and each world's object index.
    After a call, `ray` (W, N) int64 names the pixel (camera * resolution^2 + row * resolution +
    column) each point came from (-1: no point), for checks and visualisation.
    """

    def __init__(self, scene, meshes: Sequence[tuple[np.ndarray, np.ndarray]], num_worlds: int,
                 config: CloudConfig | None = None, seed: int = 0):
        self.cfg = config or CloudConfig()
        self.cameras = Cameras.fixed(self.cfg)
        self.scene, self.num_worlds = scene, num_worlds
        m = scene.model
        self.wp_device = m.device
        self.device = torch.device(wp.device_to_torch(m.device))
        body = m.shape_body.numpy()[:scene.shapes_per_world]
        hand = np.flatnonzero((body >= 0) & (body < scene.object_body))
        self.hand_shapes = HandShapes.from_model(m, list(hand), self.wp_device)
        cams = self.cameras
        W, N, K = num_worlds, self.cfg.points, 2 * _OVERSAMPLE * self.cfg.points
        with wp.ScopedDevice(self.wp_device):
            self.inv_xform = wp.zeros((W, len(hand)), dtype=wp.transform)
            self.centre = wp.zeros((W, len(hand)), dtype=wp.vec3)
            self.bound = wp.zeros(W, dtype=wp.vec4)
            self.meshes = [wp.Mesh(points=wp.array(v, dtype=wp.vec3), indices=wp.array(f.reshape(-1), dtype=int))
                           for v, f in meshes]
            self.mesh_table = wp.array([mm.id for mm in self.meshes], dtype=wp.uint64)
            self.object_radius = wp.array([float(np.linalg.norm(v, axis=1).max()) for v, _ in meshes], dtype=float)
            self.eyes = wp.array(cams.eyes.astype(np.float32), dtype=wp.vec3)
            self.cam_frames = wp.array(cams.frames.astype(np.float32), dtype=wp.mat33)
        dev = self.device
        self.world_object = torch.zeros(W, dtype=torch.int32, device=dev)
        self.count = torch.zeros(W, dtype=torch.int32, device=dev)
        self.kept = torch.zeros(W, dtype=torch.int32, device=dev)
        self.points = torch.zeros(W, K, 3, device=dev)
        self.labels = torch.zeros(W, K, dtype=torch.int8, device=dev)
        self.keys = torch.zeros(W, K, dtype=torch.int64, device=dev)
        self._wp = {"world_object": wp.from_torch(self.world_object), "count": wp.from_torch(self.count),
                    "kept": wp.from_torch(self.kept), "points": wp.from_torch(self.points, dtype=wp.vec3),
                    "labels": wp.from_torch(self.labels, dtype=wp.int8), "keys": wp.from_torch(self.keys)}
        self.rng = np.random.default_rng(seed)
        self.ray = torch.full((W, N), -1, dtype=torch.int64, device=dev)
        if self.cfg.backend == "sensor_camera":
            self._init_camera()

    def _init_camera(self):
        from newton.sensors import SensorCamera

        sc, res, C = self.scene, self.cfg.resolution, len(CAMERA_EYES)
        m = sc.model
        body = m.shape_body.numpy()
        local = np.where(body >= 0, body % sc.bodies_per_world, -1)
        label = np.where(local == sc.object_body, 1, np.where((local >= 0) & (local < sc.object_body), 0, -1))
        f = self.cameras.frames
        xf = [wp.transformf(wp.vec3f(*e), wp.quat_from_matrix(wp.mat33f(*np.stack([r[:, 0], r[:, 1], -r[:, 2]], 1).ravel())))
              for e, r in zip(self.cameras.eyes, f)]
        with wp.ScopedDevice(self.wp_device):
            self.camera = SensorCamera(m, load_textures=False)
            self.cam_rays = SensorCamera.compute_camera_rays_pinhole(res, res, camera_fov=math.radians(self.cfg.fov_deg))
            self.cam_xf = wp.array(xf * self.num_worlds, dtype=wp.transformf)
            self.views = wp.array(np.repeat(np.arange(self.num_worlds), C).astype(np.int32), dtype=wp.int32)
            self.depth = self.camera.allocate_image_depth(self.num_worlds * C, res, res)
            self.shape_index = self.camera.allocate_image_shape_index(self.num_worlds * C, res, res)
            self.shape_label = wp.array(label.astype(np.int8), dtype=wp.int8)

    def _passes(self, state) -> None:
        """Run the backend's count and offer passes into the candidate slots."""
        cfg, cams, res, C, b = self.cfg, self.cameras, self.cfg.resolution, len(CAMERA_EYES), self._wp
        lo, hi = wp.vec3(*cams.crop[:, 0]), wp.vec3(*cams.crop[:, 1])
        seed, quota = int(self.rng.integers(2**31)), float(_OVERSAMPLE * cfg.points)
        outs = [b["kept"], b["points"], b["labels"], b["keys"]]
        if cfg.backend == "sensor_camera":
            self.scene.model.bvh_refit_shapes(state)
            self.camera.update(state, self.cam_xf, self.cam_rays, depth_image=self.depth,
                               shape_index_image=self.shape_index, world_indices=self.views)
            for mode in (0, 1):
                wp.launch(_backproject, dim=(self.num_worlds * C, res, res),
                          inputs=[mode, seed, quota, self.depth, self.shape_index, self.cam_xf, self.cam_rays,
                                  self.shape_label, C, cams.max_depth, lo, hi, b["count"]], outputs=outs)
            return
        sc = self.scene
        wp.launch(_frames, dim=self.num_worlds,
                  inputs=[state.body_q, sc.bodies_per_world, sc.object_body, self.hand_shapes.body,
                          self.hand_shapes.xform, self.hand_shapes.radius, b["world_object"], self.object_radius],
                  outputs=[self.inv_xform, self.centre, self.bound])
        hx, hy, _ = TABLE_HALF_EXTENTS
        for mode in (0, 1):
            wp.launch(_cast, dim=(self.num_worlds, C, res),
                      inputs=[mode, seed, quota, state.body_q, sc.bodies_per_world, sc.object_body, self.inv_xform,
                              self.centre, self.bound, self.hand_shapes.radius, self.hand_shapes.kind,
                              self.hand_shapes.size, self.hand_shapes.mesh, b["world_object"], self.mesh_table, self.eyes, self.cam_frames, cams.tan_half, res,
                              cams.max_depth, lo, hi, wp.vec2(hx, hy), b["count"]], outputs=outs)

    def compute(self, state, world_object: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The cloud of `state` (reads its body_q) with world w holding object `world_object[w]` (W,):
        points (W, N, 3) float32 in the table frame [m] and labels (W, N) int8 (0 hand, 1 object,
        -1 `INVALID`: no point, xyz 0), N = CloudConfig.points."""
        self.world_object.copy_(world_object)
        self.count.zero_()
        self.kept.zero_()
        self.labels.fill_(INVALID)
        self.keys.fill_(torch.iinfo(torch.int64).max)
        with wp.ScopedDevice(self.wp_device):
            self._passes(state)
        N = self.cfg.points
        keys, idx = torch.topk(self.keys, N, dim=1, largest=False, sorted=True)
        n_valid = (self.labels >= 0).sum(1, keepdim=True).clamp(min=1)
        j = torch.arange(N, device=self.device)[None] % n_valid
        idx, keys = torch.gather(idx, 1, j), torch.gather(keys, 1, j)
        labels = torch.gather(self.labels, 1, idx)
        valid = labels >= 0
        points = torch.gather(self.points, 1, idx[..., None].expand(-1, -1, 3)) * valid[..., None]
        self.ray.copy_(torch.where(valid, keys & 0xFFFFFFFF, -1))
        return points, labels
