"""One file per episode: the on-disk format of a demonstration (chapter 2; paper §4, App. B, App. G).

BC-Z's data are episodes: a teleoperator (or the policy, supervised) drives the
robot through one task, and every 10 Hz control step is kept. Here an episode is
one compressed NumPy archive (``np.savez_compressed``, a zip of ``.npy``
members, each with a CRC), read back with ``allow_pickle=False``.

Format version 1 -- members of the ``.npz`` (``T`` = number of control steps):

==================  ================  =============================================
member              shape, dtype      meaning
==================  ================  =============================================
``images``          (T+1, H, W, 3) u8 head-camera RGB before each step, and the final frame
``ee_pos``          (T+1, 3) f32      grip point, metres, world frame
``ee_quat``         (T+1, 4) f32      its orientation (w, x, y, z)
``gripper``         (T+1, 1) f32      measured closure in [0, 1] (1 = closed)
``joints``          (T+1, 7) f32      arm joint positions, radians
``actions``         (T, 7) f32        the *commanded* action of each step
                                      ``[dx, dy, dz, dax, day, daz, closure]``
``interventions``   (T,) bool         the step's action was the person's command
                                      (clutch held, App. A)
``engaged``         (T,) bool         the autonomous policy was engaged (App. A "Y")
``timestamps``      (T+1,) f64        simulated time of each state, seconds (10 Hz)
``metadata``        () str            JSON object, see below
==================  ================  =============================================

Two optional members, written together, hold the labels of a supervisor that
labels any state (the oracle, chapter 3): ``oracle_trajectory`` (T, L, 7) f32, the
oracle's L-step App. C trajectory from each recorded state, and ``oracle_mask``
(T, L) bool, which of its rows are valid (a row-0 False: the oracle had nothing
to do there, or the state is not to be learned from). A DART demonstration has
them (its executed actions are perturbed, so its commanded poses are not the
labels); the dataset then trains on them instead of the commanded-pose labels.

Observation ``t`` is the state in which action ``t`` was chosen; the extra last
observation is where the episode ended (App. C's adaptive state differences look
ahead to it). The JSON ``metadata`` holds ``format_version``, ``task`` (the
sentence), ``family``, ``kind`` (``expert`` / ``hgdagger`` / ``human``),
``operator``, ``robot``, ``seed``, ``distractors``, ``image_size``, ``success``
(the operator's label, App. A buttons "A" / "B" / "X"), ``detector_success``
(the simulator's success detector, when known), ``length`` (= T),
``interventions`` (the number of take-overs: runs of intervention steps while
the policy was engaged, §4's intervention rate), and ``created_at``.

Writes are atomic (:func:`write_episode`): the archive goes to a hidden temp
file in the same directory (``.<name>.<random>.tmp``), is flushed and
``fsync``-ed, then ``os.replace``-d onto its final name and the directory is
synced, so a process killed at any moment leaves either the whole file or no
file under the final name (at worst a stray ``.tmp`` that ``bcz db check``
lists). A truncated or corrupt file raises :class:`CorruptEpisodeError` naming
the file and what to do. The catalog (:mod:`bcz_lib.catalog`) indexes these
files; the label in the catalog is the one that counts after re-annotation
(App. G), the file keeps the label given at recording time.
"""

from __future__ import annotations

import json
import os
import secrets
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

FORMAT_VERSION = 1
SUFFIX = ".npz"
TMP_SUFFIX = ".tmp"
KINDS: tuple[str, ...] = ("expert", "hgdagger", "human")

#: member -> (dtype, trailing shape or None for images); the leading axis is T+1 (states) or T (steps).
STATE_FIELDS: dict[str, tuple[str, tuple[int, ...]]] = {
    "ee_pos": ("float32", (3,)), "ee_quat": ("float32", (4,)), "gripper": ("float32", (1,)),
    "joints": ("float32", (7,)),
}
STEP_FIELDS: dict[str, tuple[str, tuple[int, ...]]] = {
    "actions": ("float32", (7,)), "interventions": ("bool", ()), "engaged": ("bool", ()),
}
#: what a damaged archive raises while a member is read.
_READ_ERRORS = (zipfile.BadZipFile, ValueError, OSError, EOFError, zlib.error)
MEMBERS: tuple[str, ...] = ("images", *STATE_FIELDS, *STEP_FIELDS, "timestamps", "metadata")
OPTIONAL_MEMBERS: tuple[str, ...] = ("oracle_trajectory", "oracle_mask")  # the oracle's labels, both or neither


