"""The perception-free policy: an MLP on the gripper's and the objects' poses (chapter 4; paper App. B).

BC-Z's policy sees pixels. When it fails, two things can be to blame: seeing
(where is the bottle?) and acting (what to do about it). This policy removes
the first: it reads the simulator's poses directly, trains on the same labels
with the same kind of loss, and trains and evaluates in about a minute, so the
control side of the learning problem can be debugged on its own (chapter 4,
"the perception-free arm").

Its input, :func:`state_features`, is what a teleoperator reads off the scene,
in the gripper's frame of reference: the grip point's height above the table, its
orientation, the finger opening, where the controller is driving the arm (its
target, which leads the measured pose by up to 2 cm), and for every object of the
task its position relative to the grip point, which way its axis points (tilt),
its yaw where its footprint is not round, and whether the fingers touch it, plus
the goal's position relative to the object. Nothing else: not where on the table
the scene is, not which way a bottle or a bowl happens to be turned. Those are
nuisances the task does not depend on, and with 40 demonstrations a network that
sees them memorises them and stalls in states that differ from its training states
only in them (chapter 4, "what the policy is allowed to see"). Its output is the step-0 action of App. C (the first row of the
10-step trajectory), in units of the per-step limits; the gripper is a logit,
executed closed or open (never half-closed: :data:`GRIP_THRESHOLD`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from bcz_lib.policy import ACTION_SCALE
from bcz_lib.sim.objects import TABLE_SURFACE
from bcz_lib.sim.state import ObjectState
from bcz_lib.tasks import Task

GRIP_THRESHOLD = 0.5  # executed closure: 1 (closed) when p(closed) > this, else 0 (open)
HIDDEN = (512, 512, 512)
ROUND = 1e-3  # metres: a footprint whose half extents differ by less than this is round (its yaw is no feature)


def feature_objects(task: Task) -> tuple[str, ...]:
    """The objects whose poses the state policy reads: the task's objects, then its target (if an object)."""
    names = list(task.objects)
    if task.target not in (None, TABLE_SURFACE) and task.target not in names:
        names.append(task.target)
    return tuple(names)


def object_features(obj: ObjectState, grip: np.ndarray) -> list[np.ndarray]:
    """One object's part of :func:`state_features`: position from the grip point, axis, yaw unless round."""
    r = obj.rotation
    parts = [np.asarray(obj.pos) - grip, r[:, 2]]
    if abs(float(obj.half_size[0]) - float(obj.half_size[1])) >= ROUND:
        parts.append(r[:2, 0])  # which way its long side points (a box's, not a bottle's)
    return parts


def state_features(env) -> np.ndarray:  # noqa: ANN001 - a BCZEnv
    """The state policy's input at the current step of ``env`` (see the module docstring)."""
    ws = env.world_state()
    d, sc = env.data, env.scene
    g = d.site_xpos[sc.grip_site]
    rot = d.site_xmat[sc.grip_site].reshape(3, 3)
    parts = [[g[2] - ws.table_height], rot[:, :2].ravel(), [ws.gripper_opening / 0.08], env.controller.target_pos - g]
    objs = [ws.objects[n] for n in feature_objects(env.task)]
    for o in objs:
        parts += object_features(o, g) + [[float(ws.touching(o.name, "gripper"))]]
    if len(objs) > 1:
        parts.append(objs[-1].pos - objs[0].pos)
    return np.concatenate([np.asarray(p, np.float64).ravel() for p in parts]).astype(np.float32)


class StatePolicy(nn.Module):
    """MLP from :func:`state_features` to the normalised step-0 action (gripper as a logit)."""

    def __init__(self, n_features: int, hidden: tuple[int, ...] = HIDDEN) -> None:
        super().__init__()
        layers, width = [], n_features
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, 7))
        self.net = nn.Sequential(*layers)
        self.register_buffer("mean", torch.zeros(n_features))
        self.register_buffer("std", torch.ones(n_features))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net((x - self.mean) / self.std)

    @torch.no_grad()
    def act(self, features: np.ndarray) -> np.ndarray:
        """The 7-D action to execute (metres, radians, closure 0 or 1) for one feature vector."""
        out = self(torch.as_tensor(features, dtype=torch.float32)[None])[0].numpy()
        action = out * ACTION_SCALE
        action[6] = 1.0 if out[6] > np.log(GRIP_THRESHOLD / (1.0 - GRIP_THRESHOLD)) else 0.0  # p > threshold
        return action


def state_loss(out: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Huber (delta 1, on actions scaled x10 so that 5 mm is the quadratic zone) on xyz and axis-angle plus the
    log loss on the gripper (App. D's parts, weighted equally once the actions are in per-step units)."""
    smooth = nn.functional.huber_loss(out[:, :6] * 10.0, target[:, :6] * 10.0)
    grip = nn.functional.binary_cross_entropy_with_logits(out[:, 6], (target[:, 6] > 0.5).float())
    return smooth + grip


@dataclass
class StateFit:
    """A trained :class:`StatePolicy` and how its training went."""

    policy: StatePolicy
    final_loss: float
    steps: int
    states: int


def train_state_policy(features: np.ndarray, labels: np.ndarray, *, steps: int = 4000, batch: int = 256,
                       lr: float = 1e-3, seed: int = 0) -> StateFit:
    """Fit a fresh :class:`StatePolicy` to ``(features, labels)`` (labels in metres/radians/closure).

    Adam with a cosine schedule; a fresh network each time (DAgger retrains on
    the aggregate rather than fine-tuning, so no iteration inherits the last
    one's mistakes).
    """
    x = np.asarray(features, np.float32)
    y = np.asarray(labels, np.float32)
    if x.ndim != 2 or y.shape != (len(x), 7) or len(x) == 0:
        raise ValueError(f"need (S, F) features and (S, 7) labels with S > 0, got {x.shape} and {y.shape}")
    torch.manual_seed(seed)
    model = StatePolicy(x.shape[1])
    xt, yt = torch.from_numpy(x), torch.from_numpy(y / ACTION_SCALE)
    model.mean.copy_(xt.mean(0))
    model.std.copy_(xt.std(0) + 1e-3)
    opt = torch.optim.Adam(model.parameters(), lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    gen = torch.Generator().manual_seed(seed)
    loss = torch.zeros(())
    for _ in range(steps):
        idx = torch.randint(0, len(xt), (batch,), generator=gen)
        loss = state_loss(model(xt[idx]), yt[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    model.eval()
    return StateFit(model, float(loss.detach()), steps, len(x))


__all__ = ["GRIP_THRESHOLD", "ROUND", "StateFit", "StatePolicy", "feature_objects", "object_features", "state_features",
           "state_loss", "train_state_policy"]
