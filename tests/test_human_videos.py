"""Human videos of chapter 6 (paper §4, §5.1, App. B): a floating hand without an arm, 5x faster than the
robot, in random rooms and from random viewpoints; recorded resumably; held-out tasks only in heldout-eval."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bcz_lib import human_videos as hv
from bcz_lib.catalog import Catalog
from bcz_lib.episodes import read_episode

SIZE = 32


@pytest.fixture(scope="module")
def camera():
    from bcz_lib.sim.render import Camera

    cam = Camera()
    yield cam
    cam.close()


def _robot_length(task: str, seed: int, camera) -> tuple[int, bool]:
    """Steps the robot expert (the fastest operator, same scene) needs for ``task``."""
    from bcz_lib.experts import expert_for
    from bcz_lib.sim.env import make_env

    env = make_env(task, distractors=1, seed=seed, render_images=False, camera=camera)
    try:
        env.reset(seed=seed)
        expert = expert_for(task, "ada", seed)
        expert.reset(env)
        steps, done, success = 0, False, False
        while not done:
            _, _, terminated, truncated, info = env.step(expert.act(env))
            steps, done, success = steps + 1, terminated or truncated, success or info["success"]
        return steps, success
    finally:
        env.close()


def test_the_hand_has_no_arm():
    scene = hv.hand_scene(("eraser", "ceramic bowl"), room_id=3, human="kemi")
    m = scene.model
    arm = {m.body(f"panda0_link{i}").id for i in range(7)}
    hand = {m.body(n).id for n in ("panda0_link7", "panda0_leftfinger", "panda0_rightfinger")}
    drawn = [g for g in range(m.ngeom) if m.geom_group[g] < 3]  # what the default camera options draw
    assert not [g for g in drawn if m.geom_bodyid[g] in arm]  # nothing of the arm is visible ...
    assert not [g for g in range(m.ngeom) if m.geom_bodyid[g] in arm and m.geom_contype[g]]  # ... or tangible
    hand_geoms = [g for g in drawn if m.geom_bodyid[g] in hand]
    assert hand_geoms and all(m.geom_group[g] == hv.HAND_GROUP for g in hand_geoms)  # only the skin is drawn
    assert "arm" not in scene.geom_label and "gripper" in scene.geom_label  # the fingers still grasp
    skin = np.array(hv.get_human("kemi").skin, np.float32)
    assert any(np.allclose(m.geom_rgba[g], skin) for g in hand_geoms)


def test_the_hand_is_faster_and_detectors_pass(camera):
    ratios = {}
    for task, seed in (("place the pepper in the ceramic bowl", 3), ("knock the eraser over", 0),
                       ("push the eraser across the table", 1)):
        rec = hv.record_human_video(task, seed=seed, room_id=seed, human=seed, views=1, image_size=SIZE,
                                    distractors=1, camera=camera)
        assert rec.success, task  # the task's success detector fired on the hand's video
        ep = rec.episodes[0]
        assert ep.length == math.ceil(rec.robot_steps / hv.SPEEDUP)  # 1 frame in 5, first and last kept
        robot_steps, _ = _robot_length(task, seed, camera)
        ratios[task] = robot_steps / ep.length
        assert ep.metadata["kind"] == "human" and ep.metadata["detector_success"]
        assert np.isnan(ep.joints).all() and not ep.actions.any()  # no arm, no robot actions
        assert ep.images.shape == (ep.length + 1, SIZE, SIZE, 3)
    assert min(ratios.values()) >= 4, ratios


def test_viewpoints_and_rooms_differ_across_seeds(camera):
    views = [hv.sample_viewpoints(np.random.default_rng([s, 7]), 2) for s in range(4)]
    flat = [v for vs in views for v in vs]
    assert len({(v.azimuth, v.elevation, v.distance) for v in flat}) == len(flat)
    assert len({hv.room(i).table_rgb1 for i in range(hv.N_ROOMS)}) == hv.N_ROOMS
    assert hv.room(5) == hv.room(5)  # a pure function of the id
    specs = hv.schedule_videos(["knock the eraser over"], 8, seed=0, views=2)
    assert len({s.room for s in specs}) > 1 and len({s.seed for s in specs}) == len(specs)
    firsts = [hv.record_human_video("knock the eraser over", seed=s, room_id=s, human=s, views=2, image_size=SIZE,
                                    max_steps=1, camera=camera).episodes for s in (0, 1)]
    frames = [ep.images[0].astype(int) for eps in firsts for ep in eps]
    for i in range(len(frames)):
        for j in range(i + 1, len(frames)):
            assert np.abs(frames[i] - frames[j]).mean() > 5  # other viewpoints, rooms and scenes


def test_schedule_splits():
    specs = hv.schedule_videos(["pick up apple", "knock the eraser over"], 6, seed=1, views=2, val_rollouts=1)
    held = [s for s in specs if s.task == "pick up apple"]
    train = [s for s in specs if s.task == "knock the eraser over"]
    assert len(held) == len(train) == 3
    assert {s.split for s in held} == {"heldout-eval"}
    assert sorted(s.split for s in train) == ["train", "train", "val"]
    assert specs == hv.schedule_videos(["pick up apple", "knock the eraser over"], 6, seed=1, views=2)


def test_collection_is_resumable_and_keeps_heldout_out_of_train(tmp_path):
    out = tmp_path / "human"
    tasks = ["pick up apple", "knock the eraser over"]  # a held-out task and a training task
    kw = dict(views=2, image_size=SIZE, max_steps=4, seed=2, progress=False)
    res = hv.collect_human_videos(tasks, 4, out, **kw)
    assert res.total == 8 and res.collected == 8
    with Catalog(out) as cat:
        rows = cat.query("SELECT task, split, kind, robot FROM episodes").dicts()
        assert {r["kind"] for r in rows} == {"human"} and {r["robot"] for r in rows} == {None}
        assert {r["split"] for r in rows if r["task"] == "pick up apple"} == {"heldout-eval"}
        assert {r["split"] for r in rows if r["task"] == "knock the eraser over"} == {"train", "val"}
        assert cat.check().ok
        path = cat.abspath(cat.query("SELECT path FROM episodes ORDER BY id LIMIT 1")[0][0])
    again = hv.collect_human_videos(tasks, 4, out, **kw)
    assert again.collected == 0 and again.already == 8
    before = read_episode(path)
    path.unlink()
    repaired = hv.collect_human_videos(tasks, 4, out, **kw)
    assert repaired.repaired == 1 and repaired.collected == 1
    assert np.array_equal(read_episode(path).images, before.images)  # same seed, same video
    from bcz_lib.collect import CollectArgumentsError

    with pytest.raises(CollectArgumentsError):
        hv.collect_human_videos(tasks, 6, out, **kw)


def test_cli(tmp_path, capsys):
    from bcz_lib.commands import main

    rc = main(["human-videos", "--tasks", "knock the bottle over", "--videos-per-task", "2", "--views", "2",
               "--image-size", str(SIZE), "--max-steps", "3", "--out", str(tmp_path / "h"), "--no-progress", "--json"])
    assert rc == 0
    assert '"collected": 2' in capsys.readouterr().out
    assert main(["human-videos", "--tasks", "knock the bottles over", "--out", str(tmp_path / "x")]) == 2