class CorruptEpisodeError(Exception):
    """An episode file that cannot be read: truncated, not a zip, a member missing or malformed."""

    def __init__(self, path: str | os.PathLike, reason: str) -> None:
        self.path = Path(path)
        self.reason = reason
        super().__init__(
            f"episode file {str(self.path)!r} is corrupt or truncated ({reason}). Nothing else is affected: "
            f"run `bcz db check` to list every bad file, then delete this one and re-collect it "
            f"(`bcz collect` with the same arguments redoes missing episodes)."
        )


def count_interventions(interventions: np.ndarray, engaged: np.ndarray) -> int:
    """Number of take-overs: maximal runs of intervention steps while the policy was engaged (§4)."""
    take = np.asarray(interventions, bool) & np.asarray(engaged, bool)
    if take.size == 0:
        return 0
    return int(take[0]) + int(np.count_nonzero(take[1:] & ~take[:-1]))


@dataclass
class Episode:
    """One recorded episode in memory (see the module docstring for the fields)."""

    images: np.ndarray
    ee_pos: np.ndarray
    ee_quat: np.ndarray
    gripper: np.ndarray
    joints: np.ndarray
    actions: np.ndarray
    interventions: np.ndarray
    engaged: np.ndarray
    timestamps: np.ndarray
    metadata: dict[str, Any] = field(default_factory=dict)
    oracle_trajectory: np.ndarray | None = None  # (T, L, 7) float32, the oracle's label of each state (optional)
    oracle_mask: np.ndarray | None = None  # (T, L) bool, its valid rows

    @property
    def length(self) -> int:
        """Number of control steps ``T`` (the observation arrays hold ``T + 1`` states)."""
        return int(len(self.actions))

    @property
    def success(self) -> bool:
        """The label given at recording time (the catalog may hold a re-annotated one)."""
        return bool(self.metadata.get("success", False))

    def problem(self) -> str | None:
        """What is inconsistent about the arrays and metadata (``None`` when they match the format)."""
        t = self.length
        img = np.asarray(self.images)
        if img.dtype != np.uint8 or img.ndim != 4 or img.shape[0] != t + 1 or img.shape[3] != 3:
            return f"images has shape {img.shape} {img.dtype}, expected ({t + 1}, H, W, 3) uint8 for {t} actions"
        for name, (dtype, tail) in {**STATE_FIELDS, **STEP_FIELDS}.items():
            a = np.asarray(getattr(self, name))
            shape = (t + 1 if name in STATE_FIELDS else t, *tail)
            if a.shape != shape or a.dtype != np.dtype(dtype):
                return f"{name} has shape {a.shape} {a.dtype}, expected {shape} {dtype}"
        ts = np.asarray(self.timestamps)
        if ts.shape != (t + 1,):
            return f"timestamps has shape {ts.shape}, expected ({t + 1},)"
        for key in ("task", "kind", "success"):
            if key not in self.metadata:
                return f"metadata lacks {key!r}"
        return self._oracle_problem()

    def _oracle_problem(self) -> str | None:
        if (self.oracle_trajectory is None) != (self.oracle_mask is None):
            return "oracle_trajectory and oracle_mask come together: one of them is missing"
        if self.oracle_trajectory is None:
            return None
        traj, mask, t = np.asarray(self.oracle_trajectory), np.asarray(self.oracle_mask), self.length
        if traj.dtype != np.float32 or traj.ndim != 3 or traj.shape[0] != t or traj.shape[2] != 7:
            return f"oracle_trajectory has shape {traj.shape} {traj.dtype}, expected ({t}, L, 7) float32"
        if mask.dtype != np.bool_ or mask.shape != traj.shape[:2]:
            return f"oracle_mask has shape {mask.shape} {mask.dtype}, expected {traj.shape[:2]} bool"
        return None

    def validate(self) -> None:
        """Raise ``ValueError`` unless every array has the documented shape and dtype."""
        problem = self.problem()
        if problem:
            raise ValueError(f"inconsistent episode: {problem}")


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # e.g. a platform without directory fds
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def is_temp_file(path: str | os.PathLike) -> bool:
    """True for the hidden temp files :func:`write_episode` uses (left behind only by a killed writer)."""
    name = Path(path).name
    return name.startswith(".") and name.endswith(TMP_SUFFIX)


