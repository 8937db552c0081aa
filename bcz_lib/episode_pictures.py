"""Pictures of one recorded episode: filmstrip, animation, signals and a meshcat replay (chapter 2; paper App. G).

What the episode page of ``bcz browse`` (:mod:`bcz_lib.browse`) shows, made from
the episode file alone: a filmstrip of the head camera (:func:`filmstrip_png`),
the whole episode as an animation (:func:`animation_gif`, 10 frames/s), the
commanded actions with the measured gripper closure and the steps where a
person took over from the policy (:func:`signals_png`, matplotlib Agg), and a
self-contained meshcat replay (:func:`replay_html`). Frames are scaled up
(nearest) to at least :data:`MIN_FRAME_PX` a side.

What the meshcat replay shows: episode files store the robot's states (arm
joints, gripper, end-effector pose) but not the objects' poses. The scene is
rebuilt from the recorded task, robot variant, distractor setting and seed
(same seed, same initial scene), and the recorded *commanded* actions are
re-simulated through the same controller (:func:`bcz_lib.replay.replay_episode`);
the page reports how far the re-simulated arm joints are from the recorded
ones (zero on the machine that recorded it, as MuJoCo is deterministic). A recording without a seed, or a human video, shows no replay, only a
caption saying why.
"""

from __future__ import annotations

import html
import io
import threading
from typing import Any

import numpy as np

from bcz_lib.episodes import Episode

FILMSTRIP_FRAMES = 6
MIN_FRAME_PX = 128  # frames are scaled up (nearest) to at least this side
_PLOT_LOCK = threading.Lock()  # matplotlib is not thread-safe; the server is


