"""The teleoperation session: the paper's VR interface as a plain object (chapter 2; paper §4, App. A).

BC-Z's operators held two Oculus controllers (App. A, "Teleoperation buttons
and controls"). :class:`TeleopSession` keeps those semantics, so a scripted
operator (:mod:`bcz_lib.experts`), a reader clicking ipywidgets
(:func:`teleop_widgets`) and the HG-DAgger loop (chapter 5) all drive the robot
the same way and their episodes land in the catalog alike:

=========  ===================================  ===============================
control    paper (App. A)                       here
=========  ===================================  ===============================
A          start recording, or mark the demo    :meth:`~TeleopSession.press_a`
           as success if already recording      (``start_recording`` / ``mark_success``)
B          stop recording marking failure (if   :meth:`~TeleopSession.press_b`
           recording), then reset pose          (``mark_failure`` then ``reset``)
X          stop recording, mark as failure      :meth:`~TeleopSession.press_x`
Y          engage / disengage the autonomous    :meth:`~TeleopSession.press_y`
           policy                               (``toggle_autonomy``)
clutch     override the policy; manual arm      :meth:`~TeleopSession.hold_clutch` /
           teleop until released                :meth:`~TeleopSession.release_clutch`
trigger    continuous gripper closure           :meth:`~TeleopSession.set_trigger` in [0, 1]
=========  ===================================  ===============================

Who drives each 10 Hz step (:meth:`TeleopSession.step`): while the clutch is
held, the person's command (recorded with ``interventions = True``); else, if
autonomy is engaged, the policy; else nobody -- "in manual mode, the robot
stays still unless the operator moves it" (the arm holds, the gripper follows
the trigger). Every step while recording is kept; :meth:`mark_success` /
:meth:`mark_failure` write the episode atomically through
:mod:`bcz_lib.episodes` and, with a catalog, add it (:mod:`bcz_lib.catalog`).
A take-over of the engaged policy counts as one intervention (§4's
intervention rate).
"""

from __future__ import annotations

import os
import secrets
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable

import numpy as np

from bcz_lib.episodes import KINDS, Episode, count_interventions, write_episode
from bcz_lib.runs import now
from bcz_lib.sim.controller import CONTROL_DT

Policy = Callable[[dict], np.ndarray]


@dataclass
class Recorded:
    """What finishing a recording produced."""

    success: bool
    length: int
    interventions: int
    path: Path | None  # the episode file (None when the session keeps episodes in memory only)
    episode_id: int | None  # its catalog id (None without a catalog)
    episode: Episode


