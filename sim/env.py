"""GraspEnv: the batched tabletop grasp-and-lift environment (see docs/design.md, Environment).

One Newton model holds every world; the physics step (collision + SolverMuJoCo substeps) is captured
in a CUDA graph on GPU. Everything per step is torch or Warp on the device, through zero-copy views of
the Newton state; there is no per-world Python loop and no host synchronisation in `step()`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch
import warp as wp

import mujoco_warp
import newton
from newton.sensors import SensorContact
from newton.solvers import SolverMuJoCo

from sim.constants import CONTROL_DT, EPISODE_LENGTH, GOAL_HEIGHT, TABLE_TOP_Z
from sim.hand import DriveConfig
from sim.hand_mjcf import HandConfig
from sim.layout import (FINGER_ACTIONS, FINGERS, NUM_ACTIONS, NUM_FINGERTIPS, OBJECT_POS, OBJECT_QUAT, OBJECT_Z, ROOT,
                        ROOT_Z)
from sim.objects import ObjectSet, TaskTable
from sim.observations import object_obs, points_on_bodies, robot_obs
from sim.pointcloud import CloudConfig
from sim.reward import RewardConfig, reward_terms, total_reward
from sim.scene import ContactConfig, build_scene
from sim.solver import mujoco_solver
from sim.transforms import quat_mul, yaw_quat


@dataclass
class EnvConfig:
    """GraspEnv settings."""

    num_worlds: int = 16
    """Parallel worlds."""
    device: str | None = None
    """Warp/torch device ("cpu", "cuda", "cuda:1"); None picks CUDA when available."""
    point_cloud: bool = False
    """Compute the `point_cloud` / `point_label` observation groups."""
    episode_length: int = EPISODE_LENGTH
    """Control steps per episode (60 Hz)."""
    substeps: int = 4
    """Physics substeps per control step (even: keeps the state double-buffer graph-stable)."""
    collide_every_substep: bool = True
    """Run collision detection before every substep (else once per control step)."""
    solver_iterations: int = 30
    """SolverMuJoCo (Newton) iterations."""
    ls_iterations: int = 15
    """SolverMuJoCo line-search iterations."""
    impratio: float = 10.0
    """Friction-to-normal impedance ratio (10 held objects in the notes' probe; 1 dropped them)."""
    njmax: int = 300
    """Constraint rows per world."""
    nconmax: int = 80
    """MuJoCo contacts per world."""
    contacts_per_world: int = 96
    """Newton collision-pipeline contact capacity per world."""
    root_step: float = 0.01
    """Largest root translation-target change per control step [m] (action 1 = 0.6 m/s)."""
    root_rot_step: float = 0.05
    """Largest root rotation-target change per control step [rad] (action 1 = 3 rad/s)."""
    root_lead: int = 3
    """The root target stays within this many steps' travel of the current root pose."""
    stagger_first_episode: bool = False
    """Start the first episodes at random progress (the reference's random_time) to spread resets."""
    stagger_period: int = 8
    """Staggered starts are multiples of this many steps, so timeouts come in batches every
    stagger_period steps: each batch's object swap re-derives the solver's model constants for all
    worlds (notify_model_changed costs about a third of a physics step), paid once per batch."""
    seed: int = 0
    """Task sampling seed."""
    hand: HandConfig = field(default_factory=HandConfig)
    """The hand: the built-in Shadow-kinematics hand (default) or a user MJCF hand with its mapping."""
    drive: DriveConfig = field(default_factory=DriveConfig)
    """Hand servo gains."""
    contact: ContactConfig = field(default_factory=ContactConfig)
    """Contact materials."""
    reward: RewardConfig = field(default_factory=RewardConfig)
    """Reward terms and scales."""
    cloud: CloudConfig = field(default_factory=CloudConfig)
    """Point-cloud settings (used when point_cloud is True)."""

    def __post_init__(self):
        if self.substeps < 2 or self.substeps % 2:
            raise ValueError(f"EnvConfig.substeps must be even and >= 2, got {self.substeps}")
        if self.num_worlds < 1:
            raise ValueError(f"EnvConfig.num_worlds must be >= 1, got {self.num_worlds}")
        if self.stagger_period < 1:
            raise ValueError(f"EnvConfig.stagger_period must be >= 1, got {self.stagger_period}")


CAPACITY_OVERFLOW_BITS = ~int(mujoco_warp.OverflowType.ITERATIONS | mujoco_warp.OverflowType.LS_ITERATIONS)
"""The bits of SolverMuJoCo's per-world overflow mask that mean dropped contacts or constraint rows
(every bit but the solver's and line search's iteration limits, which only mean "not converged")."""


@wp.kernel
def _accumulate_overflow(per_world: wp.array(dtype=wp.int32), bits: int,
                         # outputs
                         acc: wp.array(dtype=wp.int32)):
    w = wp.tid()
    if (per_world[w] & bits) != 0:
        wp.atomic_add(acc, 0, 1)


class _HostClock:
    """The host's mirror of the per-world episode clock `progress`, so that step() knows without
    waiting for the device whether any world times out this step (only then does it draw tasks, swap
    objects and build `final_obs`).

    It counts one per step and re-reads the device clock `lag` steps late through a ring of copies
    (pinned memory written asynchronously, one event each, on CUDA), which picks up the worlds the
    device restarted on its own (non-finite resets). Waiting for a copy `lag` steps old never waits
    for the current step's work; within those steps a restarted world's old timeout may still be
    predicted, which only costs a swap that swaps nothing.
    """

    def __init__(self, num_worlds: int, episode_length: int, device: torch.device, lag: int):
        self.length, self.lag = episode_length, lag
        pinned = device.type == "cuda"
        self._copies = [torch.zeros(num_worlds, dtype=torch.long, pin_memory=pinned) for _ in range(lag + 1)]
        self._events = [torch.cuda.Event() if pinned else None for _ in range(lag + 1)]
        self.set(np.zeros(num_worlds, np.int64))

    def set(self, clock: np.ndarray) -> None:
        """Start from a known clock (W,) (after a reset): earlier device copies no longer apply."""
        self.clock = np.asarray(clock, np.int64).copy()
        self._queued = 0

    def tick(self) -> np.ndarray:
        """Advance one step; returns the bool mask (W,) of the worlds timing out now (their clock restarts)."""
        self.clock += 1
        out = self.clock >= self.length
        self.clock[out] = 0
        return out

    def observe(self, progress: torch.Tensor) -> None:
        """Queue a copy of the device clock after this step's resets; fold in the one `lag` steps old."""
        n = self.lag + 1
        self._copies[self._queued % n].copy_(progress, non_blocking=True)
        if self._events[0] is not None:
            self._events[self._queued % n].record()
        self._queued += 1
        if self._queued > self.lag:
            old = (self._queued - 1 - self.lag) % n
            if self._events[old] is not None:
                self._events[old].synchronize()
            self.clock = (self._copies[old].numpy() + self.lag) % self.length


CLOCK_LAG_CUDA = 4
"""Steps by which the host's episode clock re-reads the device's on CUDA (on CPU it reads it at once)."""


def _on_env_stream(method):
    """Run a public method with torch on Warp's stream of the env's device (CUDA), ordered after the
    caller's stream and before the caller's later work, without a host synchronisation."""

    def wrapped(self, *args, **kwargs):
        if not self.wp_device.is_cuda:
            return method(self, *args, **kwargs)
        caller = torch.cuda.current_stream(self.device)
        self._torch_stream.wait_stream(caller)
        with torch.cuda.stream(self._torch_stream):
            out = method(self, *args, **kwargs)
        caller.wait_stream(self._torch_stream)
        return out

    wrapped.__doc__, wrapped.__name__ = method.__doc__, method.__name__
    return wrapped


class GraspEnv:
    """Batched grasp-and-lift environment; see docs/design.md for the interface."""

    def __init__(self, config: EnvConfig, objects: ObjectSet, tasks: TaskTable):
        self.cfg = config
        if config.device is None:
            config.device = "cuda" if wp.is_cuda_available() else "cpu"
        self.wp_device = wp.get_device(config.device)
        self.device = torch.device(wp.device_to_torch(self.wp_device))
        if self.wp_device.is_cuda:
            self._torch_stream = wp.stream_to_torch(self.wp_device.stream)
        if int(tasks.object_index.max()) >= len(objects) or int(tasks.object_index.min()) < 0:
            raise ValueError(f"TaskTable.object_index must lie in [0, {len(objects)}) for this ObjectSet")
        self.objects, self.tasks = objects, tasks
        self.num_worlds = self.num_envs = config.num_worlds  # num_envs: the algorithms' VecEnv name
        self.num_actions = NUM_ACTIONS
        with wp.ScopedDevice(self.wp_device):
            self._build()
        self._init_torch(tasks)
        wp.synchronize_device(self.wp_device)
        self._clock = _HostClock(self.num_worlds, config.episode_length, self.device,
                                 CLOCK_LAG_CUDA if self.wp_device.is_cuda else 0)
        self._graph = None
        self._cloud = None
        if config.point_cloud:
            from sim.pointcloud import SceneCloud

            self._cloud = SceneCloud(self.scene, [o.visual for o in objects.objects], self.num_worlds, config.cloud,
                                     seed=config.seed + 1)
        self.reset()

    # ---------------------------------------------------------------- construction
    def _build(self):
        c = self.cfg
        sc = self.scene = build_scene(self.objects, self.num_worlds, c.drive, c.contact, self.wp_device, c.hand)
        m = self.model = sc.model
        self.solver = mujoco_solver(m, iterations=c.solver_iterations, ls_iterations=c.ls_iterations, njmax=c.njmax,
                                    nconmax=c.nconmax, impratio=c.impratio)
        self.pipe = newton.CollisionPipeline(m, rigid_contact_max=c.contacts_per_world * self.num_worlds)
        self.contacts = self.pipe.contacts()
        B = sc.bodies_per_world
        tips = [w * B + t for w in range(self.num_worlds) for t in sc.hand.tip_bodies]
        self.tip_sensor = SensorContact(m, sensing_bodies=tips, request_contact_attributes=False)
        kinds = set(self.tip_sensor.solver_observable_kinds) | {SolverMuJoCo.ObservableKind.OVERFLOW}
        self.observables = self.solver.observables(kinds, contacts=self.contacts)
        self.states = [m.state(), m.state()]
        self.control = m.control()
        self.dt = CONTROL_DT / c.substeps
        self._overflow = wp.zeros(1, dtype=wp.int32)
        self._world_mask = wp.zeros(self.num_worlds + 1, dtype=wp.bool)
        self._object_bodies = wp.array(np.arange(self.num_worlds) * B + sc.object_body, dtype=wp.int32)
        self._variants = wp.zeros(self.num_worlds, dtype=wp.int32)
        self._art_world = wp.to_torch(m.articulation_world).long()

    def _init_torch(self, tasks: TaskTable):
        sc, W, dev = self.scene, self.num_worlds, self.device
        s0 = self.states[0]
        C, D, B = sc.coords_per_world, sc.dofs_per_world, sc.bodies_per_world
        self.joint_q = wp.to_torch(s0.joint_q).view(W, C)
        self.joint_qd = wp.to_torch(s0.joint_qd).view(W, D)
        self.body_q = wp.to_torch(s0.body_q).view(W, B, 7)
        self.body_qd = wp.to_torch(s0.body_qd).view(W, B, 6)
        self.target = wp.to_torch(self.control.joint_target_q).view(W, C)
        self.tip_force = wp.to_torch(self.tip_sensor.total_force).view(W, NUM_FINGERTIPS, 3)
        h = sc.hand
        t = lambda a, dt=torch.float32: torch.as_tensor(np.asarray(a), dtype=dt, device=dev)
        self.act_idx = t(h.actuated, torch.long)
        self.act_lower, self.act_upper = t(h.lower), t(h.upper)
        finger = h.observed
        self.finger_coords = t(finger, torch.long)
        self.finger_lower = t(self.model.joint_limit_lower.numpy()[:D][finger])
        self.finger_upper = t(self.model.joint_limit_upper.numpy()[:D][finger])
        self.finger_ke = t(self.model.joint_target_ke.numpy()[:D][finger])
        self.finger_kd = t(self.model.joint_target_kd.numpy()[:D][finger])
        self.finger_effort = t(self.model.joint_effort_limit.numpy()[:D][finger])
        self.default_q = t(self.model.joint_q.numpy()[:C])
        self.root_q0 = self.default_q[ROOT].clone()
        step = [self.cfg.root_step] * 3 + [self.cfg.root_rot_step] * 3
        self.root_step = t(step)
        self.tip_bodies = t(h.tip_bodies, torch.long)
        self.tip_offsets = t(h.tip_offsets)
        self.palm_body = h.palm_body
        self.palm_point = t(h.palm_point)
        self.table_centre = t([0.0, 0.0, TABLE_TOP_Z])
        self.goal = t([0.0, 0.0, GOAL_HEIGHT])      # table frame
        self.task_object = t(tasks.object_index, torch.long)
        # Every task holds the same object: after the first full reset no world needs a swap, which
        # saves select_body_variants + notify_model_changed on every timeout step (curriculum level 0).
        self._one_object = len(np.unique(tasks.object_index)) == 1
        self._object_selected = False
        self.task_quat = t(tasks.rest_quat)
        self.task_z = t(tasks.rest_z)
        self.task_yaw = t(tasks.yaw)
        self.task_geometry = t(tasks.geometry)
        self.task_weights = torch.ones(len(tasks), device=dev)
        self.generator = torch.Generator(device=dev).manual_seed(self.cfg.seed)
        self.task_id = torch.zeros(W, dtype=torch.long, device=dev)
        self.progress = torch.zeros(W, dtype=torch.long, device=dev)
        self.success = torch.zeros(W, dtype=torch.bool, device=dev)
        self.prev_action = torch.zeros(W, NUM_ACTIONS, device=dev)
        self.nonfinite_resets = torch.zeros((), dtype=torch.long, device=dev)
        self.overflow = wp.to_torch(self._overflow)
        self._world_mask_t = wp.to_torch(self._world_mask)
        self._variants_t = wp.to_torch(self._variants)
        self._all = torch.ones(W, dtype=torch.bool, device=dev)

    # ---------------------------------------------------------------- public API
    @_on_env_stream
    def set_task_weights(self, weights) -> None:
        """Sampling weights (num_tasks,) for future resets; 0 = never. At least one must be positive."""
        w = torch.as_tensor(weights, dtype=torch.float32, device=self.device).flatten()
        if w.shape != (len(self.tasks),) or not torch.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
            raise ValueError(f"task weights must be {len(self.tasks)} finite non-negative values with a positive sum")
        self.task_weights = w

    @_on_env_stream
    def reset(self, task_ids: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Reset every world and return the first observations. Tasks are drawn by the weights, or given
        per world by `task_ids` (W,) (evaluation of chosen tasks)."""
        self._reset_worlds(self._all, new_task=self._all, any_new=True, task_ids=task_ids)
        self._object_selected = True
        clock = np.zeros(self.num_worlds, np.int64)
        if self.cfg.stagger_first_episode:
            k = self.cfg.stagger_period
            slots = max(self.cfg.episode_length // k, 1)
            clock = np.random.default_rng(self.cfg.seed).integers(0, slots, self.num_worlds) * k
        self._clock.set(clock)
        self.progress.copy_(torch.from_numpy(clock))
        return self._observe()

    @_on_env_stream
    def step(self, actions: torch.Tensor):
        """Apply actions (W, 24) in (-1, 1), advance 1/60 s; returns obs, reward (W,), done (W,), info.
        On steps where some world times out, info["final_obs"] holds every world's observation before
        the resets (the s' that PPO bootstraps a timed-out world from; zeros for non-finite worlds)."""
        a = torch.nan_to_num(torch.as_tensor(actions, device=self.device, dtype=torch.float32), 0.0).clamp(-1.0, 1.0)
        self._apply_actions(a)
        self._simulate()
        self.prev_action.copy_(a)
        self.progress += 1
        any_timeout = bool(self._clock.tick().any())
        terms = self.compute_reward_terms(a)
        obj_pos = self.body_q[:, self.scene.object_body, :3] - self.table_centre
        reward = total_reward(self.cfg.reward, terms)
        finite = (torch.isfinite(self.joint_q).all(1) & torch.isfinite(self.joint_qd).all(1) & torch.isfinite(reward)
                  & torch.isfinite(self.body_qd).flatten(1).all(1) & torch.isfinite(self.tip_force).flatten(1).all(1))
        reached = (obj_pos - self.goal).norm(dim=-1) <= self.cfg.reward.success_radius
        self.success |= reached & finite
        timeout = self.progress >= self.cfg.episode_length
        done = timeout | ~finite
        info = {f"reward/{k}": torch.where(finite, v, torch.zeros_like(v)) for k, v in terms.items()}
        info.update(success=self.success.clone(), episode_done=done, episode_success=self.success & done,
                    time_outs=timeout & finite,
                    contact_overflow=self.overflow[0].float() / (self.num_worlds * self.cfg.substeps))
        reward = torch.where(finite, reward, torch.zeros_like(reward))
        self.nonfinite_resets += (~finite).sum()
        info["nonfinite_resets"] = self.nonfinite_resets.clone()
        if any_timeout:
            info["final_obs"] = self._final_obs(finite)
        self._reset_worlds(done, new_task=timeout, any_new=any_timeout)
        self._clock.observe(self.progress)
        return self._observe(), reward, done, info

    # ---------------------------------------------------------------- internals
    def _apply_actions(self, a: torch.Tensor):
        root_q = self.joint_q[:, ROOT]
        lead = self.root_step * self.cfg.root_lead
        root_t = self.target[:, ROOT] + a[:, ROOT] * self.root_step
        root_t = torch.minimum(torch.maximum(root_t, root_q - lead), root_q + lead)
        root_t = torch.minimum(torch.maximum(root_t, self.root_q0 + self.act_lower[ROOT]), self.root_q0 + self.act_upper[ROOT])
        lo, hi = self.act_lower[FINGERS], self.act_upper[FINGERS]
        fingers = lo + 0.5 * (a[:, FINGERS] + 1.0) * (hi - lo)
        self.target[:, ROOT] = root_t
        self.target[:, self.act_idx[FINGERS]] = fingers

    def _physics(self):
        s = self.states
        self._overflow.zero_()
        for i in range(self.cfg.substeps):
            if i == 0 or self.cfg.collide_every_substep:
                self.pipe.collide(s[0], self.contacts)
            s[0].clear_forces()
            self.solver.step(s[0], s[1], self.control, self.contacts, self.dt, observables=self.observables)
            wp.launch(_accumulate_overflow, dim=self.num_worlds, inputs=[self.observables.overflow, CAPACITY_OVERFLOW_BITS],
                      outputs=[self._overflow])
            s[0], s[1] = s[1], s[0]

    def _simulate(self):
        with wp.ScopedDevice(self.wp_device):
            if not self.wp_device.is_cuda:
                self._physics()
            elif self._graph is None:
                self._physics()            # warm-up: compiles kernels and allocates lazy buffers
                with wp.ScopedCapture() as cap:
                    self._physics()        # recorded, not run
                self._graph = cap.graph
            else:
                wp.capture_launch(self._graph)
            self.tip_sensor.update(self.states[0], self.contacts, observables=self.observables)

    def _state(self) -> dict[str, torch.Tensor]:
        bq = self.body_q.clone()
        bq[..., :3] -= self.table_centre
        palm = bq[:, self.palm_body]
        tips = bq[:, self.tip_bodies]
        return {
            "body_q": bq,
            "obj_pos": bq[:, self.scene.object_body, :3],
            "palm_pos": points_on_bodies(palm[:, None], self.palm_point[None])[:, 0],
            "tip_pos": points_on_bodies(tips, self.tip_offsets),
        }

    def _final_obs(self, finite: torch.Tensor) -> dict[str, torch.Tensor]:
        """The observation before this step's resets, zeroed in the worlds that went non-finite (W,)."""
        return {k: torch.where(finite.view(-1, *[1] * (v.dim() - 1)), v, torch.zeros_like(v))
                for k, v in self._observe().items()}

    def _observe(self) -> dict[str, torch.Tensor]:
        st = self._state()
        bq, bqd = st["body_q"], self.body_qd
        q = self.joint_q[:, self.finger_coords]
        qd = self.joint_qd[:, self.finger_coords]
        tq = self.target[:, self.finger_coords]
        force = (self.finger_ke * (tq - q) - self.finger_kd * qd).clamp(-self.finger_effort, self.finger_effort)
        tip_q = torch.cat([st["tip_pos"], bq[:, self.tip_bodies, 3:]], -1)
        palm_q = bq[:, self.palm_body]
        obs = {
            "robot": robot_obs(q, qd, self.finger_lower, self.finger_upper, force, tip_q, bqd[:, self.tip_bodies],
                               self.tip_force, st["palm_pos"], palm_q[:, 3:], self.prev_action),
            "object": object_obs(bq[:, self.scene.object_body], bqd[:, self.scene.object_body]),
            "geometry": self.task_geometry[self.task_id],
            "task_id": self.task_id.clone(),
        }
        if self._cloud is not None:
            obs["point_cloud"], obs["point_label"] = self._cloud.compute(self.states[0], self.task_object[self.task_id])
        return obs

    @_on_env_stream
    def reset_worlds(self, worlds: torch.Tensor) -> dict[str, torch.Tensor]:
        """Reset only the worlds in the bool mask `worlds` (W,) to the start of their current task (the
        others are untouched, bit for bit); returns observations of all worlds."""
        mask = torch.as_tensor(worlds, dtype=torch.bool, device=self.device)
        self._reset_worlds(mask, new_task=torch.zeros_like(mask), any_new=False)
        self._clock.set(self.progress.cpu().numpy())
        return self._observe()

    @_on_env_stream
    def compute_reward_terms(self, actions: torch.Tensor) -> dict[str, torch.Tensor]:
        """Unscaled reward terms (W,) of the current state (see sim.reward); actions (W, 24) give a_z."""
        st = self._state()
        return reward_terms(self.cfg.reward, st["obj_pos"], st["palm_pos"], st["tip_pos"], self.goal,
                            self.task_z[self.task_id], 0.0, actions[:, ROOT_Z])

    def _reset_worlds(self, mask: torch.Tensor, new_task: torch.Tensor, any_new: bool,
                      task_ids: torch.Tensor | None = None):
        """Reset the worlds in `mask` (W,) bool to their task's start and restart their episode clock; those
        also in `new_task` first draw a task by the weights and swap their object (body variants). `any_new`
        is the host's knowledge (from its episode clock) that some world times out; without it the object
        swap is skipped. No host sync."""
        W = self.num_worlds
        if any_new:
            drawn = torch.multinomial(self.task_weights, W, replacement=True, generator=self.generator)
            if task_ids is not None:
                drawn = torch.as_tensor(task_ids, dtype=torch.long, device=self.device).reshape(W)
            self.task_id.copy_(torch.where(new_task & mask, drawn, self.task_id))
            obj = self.task_object[self.task_id]
            self._variants_t.copy_(torch.where(new_task & mask, obj, torch.full_like(obj, -1)).int())
        with wp.ScopedDevice(self.wp_device):
            if any_new and not (self._one_object and self._object_selected):
                flags = self.model.select_body_variants(self._variants, bodies=self._object_bodies)
                self.solver.notify_model_changed(flags)
            self._world_mask_t[:W].copy_(mask)
            self.solver.reset(self.states[0], world_mask=self._world_mask)
            q = self.default_q.expand(W, -1).clone()
            q[:, OBJECT_POS] = self.table_centre
            q[:, OBJECT_Z] += self.task_z[self.task_id]
            q[:, OBJECT_QUAT] = quat_mul(yaw_quat(self.task_yaw[self.task_id]), self.task_quat[self.task_id])
            m = mask[:, None]
            self.joint_q.copy_(torch.where(m, q, self.joint_q))
            self.joint_qd.copy_(torch.where(m, torch.zeros_like(self.joint_qd), self.joint_qd))
            self.target.copy_(torch.where(m, self.default_q.expand(W, -1), self.target))
            art_mask = wp.from_torch(mask[self._art_world].contiguous())
            newton.eval_fk(self.model, self.states[0].joint_q, self.states[0].joint_qd, self.states[0], mask=art_mask)
        self.tip_force.masked_fill_(mask[:, None, None], 0.0)   # the sensor's last reading (NaN after a blow-up)
        self.progress.masked_fill_(mask, 0)
        self.success &= ~mask
        self.prev_action.masked_fill_(m, 0.0)

    # ---------------------------------------------------------------- scripting and probes
    def finger_actions(self, pose_deg: dict[str, float]) -> torch.Tensor:
        """(18,) finger actions whose targets are `pose_deg` (finger DoF name -> degrees; others 0)."""
        names = [self.scene.hand.dof_names[i] for i in self.scene.hand.actuated[FINGERS]]
        unknown = set(pose_deg) - set(names)
        if unknown:
            raise ValueError(f"finger_actions: unknown finger DoFs {sorted(unknown)}; the hand has {names}")
        q = torch.zeros(FINGER_ACTIONS, device=self.device)
        for k, v in pose_deg.items():
            q[names.index(k)] = math.radians(v)
        lo, hi = self.act_lower[FINGERS], self.act_upper[FINGERS]
        return (2 * (q - lo) / (hi - lo) - 1).clamp(-1, 1)

    @_on_env_stream
    def keypoints(self) -> dict[str, torch.Tensor]:
        """The reward's points, table-top-centre frame [m]: obj_pos (W, 3), palm_pos (W, 3), tip_pos
        (W, 5, 3), and rise (W,), the object's height over its task's rest height."""
        st = self._state()
        return {"obj_pos": st["obj_pos"], "palm_pos": st["palm_pos"], "tip_pos": st["tip_pos"],
                "rise": st["obj_pos"][:, 2] - self.task_z[self.task_id]}

    # ---------------------------------------------------------------- recording
    def describe_bodies(self, world: int = 0) -> list[dict]:
        """Every body of `world` with its collision shapes in body-local frames (design.md, Recorded episodes)."""
        from sim.recording import describe_bodies

        return describe_bodies(self, world)

    def body_poses(self, world: int = 0) -> np.ndarray:
        """(B, 7) world poses [px, py, pz, qx, qy, qz, qw] of describe_bodies(world)'s bodies."""
        return self.body_q[world].detach().cpu().numpy().astype(np.float32)
