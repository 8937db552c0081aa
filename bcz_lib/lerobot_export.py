"""A catalog as a LeRobot dataset: ``bcz export lerobot`` (chapter 2; paper §4, App. A, B).

BC-Z's demonstrations are 10 Hz episodes of head-camera images, robot states
and 7-D commanded actions, each with the task sentence it demonstrates and the
operator's success label (§4, App. A, B; :mod:`bcz_lib.episodes`). LeRobot is
the common format other robot-learning code reads, so a collection exported
there can be trained on by LeRobot's policies or merged with other datasets.

:func:`export_lerobot` writes every episode of a catalog (in id order) through
``lerobot``'s own writer (``LeRobotDataset.create``, ``add_frame``,
``save_episode``, ``finalize``), so the files are exactly the format of the
installed package (codebase ``v3.0`` for lerobot 0.7: parquet frames under
``data/``, one AV1 video per camera under ``videos/``, ``meta/info.json``,
``meta/stats.json``, ``meta/tasks.parquet`` and ``meta/episodes/``).

One LeRobot frame per control step ``t`` of an episode (:func:`episode_frames`):

=============================  ==========  =========================================================
feature                        shape       value
=============================  ==========  =========================================================
``observation.images.head``    (H, W, 3)   the head-camera image before step ``t`` (a video)
``observation.state``          (15,)       grip point xyz, its quaternion (w, x, y, z), the measured
                                           gripper closure, the 7 arm joints (:data:`STATE_NAMES`)
``action``                     (7,)        the commanded action ``[dx, dy, dz, dax, day, daz, closure]``
``intervention``               (1,) bool   the step's action was the person's (App. A's clutch)
``next.done``                  (1,) bool   the episode's last step
``next.success``               (1,) bool   the success label, on the last step (False before it)
task (per frame and episode)   string      the task sentence
=============================  ==========  =========================================================

The names follow LeRobot's own recordings (``next.success`` and ``next.done``
as ``lerobot-eval`` writes them, ``intervention`` as its DAgger rollouts do).
The label is the catalog's, so a re-annotation (App. G, ``bcz db relabel``)
is exported. An episode of ``T`` steps gives ``T`` frames: the extra final
observation of the episode file (where it ended) has no action and is left
out, as in a LeRobot recording; an episode with no step is left out. The
catalog's own fields of each episode (id, file, kind, operator, robot, seed,
split, label, take-overs) are kept beside LeRobot's metadata, one JSON line per
episode in ``meta/bcz_episodes.jsonl``.

Safety: the export goes to a hidden temp directory next to ``out`` and is
moved into place only once finalized, so a failure (a corrupt episode, say)
leaves ``out`` as it was. An existing non-empty ``out`` is refused unless
``force``, and even then it is replaced only if it is a LeRobot dataset
(``meta/info.json``): nothing else is ever deleted.

SVT-AV1's banner (about 20 lines an episode) is silenced while the export
runs, unless ``SVT_LOG`` is set. ``lerobot`` is an optional extra (``pip install -e ".[lerobot]"``); it needs
Python >= 3.12 (``make test-lerobot`` builds such an environment,
``.venv-lerobot``) and is imported only inside :func:`export_lerobot`.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bcz_lib.catalog import Catalog
from bcz_lib.episodes import CorruptEpisodeError, Episode

IMAGE_KEY = "observation.images.head"
STATE_KEY = "observation.state"
ACTION_NAMES: tuple[str, ...] = ("dx", "dy", "dz", "dax", "day", "daz", "closure")
STATE_NAMES: tuple[str, ...] = ("x", "y", "z", "qw", "qx", "qy", "qz", "gripper",
                                *(f"joint_{i}" for i in range(1, 8)))
ROBOT_TYPE = "franka_panda"
MIN_LEROBOT = (0, 7)
INSTALL = 'pip install -e ".[lerobot]" (Python >= 3.12; `make test-lerobot` builds .venv-lerobot)'
SIDECAR = "meta/bcz_episodes.jsonl"
#: The catalog fields kept per episode in :data:`SIDECAR`.
CATALOG_FIELDS: tuple[str, ...] = ("id", "path", "task", "family", "kind", "operator", "robot", "seed",
                                   "distractors", "split", "success", "length", "interventions", "notes")


class ExportError(ValueError):
    """Input the export refuses (a missing or empty catalog, an occupied ``out``, a bad episode); the message
    names the problem and the fix."""


class LeRobotUnavailableError(RuntimeError):
    """``lerobot`` is not importable here (or too old)."""


@dataclass
class ExportReport:
    """What :func:`export_lerobot` wrote."""

    out: Path
    repo_id: str
    episodes: int
    frames: int
    tasks: list[str]
    fps: int
    lerobot_version: str
    codebase_version: str
    skipped: list[int] = field(default_factory=list)  # catalog ids of episodes with no step

    def __str__(self) -> str:
        skipped = f"; left out {len(self.skipped)} episode(s) with no step: ids {self.skipped}" if self.skipped else ""
        return (f"wrote {self.episodes} episodes ({self.frames} frames, {len(self.tasks)} tasks, {self.fps} fps) "
                f"to {self.out} as a LeRobot {self.codebase_version} dataset (lerobot {self.lerobot_version}, "
                f"repo id {self.repo_id!r}){skipped}")


def features(image_size: int) -> dict[str, dict[str, Any]]:
    """The LeRobot feature specification of an export with square images of side ``image_size``."""
    flag = {"dtype": "bool", "shape": (1,), "names": None}
    return {
        IMAGE_KEY: {"dtype": "video", "shape": (image_size, image_size, 3), "names": ["height", "width", "channel"]},
        STATE_KEY: {"dtype": "float32", "shape": (len(STATE_NAMES),), "names": list(STATE_NAMES)},
        "action": {"dtype": "float32", "shape": (len(ACTION_NAMES),), "names": list(ACTION_NAMES)},
        "intervention": dict(flag), "next.done": dict(flag), "next.success": dict(flag),
    }


def episode_state(episode: Episode) -> np.ndarray:
    """``(T + 1, 15)`` float32: each recorded state as :data:`STATE_NAMES` orders it."""
    return np.concatenate([episode.ee_pos, episode.ee_quat, episode.gripper, episode.joints], axis=1).astype(np.float32)


def episode_frames(episode: Episode, success: bool | None = None) -> Iterator[dict[str, Any]]:
    """The LeRobot frames of one episode, one per control step (``success``: the label, default the file's)."""
    label = episode.success if success is None else bool(success)
    state, t_last = episode_state(episode), episode.length - 1
    task = str(episode.metadata["task"])
    for t in range(episode.length):
        yield {IMAGE_KEY: np.asarray(episode.images[t], np.uint8), STATE_KEY: state[t],
               "action": np.asarray(episode.actions[t], np.float32),
               "intervention": np.array([bool(episode.interventions[t])]), "next.done": np.array([t == t_last]),
               "next.success": np.array([label and t == t_last]), "task": task}


def episode_fps(episode: Episode) -> int:
    """The control rate of an episode from its timestamps (10 Hz for BC-Z)."""
    steps = np.diff(np.asarray(episode.timestamps, np.float64))
    if steps.size == 0 or not np.all(steps > 0):
        raise ValueError("its timestamps do not increase")
    fps = 1.0 / float(np.median(steps))
    if abs(fps - round(fps)) > 1e-3 or not np.allclose(steps, 1.0 / round(fps), atol=1e-6):
        raise ValueError(f"its timestamps are not evenly spaced at a whole number of frames per second ({fps:.3f})")
    return int(round(fps))


def is_lerobot_dataset(path: Path) -> bool:
    """True when ``path`` holds a LeRobot dataset (its ``meta/info.json``)."""
    return (path / "meta" / "info.json").is_file()


def check_out(out: str | os.PathLike, force: bool = False) -> Path:
    """``out`` as a path, if the export may write there: absent, empty, or (with ``force``) a LeRobot dataset."""
    path = Path(out).resolve()  # `.` or `..` too: the temporary export is written beside it, never inside
    if path.exists() and not path.is_dir():
        raise ExportError(f"--out {str(path)!r} is a file: give a directory (it is created)")
    if path.is_dir() and any(path.iterdir()):
        if not force:
            raise ExportError(f"--out {str(path)!r} exists and is not empty: choose a new directory, or pass --force "
                              "to replace a LeRobot dataset exported there before")
        if not is_lerobot_dataset(path):
            raise ExportError(f"--out {str(path)!r} is not empty and holds no LeRobot dataset (no meta/info.json): "
                              "--force replaces only an earlier export, so choose a new directory or empty it "
                              "yourself")
    return path


def import_lerobot() -> tuple[Any, str]:
    """``(LeRobotDataset, lerobot version)``, or :class:`LeRobotUnavailableError` naming the install."""
    try:
        import lerobot
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
    except ImportError as e:
        raise LeRobotUnavailableError(f"the LeRobot export needs the `lerobot` package ({e}): {INSTALL}") from None
    version = str(getattr(lerobot, "__version__", "0"))
    if tuple(int(p) for p in version.split(".")[:2] if p.isdigit()) < MIN_LEROBOT:
        raise LeRobotUnavailableError(f"lerobot {version} is too old, the export needs lerobot >= "
                                      f"{'.'.join(map(str, MIN_LEROBOT))}: {INSTALL}")
    return LeRobotDataset, version


def _load(cat: Catalog, row: dict[str, Any]) -> Episode:
    try:
        return cat.load(row["id"])
    except CorruptEpisodeError as e:
        raise ExportError(f"episode {row['id']}: {e}") from None
    except FileNotFoundError:
        raise ExportError(f"episode {row['id']} is catalogued but its file {row['path']!r} is missing: run "
                          "`bcz db check` to list the problems, then re-collect it (`bcz collect` redoes missing "
                          "episodes) and export again") from None


def _fps(row: dict[str, Any], episode: Episode) -> int:
    """:func:`episode_fps`, or :class:`ExportError` naming the episode."""
    try:
        return episode_fps(episode)
    except ValueError as e:
        raise ExportError(f"episode {row['id']} ({row['path']}): {e}") from None


def _check_episode(row: dict[str, Any], episode: Episode, size: int, fps: int) -> None:
    if episode.length != row["length"]:
        raise ExportError(f"episode {row['id']} ({row['path']}): the catalog says {row['length']} steps, the file "
                          f"holds {episode.length}; run `bcz db check` to list such mismatches")
    side = int(np.asarray(episode.images).shape[1])
    if np.asarray(episode.images).shape[1:3] != (side, side) or side != size:
        raise ExportError(f"episode {row['id']} ({row['path']}) has {episode.images.shape[1:3]} images, the first "
                          f"episode {size} x {size}: export one image size at a time")
    own = _fps(row, episode)
    if own != fps:
        raise ExportError(f"episode {row['id']} ({row['path']}) runs at {own} fps, the first episode at {fps}: "
                          "export one control rate at a time")


@contextlib.contextmanager
def _quiet_encoder() -> Iterator[None]:
    """SVT-AV1 (LeRobot's video encoder) prints a banner of ~20 lines per episode unless ``SVT_LOG`` says less."""
    before = os.environ.get("SVT_LOG")
    os.environ.setdefault("SVT_LOG", "1")  # errors only
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("SVT_LOG", None)


def _move_into_place(tmp: Path, out: Path, force: bool) -> None:
    """``tmp`` becomes ``out``; a previous export at ``out`` is replaced (checked again: ``out`` may have changed)."""
    check_out(out, force)
    if out.is_dir() and not any(out.iterdir()):
        out.rmdir()
    if not out.exists():
        os.replace(tmp, out)
        return
    old = out.parent / f".{out.name}.old-{secrets.token_hex(4)}"
    os.replace(out, old)
    try:
        os.replace(tmp, out)
    except OSError:
        os.replace(old, out)  # the previous export back where it was
        raise
    shutil.rmtree(old)


def _write_episodes(ds: Any, cat: Catalog, rows: list[dict[str, Any]], first: Episode, size: int,
                    fps: int) -> tuple[list[dict[str, Any]], int]:
    """Add each episode of ``rows`` to the LeRobot dataset ``ds``: ``(the sidecar's lines, frames)``."""
    exported, frames = [], 0
    for k, row in enumerate(rows):
        episode = first if k == 0 else _load(cat, row)
        _check_episode(row, episode, size, fps)
        for frame in episode_frames(episode, bool(row["success"])):
            ds.add_frame(frame)
        ds.save_episode()
        frames += episode.length
        exported.append({"episode_index": len(exported), **{f: row[f] for f in CATALOG_FIELDS}})
    return exported, frames


def export_lerobot(catalog: str | os.PathLike, out: str | os.PathLike, *, repo_id: str | None = None,
                   force: bool = False) -> ExportReport:
    """Write every episode of ``catalog`` to ``out`` as a LeRobot dataset (see the module docstring).

    Raises :class:`ExportError` on bad input (before anything is written where it can be) and
    :class:`LeRobotUnavailableError` when ``lerobot`` is missing.
    """
    out = check_out(out, force)
    try:
        cat = Catalog(catalog, create=False)
    except FileNotFoundError as e:
        raise ExportError(str(e)) from None
    with cat:
        rows = cat.query("SELECT * FROM episodes ORDER BY id").dicts()
        if not rows:
            raise ExportError(f"the catalog {str(cat.path)!r} holds no episodes: collect some first (`bcz collect`)")
        missing = [r for r in rows if not cat.abspath(r["path"]).is_file()]
        if missing:
            first_missing = missing[0]
            raise ExportError(f"{len(missing)} catalogued episode file(s) are missing, the first "
                              f"{first_missing['path']!r} (id {first_missing['id']}): run `bcz db check --catalog "
                              f"{catalog}` and re-collect them")
        skipped = [int(r["id"]) for r in rows if r["length"] == 0]
        rows = [r for r in rows if r["length"] > 0]
        if not rows:
            raise ExportError(f"every episode of the catalog {str(cat.path)!r} has no step: there is nothing to export")
        LeRobotDataset, version = import_lerobot()
        first = _load(cat, rows[0])
        size, fps = int(np.asarray(first.images).shape[1]), _fps(rows[0], first)
        repo_id = repo_id or f"bcz/{out.name}"  # out is resolved (check_out)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.parent / f".{out.name}.partial-{secrets.token_hex(4)}"
        try:
            with _quiet_encoder():
                ds = LeRobotDataset.create(repo_id=repo_id, fps=fps, features=features(size), root=tmp,
                                           robot_type=ROBOT_TYPE, use_videos=True)
                try:
                    exported, frames = _write_episodes(ds, cat, rows, first, size, fps)
                except BaseException:
                    with contextlib.suppress(Exception):  # close its writers before the partial export goes
                        ds.finalize()
                    raise
                ds.finalize()
            with open(tmp / SIDECAR, "w") as f:
                f.writelines(json.dumps(e, sort_keys=True) + "\n" for e in exported)
            codebase = str(json.loads((tmp / "meta" / "info.json").read_text()).get("codebase_version", "?"))
            _move_into_place(tmp, out, force)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp)
    tasks = sorted({str(e["task"]) for e in exported})
    return ExportReport(out=out, repo_id=repo_id, episodes=len(exported), frames=frames, tasks=tasks, fps=fps,
                        lerobot_version=version, codebase_version=codebase, skipped=skipped)


__all__ = ["ACTION_NAMES", "IMAGE_KEY", "SIDECAR", "STATE_KEY", "STATE_NAMES", "ExportError", "ExportReport",
           "LeRobotUnavailableError", "check_out", "episode_fps", "episode_frames", "episode_state",
           "export_lerobot", "features", "import_lerobot", "is_lerobot_dataset"]