class TeleopSession:
    """One robot, one person (or scripted operator), the App. A controls (see the module docstring).

    ``env``: a :class:`~bcz_lib.sim.env.BCZEnv`. ``catalog``: a
    :class:`~bcz_lib.catalog.Catalog` that finished episodes are added to
    (files under ``out_dir``, default ``<catalog dir>/episodes``); with
    neither, episodes stay in memory (:attr:`last`). ``operator``: who drives
    (recorded). ``kind``: ``"human"``, ``"expert"`` or ``"hgdagger"``.
    ``policy``: ``obs -> action`` used while autonomy is engaged. ``split``:
    catalog split (default ``"train"``, ``"heldout-eval"`` for held-out tasks).
    """

    def __init__(self, env: Any, catalog: Any = None, *, operator: str = "human", kind: str = "human",
                 out_dir: str | os.PathLike | None = None, policy: Policy | None = None,
                 split: str | None = None) -> None:
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        self.env = env
        self.catalog = catalog
        self.operator = str(operator)
        self.kind = kind
        self.policy = policy
        self.out_dir = Path(out_dir) if out_dir is not None else (
            catalog.root / "episodes" if catalog is not None else None)
        heldout = getattr(env.task, "family", None) == "heldout"
        self.split = split or ("heldout-eval" if heldout else "train")
        self.obs: dict | None = None
        self.info: dict = {}
        self.seed: int | None = None
        self.done = False  # the env terminated (success detector) or truncated since the last reset
        self.recording = False
        self.engaged = False
        self.clutch_held = False
        self.trigger = 0.0
        self.last: Recorded | None = None
        self._buf: dict[str, list] = {}
        self._detector_success = False

    # ------------------------------------------------------------------ controls
    def reset(self, seed: int | None = None) -> dict:
        """Bring the robot to its reset pose in a new scene (the end of button B); return the observation.

        A recording in progress is stopped and marked as failure first. Unlike
        the paper's robots, where B moved only the arm and objects were seldom
        shuffled (App. B), the simulator resets a whole scene: ``seed`` picks
        it (default: the env's ``make_env(seed=...)`` the first time, then a
        fresh random one); it is recorded in the episode, so any scene can be
        rebuilt.
        """
        if self.recording:
            self.mark_failure()
        if seed is None and self.seed is None:  # the first reset honours make_env(seed=...)
            seed = getattr(self.env, "_seed", None)
        if seed is None:
            seed = secrets.randbelow(2**31)
        self.seed = int(seed)
        self.obs, self.info = self.env.reset(seed=self.seed)
        self.done = False
        return self.obs

    def start_recording(self) -> None:
        """Begin an episode at the current state (button A when not recording)."""
        if self.recording:
            return
        if self.obs is None:
            self.reset()
        self.recording = True
        self._detector_success = False
        self._buf = {"obs": [self.obs], "actions": [], "interventions": [], "engaged": [], "labels": []}
        self.notes: dict[str, Any] = {}  # what the episode's metadata records besides (an oracle demonstrator's)

    def mark_success(self, path: str | os.PathLike | None = None) -> Recorded | None:
        """End the recording labelled success (button A while recording); ``None`` if not recording."""
        return self._finish(True, path)

    def mark_failure(self, path: str | os.PathLike | None = None) -> Recorded | None:
        """End the recording labelled failure (button X); ``None`` if not recording."""
        return self._finish(False, path)

    def press_a(self) -> Recorded | None:
        """Button A: start recording, or mark the demo as success if already recording."""
        if self.recording:
            return self.mark_success()
        self.start_recording()
        return None

    def press_b(self) -> Recorded | None:
        """Button B: stop the recording marking failure (if any), then reset."""
        result = self.mark_failure() if self.recording else None
        self.reset()
        return result

    def press_x(self) -> Recorded | None:
        """Button X: stop the recording and mark it as failure."""
        return self.mark_failure()

    def press_y(self) -> bool:
        """Button Y: engage / disengage the autonomous policy; return whether it is now engaged."""
        return self.toggle_autonomy()

    def engage(self) -> None:
        """Let the policy drive (when the clutch is not held)."""
        self.engaged = True

    def disengage(self) -> None:
        """Manual mode: the robot stays still unless the operator moves it."""
        self.engaged = False

    def toggle_autonomy(self) -> bool:
        """Engage if disengaged and vice versa; return the new state."""
        self.engaged = not self.engaged
        return self.engaged

    def hold_clutch(self) -> None:
        """Press and hold the clutch: the person's command overrides the policy."""
        self.clutch_held = True

    def release_clutch(self) -> None:
        """Release the clutch: back to the policy (if engaged) or standing still."""
        self.clutch_held = False

    def set_clutch(self, held: bool) -> None:
        """Hold (``True``) or release (``False``) the clutch."""
        self.clutch_held = bool(held)

    def set_trigger(self, value: float) -> None:
        """The gripper trigger: 0 = let go (open) ... 1 = pressed all the way (closed)."""
        self.trigger = float(np.clip(value, 0.0, 1.0))

    # ------------------------------------------------------------------ stepping
    def _person_action(self, command: np.ndarray | None) -> np.ndarray:
        if command is None:
            return np.r_[np.zeros(6), self.trigger].astype(np.float32)
        c = np.asarray(command, np.float32).reshape(-1)
        if c.shape == (7,):
            self.set_trigger(float(c[6]))
            return np.r_[c[:6], self.trigger].astype(np.float32)
        if c.shape == (6,):
            return np.r_[c, self.trigger].astype(np.float32)
        raise ValueError(f"a command is a 7-vector [dx dy dz dax day daz closure] or a 6-vector pose delta, "
                         f"got shape {c.shape}")

    def step(self, command: np.ndarray | None = None, policy_action: np.ndarray | Policy | None = None,
             label: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """One 10 Hz control step; return the executed action.

        ``command``: the person's 7-vector (or a 6-vector pose delta; the
        gripper comes from the trigger), used while the clutch is held.
        ``policy_action``: the policy's action or an ``obs -> action``
        callable (default: the session's ``policy``), used while autonomy is
        engaged and the clutch is not held. ``label``: the oracle's
        ``(trajectory (L, 7), mask (L,))`` of the state before this step; an
        episode whose every step has one keeps them (``oracle_trajectory``,
        :mod:`bcz_lib.episodes`).
        """
        if self.obs is None:
            raise RuntimeError("reset the session first (button B / reset())")
        person = self.clutch_held
        if person:
            action = self._person_action(command)
        elif self.engaged:
            source = policy_action if policy_action is not None else self.policy
            if source is None:
                raise RuntimeError("autonomy is engaged but there is no policy: pass policy= or policy_action=")
            action = np.asarray(source(self.obs) if callable(source) else source, np.float32).reshape(7)
        else:
            action = np.r_[np.zeros(6), self.trigger].astype(np.float32)
        obs, _, terminated, truncated, info = self.env.step(action)
        if self.recording:
            self._buf["actions"].append(action)
            self._buf["interventions"].append(person)
            self._buf["engaged"].append(self.engaged)
            self._buf["obs"].append(obs)
            self._buf["labels"].append(label)
            self._detector_success |= bool(info.get("success", False))
        self.obs, self.info = obs, info
        self.done = self.done or bool(terminated or truncated)
        return np.asarray(info.get("action", action), np.float32)

    @property
    def steps_recorded(self) -> int:
        """Steps of the recording in progress (0 when not recording)."""
        return len(self._buf.get("actions", [])) if self.recording else 0

    @property
    def detector_success(self) -> bool:
        """Whether the simulator's success detector fired during the recording in progress."""
        return self._detector_success

    # ------------------------------------------------------------------ writing
    def _episode(self, success: bool) -> Episode:
        b, env = self._buf, self.env
        obs = b["obs"]
        n = len(b["actions"])
        stack = lambda key: np.stack([o[key] for o in obs])  # noqa: E731
        task = env.task
        lo, hi = getattr(env, "distractor_range", (None, None))
        meta = {
            **getattr(self, "notes", {}), "task": task.sentence, "family": task.family, "kind": self.kind, "operator": self.operator,
            "robot": int(getattr(env, "robot", 0)), "seed": self.seed,
            "distractors": None if lo is None else (str(lo) if lo == hi else f"{lo}-{hi}"),
            "success": bool(success), "detector_success": bool(self._detector_success),
            "created_at": now(),
        }
        labels = b.get("labels", [])
        oracle = {}
        if n and len(labels) == n and all(lab is not None for lab in labels):
            oracle = {"oracle_trajectory": np.stack([np.asarray(lab[0], np.float32) for lab in labels]),
                      "oracle_mask": np.stack([np.asarray(lab[1], bool) for lab in labels])}
        return Episode(
            **oracle, images=stack("image").astype(np.uint8), ee_pos=stack("ee_pos").astype(np.float32),
            ee_quat=stack("ee_quat").astype(np.float32), gripper=stack("gripper").astype(np.float32),
            joints=stack("joints").astype(np.float32),
            actions=np.asarray(b["actions"], np.float32).reshape(n, 7),
            interventions=np.asarray(b["interventions"], bool).reshape(n),
            engaged=np.asarray(b["engaged"], bool).reshape(n),
            timestamps=np.arange(n + 1, dtype=np.float64) * CONTROL_DT, metadata=meta)

    def _default_path(self) -> Path | None:
        if self.out_dir is None:
            return None
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S")
        return self.out_dir / self.kind / f"{stamp}-{self.operator}-{secrets.token_hex(3)}.npz"

    def _finish(self, success: bool, path: str | os.PathLike | None) -> Recorded | None:
        if not self.recording:
            return None
        episode = self._episode(success)
        self.recording = False
        self._buf = {}
        target = Path(path) if path is not None else self._default_path()
        episode_id = None
        if target is not None:
            write_episode(target, episode)
            if self.catalog is not None:
                episode_id = self.catalog.add(target, split=self.split)
        self.last = Recorded(bool(success), episode.length, count_interventions(episode.interventions, episode.engaged),
                             target, episode_id, episode)
        return self.last


def record_scripted(session: TeleopSession, expert: Any, *, seed: int | None = None,
                    path: str | os.PathLike | None = None, mislabel: bool = False) -> Recorded:
    """One expert-only demonstration by a scripted operator, through the App. A controls (§4).

    Reset (B), ``expert.reset``, start recording (A), hold the clutch and
    follow ``expert.act(env)`` until the episode terminates or truncates,
    then label it as the operator sees it: A (success) if the success detector
    fired, else X (failure). ``mislabel=True`` presses the wrong button, as the
    paper's operators occasionally did (App. G).
    """
    session.reset(seed=seed)
    expert.reset(session.env)
    session.start_recording()
    session.notes = dict(getattr(expert, "episode_notes", {}))  # e.g. a DART demonstration's noise
    session.hold_clutch()
    while not session.done:
        command = expert.act(session.env)
        session.step(command, label=getattr(expert, "last_label", None))  # an oracle demonstrator's label
    session.release_clutch()
    success = session.detector_success != bool(mislabel)
    result = session.mark_success(path) if success else session.mark_failure(path)
    assert result is not None
    return result


def teleop_widgets(session: TeleopSession, steps_per_click: int = 1) -> Any:
    """ipywidgets controls bound to ``session`` (chapter 2): A/B/X/Y buttons, clutch, pose sliders, trigger.

    Returns a ``VBox``; its ``step`` button runs ``steps_per_click`` control
    steps with the slider command (dx, dy, dz, yaw) while the clutch toggle is
    on, and shows the camera image and a status line.
    """
    import io

    import ipywidgets as w
    from PIL import Image

    from bcz_lib.sim.controller import MAX_DAA, MAX_DXYZ

    def slider(name: str, limit: float) -> w.FloatSlider:
        return w.FloatSlider(value=0.0, min=-limit, max=limit, step=limit / 20, description=name,
                             readout_format=".3f", continuous_update=False)

    sliders = {k: slider(k, MAX_DXYZ) for k in ("dx", "dy", "dz")}
    sliders["yaw"] = slider("yaw", MAX_DAA)
    trigger = w.FloatSlider(value=session.trigger, min=0.0, max=1.0, step=0.05, description="trigger")
    clutch = w.ToggleButton(value=session.clutch_held, description="clutch (held)", icon="hand-rock-o")
    buttons = {
        "A": w.Button(description="A: record / success", button_style="success"),
        "B": w.Button(description="B: fail + reset", button_style="warning"),
        "X": w.Button(description="X: stop, failure", button_style="danger"),
        "Y": w.Button(description="Y: autonomy on/off", button_style="info"),
    }
    step = w.Button(description=f"step x{steps_per_click}", button_style="primary")
    image = w.Image(format="png", width=256, height=256)
    status = w.Label()

    def refresh() -> None:
        if session.obs is not None:
            buf = io.BytesIO()
            Image.fromarray(session.obs["image"]).save(buf, format="PNG")
            image.value = buf.getvalue()
        last = session.last
        status.value = (f"recording={session.recording} ({session.steps_recorded} steps) "
                        f"autonomy={'on' if session.engaged else 'off'} "
                        f"clutch={'held' if session.clutch_held else 'free'} "
                        f"trigger={session.trigger:.2f} done={session.done}"
                        + (f" | last: {'success' if last.success else 'failure'}, {last.length} steps, "
                           f"id={last.episode_id}" if last else ""))

    def on_step(_: Any) -> None:
        command = np.array([sliders["dx"].value, sliders["dy"].value, sliders["dz"].value, 0.0, 0.0,
                            sliders["yaw"].value], np.float32)
        if session.obs is None:
            session.reset()
        for _ in range(steps_per_click):
            session.step(command)
        refresh()

    def bind(name: str, method: Callable[[], Any]) -> None:
        buttons[name].on_click(lambda _: (method(), refresh()))

    bind("A", session.press_a)
    bind("B", session.press_b)
    bind("X", session.press_x)
    bind("Y", session.press_y)
    step.on_click(on_step)
    clutch.observe(lambda ch: session.set_clutch(ch["new"]), names="value")
    trigger.observe(lambda ch: session.set_trigger(ch["new"]), names="value")
    refresh()
    box = w.VBox([w.HBox([image, w.VBox([*sliders.values(), trigger, clutch, step])]),
                  w.HBox(list(buttons.values())), status])
    box.session = session  # type: ignore[attr-defined]
    controls = {**buttons, "step": step, "clutch": clutch, "trigger": trigger, **sliders}
    box.controls = controls  # type: ignore[attr-defined]
    return box


__all__ = ["Recorded", "TeleopSession", "record_scripted", "teleop_widgets"]