def write_episode(path: str | os.PathLike, episode: Episode) -> Path:
    """Write ``episode`` to ``path`` atomically (temp file + fsync + ``os.replace``); return the path.

    ``metadata`` is completed with ``format_version``, ``length``,
    ``interventions`` and ``image_size`` from the arrays.
    """
    path = Path(path)
    if path.suffix != SUFFIX:
        raise ValueError(f"episode files end in {SUFFIX}, got {str(path)!r}")
    episode.validate()
    meta = dict(episode.metadata)
    meta.update(format_version=FORMAT_VERSION, length=episode.length,
                interventions=count_interventions(episode.interventions, episode.engaged),
                image_size=int(np.asarray(episode.images).shape[1]))
    if meta.get("kind") not in KINDS:
        raise ValueError(f"metadata kind must be one of {KINDS}, got {meta.get('kind')!r}")
    episode.metadata = meta
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.{secrets.token_hex(4)}{TMP_SUFFIX}"
    arrays = {name: np.asarray(getattr(episode, name)) for name in MEMBERS if name != "metadata"}
    if episode.oracle_trajectory is not None:
        arrays.update({name: np.asarray(getattr(episode, name)) for name in OPTIONAL_MEMBERS})
    arrays["timestamps"] = arrays["timestamps"].astype(np.float64)
    try:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, metadata=np.array(json.dumps(meta, sort_keys=True)), **arrays)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
    return path


def _open(path: Path) -> np.lib.npyio.NpzFile:
    if not path.exists():
        raise FileNotFoundError(f"no episode file {str(path)!r}")
    try:
        return np.load(path, allow_pickle=False)
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        raise CorruptEpisodeError(path, f"not a readable archive: {e}") from None


def _metadata(path: Path, z: np.lib.npyio.NpzFile) -> dict[str, Any]:
    try:
        meta = json.loads(str(z["metadata"]))
    except KeyError:
        raise CorruptEpisodeError(path, "no metadata member") from None
    except _READ_ERRORS as e:
        raise CorruptEpisodeError(path, f"metadata unreadable: {e}") from None
    if not isinstance(meta, dict):
        raise CorruptEpisodeError(path, "metadata is not a JSON object")
    version = meta.get("format_version")
    if version != FORMAT_VERSION:
        raise CorruptEpisodeError(path, f"format version {version!r}, this library reads {FORMAT_VERSION}")
    return meta


def read_metadata(path: str | os.PathLike) -> dict[str, Any]:
    """Only the JSON metadata of an episode file (fast: the images are not decompressed)."""
    path = Path(path)
    with _open(path) as z:
        return _metadata(path, z)


def read_episode(path: str | os.PathLike) -> Episode:
    """Read a whole episode, checking every member's CRC, shape and dtype.

    Raises :class:`CorruptEpisodeError` (naming the file) for a truncated or
    corrupt file and ``FileNotFoundError`` for a missing one.
    """
    path = Path(path)
    with _open(path) as z:
        meta = _metadata(path, z)
        arrays: dict[str, np.ndarray] = {}
        for name in MEMBERS:
            if name == "metadata":
                continue
            try:
                arrays[name] = z[name]
            except KeyError:
                raise CorruptEpisodeError(path, f"member {name!r} missing") from None
            except _READ_ERRORS as e:
                raise CorruptEpisodeError(path, f"member {name!r} unreadable: {e}") from None
        for name in OPTIONAL_MEMBERS:
            if name in z.files:
                try:
                    arrays[name] = z[name]
                except _READ_ERRORS as e:
                    raise CorruptEpisodeError(path, f"member {name!r} unreadable: {e}") from None
    episode = Episode(**arrays, metadata=meta)
    problem = episode.problem()
    if problem:
        raise CorruptEpisodeError(path, problem)
    if meta.get("length") != episode.length:
        raise CorruptEpisodeError(path, f"metadata says {meta.get('length')} steps, arrays hold {episode.length}")
    return episode


__all__ = ["FORMAT_VERSION", "KINDS", "OPTIONAL_MEMBERS", "CorruptEpisodeError", "Episode", "count_interventions", "is_temp_file",
           "read_episode", "read_metadata", "write_episode"]
