"""The transcribed paper tables cover exactly the registry's tasks (chapters 4 and 7)."""

from bcz_lib import paper
from bcz_lib.tasks import heldout_tasks, train_tasks


def test_tables_match_the_task_registry():
    assert list(paper.TRAIN_21) == [t.sentence for t in train_tasks("21-task")]
    assert list(paper.HELDOUT) == [t.sentence for t in heldout_tasks()]


def test_rates_are_fractions_and_overall_rows_agree_roughly():
    for table in (paper.TRAIN_21, paper.HELDOUT):
        for cells in table.values():
            for mean, std in cells.values():
                assert 0 <= mean <= 1 and (std is None or 0 <= std < 0.4)
    for key, overall in paper.TRAIN_21_OVERALL.items():
        mean = sum(c[key][0] for c in paper.TRAIN_21.values()) / len(paper.TRAIN_21)
        assert abs(mean - overall) < 0.02, key


def test_ablation_rows_are_the_papers():
    assert paper.ABLATION_1TASK["multi-task, language"] == paper.TRAIN_21["place the bottle in the ceramic bowl"]["language"]
    assert paper.ABLATION_1TASK["multi-task, one-hot"] == paper.TRAIN_21["place the bottle in the ceramic bowl"]["onehot"]
    assert paper.ABLATION_1TASK["single-task, 1000 demos"][0] < paper.SIM_SINGLE_TASK["randomised scenes, 40 demos"][0]
    assert paper.SIM_SINGLE_TASK["fixed scene, 37 demos"] == (0.972, 0.007)


def test_video_tables_are_the_papers():
    assert list(paper.VIDEO_BATCH.values()) == [0.84, 0.80, 0.74]  # task-based sampling is best
    assert set(paper.REBUTTAL) <= set(paper.HELDOUT)
    for sentence, cells in paper.REBUTTAL.items():
        assert cells["video"] == paper.HELDOUT[sentence]["video_4_5"]  # the same video-conditioned runs
    mean = sum(c["tecnet"][0] for c in paper.REBUTTAL.values()) / len(paper.REBUTTAL)
    assert abs(mean - 0.086) < 0.002  # the table's "Average (held-out)" row, 8.6%
