"""The task registry: the paper's 100 + 28 sentences (chapter 1; paper §4, App. B)."""

from __future__ import annotations

import json

import pytest

from bcz_lib import commands, success, tasks
from bcz_lib.object_sets import ALL_OBJECTS, OBJECT_SET_1, OBJECT_SET_2, TABLE_SURFACE


def test_family_counts():
    assert len(tasks.train_tasks()) == 100
    assert len(tasks.train_tasks("21-task")) == 21
    assert len(tasks.train_tasks("79-task")) == 79
    assert len(tasks.heldout_tasks()) == 28
    assert len(tasks.all_tasks()) == 128
    assert tasks.TRAIN_TASKS[:21] == tasks.train_tasks("21-task")
    groups = [t.heldout_group for t in tasks.heldout_tasks()]
    assert groups == ["within-set-2"] * 4 + ["mixed-sets"] * 24


def test_sentences_unique_and_disjoint():
    sentences = [t.sentence for t in tasks.all_tasks()]
    assert len(set(sentences)) == 128
    train = {t.sentence for t in tasks.train_tasks()}
    heldout = {t.sentence for t in tasks.heldout_tasks()}
    assert not train & heldout
    for t in tasks.all_tasks():
        assert t.sentence == t.sentence.strip().lower() and not set(t.sentence) & set("'\"`")


@pytest.mark.parametrize(
    "sentence, family",
    [
        ("knock the eraser over", "21-task"),
        ("stand the bottle upright", "21-task"),
        ("place the ceramic cup over the eraser", "21-task"),
        ("move the arm in a circular motion", "21-task"),
        ("wipe purple bowl with sponge", "79-task"),
        ("place sponge in table surface", "79-task"),
        ("place fork in paper cup", "79-task"),
        ("stack bowls into tray", "79-task"),
        ("place sponge in tray", "heldout"),
        ("pick up the red bowl", "heldout"),
        ("wipe table surface with banana", "heldout"),
        ("push red bowl across the table", "heldout"),
    ],
)
def test_specific_sentences_verbatim(sentence, family):
    assert tasks.get_task(sentence).family == family


def test_paper_order_first_and_last():
    assert tasks.TRAIN_TASKS[0].sentence == "knock the eraser over"
    assert tasks.TRAIN_TASKS[20].sentence == "stand the bottle upright"
    assert tasks.TRAIN_TASKS[21].sentence == "wipe purple bowl with sponge"
    assert tasks.TRAIN_TASKS[99].sentence == "stack bowls into tray"
    assert tasks.HELDOUT_TASKS[0].sentence == "place sponge in tray"
    assert tasks.HELDOUT_TASKS[-1].sentence == "push red bowl across the table"


def test_eight_task_subset_and_demo_lengths():
    eight = [t.sentence for t in tasks.TRAIN_TASKS if t.eight_task]
    assert len(eight) == 8
    assert "place the bottle in the ceramic bowl" in eight and "knock the eraser over" not in eight
    lengths = [t.demo_length for t in tasks.train_tasks("21-task")]
    assert lengths == sorted(lengths) and lengths[0] == 54 and lengths[-1] == 186
    assert 115 <= sum(lengths) / 21 < 116  # the table's "Overall" row says 115 (115.7, truncated)
    assert all(t.demo_length is None for t in tasks.train_tasks("79-task"))


def test_every_object_name_is_valid():
    for t in tasks.all_tasks():
        assert t.skill in tasks.SKILLS
        for name in t.objects:
            assert name in ALL_OBJECTS, (t.sentence, name)
        assert t.target is None or t.target in ALL_OBJECTS or t.target == TABLE_SURFACE
        assert (t.relation is not None) == (t.skill == "pick-place")


def test_families_use_their_object_sets():
    for t in tasks.train_tasks("21-task"):
        assert set(tasks.scene_objects(t)) <= set(OBJECT_SET_1), t.sentence
    for t in tasks.train_tasks("79-task"):
        assert set(tasks.scene_objects(t)) <= set(OBJECT_SET_2), t.sentence
    for t in tasks.heldout_tasks()[:4]:
        assert set(tasks.scene_objects(t)) <= set(OBJECT_SET_2), t.sentence