def _frames_scaled(images: np.ndarray) -> tuple[list, int]:
    from PIL import Image

    side = int(images.shape[1])
    scale = max(1, -(-MIN_FRAME_PX // side))
    return [Image.fromarray(np.ascontiguousarray(f)).resize((f.shape[1] * scale, f.shape[0] * scale),
                                                            Image.NEAREST) for f in images], scale


def _label_font() -> Any:
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=12)  # Pillow >= 10.1 with FreeType
    except (TypeError, OSError, ImportError):
        return ImageFont.load_default()


def filmstrip_png(episode: Episode, frames: int = FILMSTRIP_FRAMES) -> bytes:
    """A row of ``frames`` head-camera images, evenly spaced from first to last, each labelled with its time."""
    from PIL import Image, ImageDraw

    picks = np.unique(np.linspace(0, len(episode.images) - 1, max(1, frames)).round().astype(int))
    tiles, _ = _frames_scaled(np.asarray(episode.images)[picks])
    w, h = tiles[0].size
    gap, label = 4, 16
    strip = Image.new("RGB", (len(tiles) * (w + gap) - gap, h + label), "white")
    draw = ImageDraw.Draw(strip)
    font = _label_font()
    for k, (tile, step) in enumerate(zip(tiles, picks)):
        strip.paste(tile, (k * (w + gap), 0))
        draw.text((k * (w + gap) + 2, h + 1), f"t = {step / 10:.1f} s", fill=(60, 60, 60), font=font)
    buf = io.BytesIO()
    strip.save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def animation_gif(episode: Episode, fps: float = 10.0) -> bytes:
    """Every head-camera frame of the episode as a looping animated GIF at ``fps`` (the 10 Hz of recording)."""
    tiles, _ = _frames_scaled(np.asarray(episode.images))
    buf = io.BytesIO()
    tiles[0].save(buf, format="GIF", save_all=True, append_images=tiles[1:], duration=int(round(1000 / fps)),
                  loop=0)
    return buf.getvalue()


def signals_png(episode: Episode) -> bytes:
    """The commanded action (delta XYZ, delta axis-angle, gripper) and the measured gripper over time, as a PNG.

    Shaded: the steps where the person took over from the engaged policy (HG-DAgger's
    interventions, ``interventions & engaged``); a demonstration driven by a person
    from start to finish has none.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    actions = np.asarray(episode.actions, float).reshape(-1, 7)
    t_step = np.arange(len(actions)) / 10
    t_state = np.arange(len(episode.gripper)) / 10
    with _PLOT_LOCK:
        fig = Figure(figsize=(7, 5.2), dpi=80)
        FigureCanvasAgg(fig)
        axes = fig.subplots(3, 1, sharex=True)
        for k, name in enumerate(("dx", "dy", "dz")):
            axes[0].plot(t_step, actions[:, k], label=name)
        for k, name in enumerate(("dax", "day", "daz")):
            axes[1].plot(t_step, actions[:, 3 + k], label=name)
        axes[2].step(t_step, actions[:, 6], where="post", label="commanded closure")
        axes[2].plot(t_state, np.asarray(episode.gripper, float)[:, 0], label="measured closure")
        for ax, unit in zip(axes, ("delta XYZ (m)", "delta axis-angle (rad)", "gripper (1 = closed)")):
            ax.set_ylabel(unit, fontsize=8)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
            for step in np.flatnonzero(np.asarray(episode.interventions, bool) & np.asarray(episode.engaged, bool)):
                ax.axvspan(step / 10, (step + 1) / 10, color="orange", alpha=0.15, lw=0)
        axes[0].legend(fontsize=7, ncol=3, loc="upper right")
        axes[1].legend(fontsize=7, ncol=3, loc="upper right")
        axes[2].legend(fontsize=7, ncol=2, loc="upper right")
        axes[2].set_xlabel("time (s); shaded: the person took over from the policy", fontsize=8)
        fig.suptitle(str(episode.metadata.get("task", "")), fontsize=10)
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
    return buf.getvalue()


def _caption_page(text: str) -> str:
    return ("<!DOCTYPE html><html><body style='font-family: sans-serif; color: #444; padding: 1em'>"
            f"<p>{html.escape(text)}</p></body></html>")


def replay_html(episode: Episode) -> str:
    """A self-contained meshcat page replaying the episode (see the module docstring for what it shows)."""
    meta = episode.metadata
    if meta.get("kind") == "human" or meta.get("has_actions") is False:
        return _caption_page("No replay: this is a human video (chapter 6) -- a floating hand, no robot actions to "
                             "re-simulate. The filmstrip and the animation show what the webcam saw.")
    if meta.get("seed") is None:
        return _caption_page("No replay: this recording has no seed, so its scene cannot be rebuilt. "
                             "The filmstrip and the animation show what the head camera saw.")
    from bcz_lib.viewer import MeshcatScene

    from bcz_lib.replay import replay_episode

    rep = replay_episode(episode, keep_env=True)
    env, qpos, error = rep.env, rep.qpos, rep.joint_error
    try:
        with MeshcatScene(env.model, env.data) as scene:
            scene.set_camera([1.6, -0.9, 0.9])
            scene.record(qpos, fps=10)
            page = scene.static_html()
    finally:
        env.close()
    verdict = ("matches the recording" if error < 1e-3 else
               "DRIFTS from the recording (the simulator or the scene changed since it was recorded; objects may differ)")
    caption = (f"Re-simulated from seed {meta['seed']} (robot {meta.get('robot')}, distractors "
               f"{meta.get('distractors')}) with the {episode.length} recorded actions; the arm {verdict}: "
               f"max joint difference {error:.1e} rad. Drag to orbit; the animation controls are top right.")
    overlay = ("<div id='replay-caption' style='position: fixed; left: 0; bottom: 0; right: 0; padding: 4px 8px; "
               "background: rgba(255,255,255,0.85); font: 12px sans-serif; color: #222'>"
               f"{html.escape(caption)}</div>")
    return page.replace("</body>", overlay + "</body>", 1) if "</body>" in page else page + overlay


__all__ = ["FILMSTRIP_FRAMES", "MIN_FRAME_PX", "animation_gif", "filmstrip_png", "replay_html", "signals_png"]
