"""DAgger distillation of several teachers into one actor-critic, optionally learning its critic.

UniDexGrasp++'s "DAgger with value learning": the student acts on-policy, every world is
labelled by the teacher owning its task, and

    L = || mu_student(s) - a_teacher(s) ||^2  +  c_v * ( V_student(s) - R_GAE(s) )^2,

with R_GAE the GAE returns of the student's own rollout (so the result is a full actor-critic
PPO fine-tunes directly). Modes for the ablations:
- "dagger_value": student acts, action + value loss (the paper);
- "dagger": student acts, action loss only (critic untouched);
- "bc_value": the teachers act (behaviour cloning), action + value loss (the value then
  estimates the teachers' returns).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Protocol

import torch
from torch import Tensor

from .actor_critic import ActorCritic
from .learner import OnPolicyConfig, OnPolicyLearner
from .rollout import Rollout
from .vecenv import Obs, VecEnv

MODES = ("dagger_value", "dagger", "bc_value")


class Teacher(Protocol):
    """Anything that maps observation groups to actions (W, A), e.g. an ActorCritic."""

    def act_inference(self, obs: Obs) -> Tensor: ...


@dataclass
class DAggerConfig(OnPolicyConfig):
    """OnPolicyConfig (its gamma and lam set the value targets, as PPO's, so the critic carries over)
    plus the distillation's own."""

    mode: str = "dagger_value"
    """One of "dagger_value" (paper), "dagger" (no critic), "bc_value" (teachers act)."""
    lr: float = field(default=1e-3, metadata={"range": "(0, inf)"})
    """Adam learning rate (the value the reference actually ran: its configured lr was ignored)."""
    action_noise: float = field(default=0.0, metadata={"range": "[0, inf)"})
    """Std of Gaussian noise added to the student's mean action in rollouts (0: the mean, as the reference)."""
    task_obs: str = "task_id"
    """Observation group holding each world's task index (W,) int."""

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"DAggerConfig.mode={self.mode!r}; use one of {MODES}")


class DAgger(OnPolicyLearner):
    """Distil `teachers` into `student`; world w is labelled by teachers[teacher_of_task[task_id[w]]]."""

    cfg: DAggerConfig

    def __init__(self, student: ActorCritic, teachers: list[Teacher], teacher_of_task: Tensor,
                 cfg: DAggerConfig = DAggerConfig(), device: str | torch.device = "cpu"):
        if len(teachers) == 0:
            raise ValueError("DAgger needs at least one teacher")
        teacher_of_task = torch.as_tensor(teacher_of_task, dtype=torch.long)
        if teacher_of_task.min() < 0 or teacher_of_task.max() >= len(teachers):
            raise ValueError(f"teacher_of_task must index the {len(teachers)} teachers; got values in "
                             f"[{int(teacher_of_task.min())}, {int(teacher_of_task.max())}]")
        super().__init__(student, cfg, device)
        self.teachers = teachers
        for t in teachers:
            if isinstance(t, torch.nn.Module):
                t.to(self.device).eval()
        self.teacher_of_task = teacher_of_task.to(self.device)

    @property
    def student(self) -> ActorCritic:
        """The actor-critic being distilled (PPO can fine-tune it directly)."""
        return self.ac

    @torch.no_grad()
    def teacher_actions(self, obs: Obs) -> Tensor:
        """(W, A) label of every world from the teacher owning its task.

        Every teacher runs on all worlds and the owner's row is gathered: no host sync, at the
        cost of K teacher passes per step (cheap next to physics for MLP teachers).
        """
        owner = self.teacher_of_task[obs[self.cfg.task_obs].long()]
        if len(self.teachers) == 1:
            return self.teachers[0].act_inference(obs)
        acts = torch.stack([t.act_inference(obs) for t in self.teachers])  # (K, W, A)
        return acts.gather(0, owner[None, :, None].expand(1, -1, acts.shape[-1])).squeeze(0)

    def _act_fn(self) -> Callable[[Obs, Tensor, Tensor], Tensor]:
        if self.cfg.mode == "bc_value":
            return lambda obs, mean, label: label
        noise = self.cfg.action_noise
        if noise > 0:
            return lambda obs, mean, label: mean + noise * torch.randn_like(mean)
        return lambda obs, mean, label: mean

    def rollout(self, env: VecEnv) -> tuple[Rollout, Tensor]:
        """Collect num_steps, labelling every step; returns the buffer and the value targets (T, W)."""
        buf, adv = self._collect(env, self._act_fn(), self.teacher_actions)
        return buf, adv + buf.values

    def update(self, buf: Rollout, returns: Tensor) -> dict:
        """num_epochs x num_minibatches steps on the action (+ value) loss; returns mean losses."""
        c, ac = self.cfg, self.ac
        obs, labels, returns = buf.flat_obs(), buf.labels.flatten(0, 1), returns.flatten(0, 1)
        learn_value = c.mode != "dagger"

        def loss_of(idx: Tensor) -> tuple[Tensor, dict[str, Tensor]]:
            mb_obs = {k: v[idx] for k, v in obs.items()}
            if learn_value:
                mean, value = ac(mb_obs)
                value_loss = (value - returns[idx]).square().mean()
            else:
                mean = ac.act_inference(mb_obs)
                with torch.no_grad():
                    value_loss = (ac.evaluate(mb_obs) - returns[idx]).square().mean()
            action_loss = (mean - labels[idx]).square().mean()
            loss = action_loss + c.value_coef * value_loss if learn_value else action_loss
            return loss, {"loss/action": action_loss, "loss/value": value_loss}

        return self._minibatch_steps(labels.shape[0], loss_of)