def test_parsed_meanings():
    t = tasks.get_task("wipe tray with sponge")
    assert (t.skill, t.objects, t.target) == ("wipe", ("sponge",), "tray")
    t = tasks.get_task("wipe the white sponge on the table")
    assert (t.skill, t.objects, t.target) == ("wipe", ("white sponge",), TABLE_SURFACE)
    t = tasks.get_task("place the ceramic cup over the eraser")
    assert (t.skill, t.objects, t.target, t.relation) == ("pick-place", ("ceramic cup",), "eraser", "over")
    t = tasks.get_task("place sponge in table surface")
    assert (t.skill, t.target, t.relation) == ("pick-place", TABLE_SURFACE, "in")
    t = tasks.get_task("stack cups into tray")
    assert (t.skill, t.objects, t.target) == ("stack", ("metal cup", "plastic cup", "paper cup"), "tray")
    t = tasks.get_task("stack bowls on top of each other")
    assert (t.objects, t.target) == (("purple bowl", "red bowl"), None)
    assert tasks.get_task("move the arm in a circular motion").objects == ()
    assert tasks.get_task("drag the ceramic bowl in a circle").objects == ("ceramic bowl",)
    assert tasks.get_task("pick up the red bowl").objects == ("red bowl",)
    assert tasks.get_task("drag grapes across the table").skill == "drag"


def test_get_task_tolerance():
    t = tasks.get_task("knock the eraser over")
    assert tasks.get_task("  `Knock the Eraser over'  ") is t
    assert tasks.get_task("\u2018knock the eraser over\u2019") is t
    assert tasks.get_task('"KNOCK THE ERASER OVER"\n') is t
    assert tasks.get_task(t) is t
    with pytest.raises(tasks.UnknownTaskError):
        tasks.get_task("knock  the eraser over")  # inner whitespace is not tolerated


def test_unknown_sentence_names_close_matches():
    with pytest.raises(KeyError) as info:
        tasks.get_task("place the peper in the ceramic bowl")
    message = str(info.value)
    assert isinstance(info.value, tasks.UnknownTaskError)
    assert "'place the pepper in the ceramic bowl'" in message
    assert message.count("'place") >= 3 and "bcz tasks" in message


def test_scene_objects_and_distractors():
    t = tasks.get_task("place the pepper in the ceramic bowl")
    assert tasks.scene_objects(t) == ("pepper", "ceramic bowl")
    pool = tasks.distractor_pool(t)
    assert set(pool) == set(OBJECT_SET_1) - {"pepper", "ceramic bowl"}
    assert tasks.scene_objects("place sponge in table surface") == ("sponge",)
    assert tasks.scene_objects("move the arm in a circular motion") == ()
    assert set(tasks.distractor_pool("place sponge in tray")) == set(OBJECT_SET_2) - {"sponge", "tray"}
    mixed = tasks.distractor_pool("place banana in ceramic bowl")
    assert set(mixed) == set(ALL_OBJECTS) - {"banana", "ceramic bowl"}
    assert set(tasks.distractor_pool("stack cups into tray")).isdisjoint({"metal cup", "plastic cup", "paper cup", "tray"})
    for t in tasks.all_tasks():
        assert len(tasks.distractor_pool(t)) >= 4, t.sentence  # room for 4-5 distractors


def test_task_index_stable_and_train_only():
    indices = [tasks.task_index(t.sentence) for t in tasks.train_tasks()]
    assert indices == list(range(100))
    assert tasks.task_index("knock the eraser over") == 0
    assert tasks.task_index("stack bowls into tray") == 99
    with pytest.raises(ValueError):
        tasks.task_index("place sponge in tray")
    assert tasks.is_heldout("place sponge in tray") and not tasks.is_heldout("place sponge in red bowl")


def test_every_skill_has_a_detector():
    assert set(success.SKILL_DETECTORS) == set(tasks.SKILLS)
    for t in tasks.all_tasks():
        detector = success.detector_for(t)
        assert isinstance(detector, success.SuccessDetector) and detector.task is t


def test_cli_json(capsys):
    assert commands.main(["tasks", "--json"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    data = json.loads(last)
    assert set(data) == {"train", "heldout"}
    assert len(data["train"]) == 100 and len(data["heldout"]) == 28
    for row in data["train"] + data["heldout"]:
        assert set(row) == {"sentence", "family", "skill", "objects"}
    assert data["train"][0] == {
        "sentence": "knock the eraser over", "family": "21-task", "skill": "knock-over", "objects": ["eraser"],
    }


def test_cli_table_and_family_filter(capsys):
    assert commands.main(["tasks"]) == 0
    out = capsys.readouterr().out
    assert "place the ceramic cup over the eraser" in out and "pick up the red bowl" in out
    assert commands.main(["tasks", "--family", "heldout", "--json"]) == 0
    data = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert data["train"] == [] and len(data["heldout"]) == 28
