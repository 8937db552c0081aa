"""Chapter 5's stages: HG-DAgger runs, their deployed policies, and the equal-data ablation (chapter 5; paper §5.2).

``dagger-8`` runs :data:`DAGGER_ITERATIONS` HG-DAgger iterations on the 8-task
subset from the shipped language policy and :data:`DAGGER_EXPERT_EPISODES`
expert demonstrations per task, then trains a policy from scratch on the
aggregate; ``dagger-live`` runs three on the four tasks the shipped policy
sometimes does alone (the live metric); ``dagger-1`` repeats the ablation on
the paper's one task. Each iteration's deployed policy is evaluated
autonomously, and the expert-only arms get the same amount of data and the
same recipe (:mod:`bcz_lib.recipes`).

``dagger-21-<conditioning>-<start>-<k>`` (issue 21) runs HG-DAgger over the
whole 21-task family with the oracle as supervisor (``--supervisor oracle``:
judged by :data:`bcz_lib.gate.ORACLE_RULE`, its take-overs labelled by the
oracle), one iteration per stage, so that each fits a session and a cut one
resumes; ``<start>`` is one of :data:`ORACLE_STARTS`: ``oracle`` from the
policy trained on the DART demonstrations (``train-21-<conditioning>-dart``),
``x400`` from chapter 4's best policy (attempt 8), deployed through its
temporal ensemble, ``own400`` the same aggregated with attempt 8's own
demonstrations, and ``share`` own400 with a fixed share of every batch drawn
from the take-overs. :data:`STAGES` is this chapter's part of
:data:`bcz_lib.reproduce.STAGES`.
"""

from __future__ import annotations

import json
import shlex
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

from bcz_lib.pipeline import Stage
from bcz_lib.recipes import (DEMOS_21, DEMOS_21_DART, DEMOS_21_MOST, ONE_TASK, RUNS, attempt8_checkpoint,
                             catalog_file, dart_run, export_checkpoint, shipped_checkpoint)
from bcz_lib.runs import data_dir, repo_relative, repo_root

DAGGER_ITERATIONS = 4
DAGGER_EXPERT_EPISODES = 40
DAGGER_FINAL_STEPS = 6000
DAGGER_RUN = f"{RUNS}/ch5_dagger8"
LIVE_TASKS = ("knock the bottle over", "push the ceramic bowl across the table", "move the arm in a circular motion",
              "knock the eraser over")
LIVE_RUN = f"{RUNS}/ch5_dagger_live"
ONE_RUN = f"{RUNS}/ch5_dagger1"
ONE_FINAL_STEPS = 3000  # a shorter recipe than the 8-task arms': one task, and the session's budget
ORACLE_ITERATIONS_21 = 6  # HG-DAgger iterations over the 21-task family with the oracle supervising (issue 21)
ORACLE_EPISODES_21 = 10  # shared-autonomy episodes per task per iteration: 210 an iteration
ORACLE_TRAIN_STEPS_21 = 3000  # fine-tuning steps per iteration on the aggregate (the 12,000-step recipe's quarter)


class OracleStart(NamedTuple):
    """One oracle-supervised run over the 21-task family: what it starts from and how it differs."""

    describe: str
    checkpoint: Callable[[str], str]  # conditioning -> the policy deployed in iteration 1
    catalog: str  # the demonstrations the take-overs are aggregated with
    flags: tuple[str, ...]  # ``bcz dagger`` flags beyond the oracle's
    minutes: int  # per iteration (collection and fine-tuning), beside one other job


DEPLOY_AS_EVALUATED = ("--failed-takeovers", "--ensemble", "10")  # the x400 runs' flags (chapter 5 says why)
TAKEOVER_SHARE = 0.2  # the "share" run: a fifth of each batch from the take-overs

#: The oracle-supervised runs, by the suffix of their stages and run folders.
ORACLE_STARTS: dict[str, OracleStart] = {
    "oracle": OracleStart("the DART policy (train-21-<c>-dart), aggregated with its DART demos; successful "
                          "episodes' take-overs, step 0 executed",
                          lambda c: f"{dart_run(c)}/policy.safetensors", DEMOS_21_DART, (), 35),
    "x400": OracleStart("chapter 4's best policy (attempt 8, 400 demos per task), aggregated with the 40 DART demos "
                        "per task; the take-overs of failed episodes too, the policy driving through the temporal "
                        "ensemble it is evaluated with", attempt8_checkpoint, DEMOS_21_DART, DEPLOY_AS_EVALUATED, 45),
    "own400": OracleStart("attempt 8 as x400, aggregated with its own 400 scripted demos per task (demos-21x400)",
                          attempt8_checkpoint, DEMOS_21_MOST, DEPLOY_AS_EVALUATED, 50),
    "share": OracleStart(f"own400 with a {TAKEOVER_SHARE:.0%} share of every fine-tuning batch drawn from the "
                         "take-overs (in own400 they are under 1% of the states)", attempt8_checkpoint, DEMOS_21_MOST,
                         (*DEPLOY_AS_EVALUATED, "--takeover-share", str(TAKEOVER_SHARE)), 50),
}


def _iteration_checkpoint(k: int) -> str:
    """The policy HG-DAgger iteration ``k`` of ``dagger-8`` deploys: the shipped one (k = 1) or iteration k - 1's."""
    return shipped_checkpoint("language") if k == 1 else f"{DAGGER_RUN}/iter_{k - 1:02d}/train/policy.safetensors"


def _live_checkpoint(k: int) -> str:
    """The same for the live run (``dagger-live``)."""
    return shipped_checkpoint("language") if k == 1 else f"{LIVE_RUN}/iter_{k - 1:02d}/train/policy.safetensors"


def _ablation_checkpoint(arm: str) -> str:
    """Chapter 5's equal-data arms on the 8-task subset: expert demos alone, or HG-DAgger's final policy."""
    return f"{RUNS}/ch5_expert8/policy.safetensors" if arm == "expert" else f"{DAGGER_RUN}/final/policy.safetensors"


def _one_checkpoint(arm: str) -> str:
    """The same arms on the paper's one task."""
    return f"{RUNS}/ch5_expert1/policy.safetensors" if arm == "expert" else f"{ONE_RUN}/final/policy.safetensors"


def _eight_tasks() -> list[str]:
    from bcz_lib.tasks import train_tasks

    return [t.sentence for t in train_tasks("21-task") if t.eight_task]


def _dagger_argv() -> tuple[str, ...]:
    return ("dagger", "--catalog", DEMOS_21, "--family", "8-task", "--policy", shipped_checkpoint("language"),
            "--iterations", str(DAGGER_ITERATIONS), "--episodes", "10", "--expert-episodes",
            str(DAGGER_EXPERT_EPISODES), "--final-steps", str(DAGGER_FINAL_STEPS), "--seed", "0", "--workers", "1",
            "--out", DAGGER_RUN, "--no-progress")


def _dagger_live_argv() -> tuple[str, ...]:
    return ("dagger", "--catalog", DEMOS_21, "--tasks", *LIVE_TASKS, "--policy", shipped_checkpoint("language"),
            "--iterations", "3", "--episodes", "10", "--seed", "0", "--workers", "1", "--out", LIVE_RUN,
            "--no-progress")


def _live_eval_argv(k: int) -> tuple[str, ...]:
    return ("eval", "--checkpoint", _live_checkpoint(k), "--tasks", *LIVE_TASKS, "--episodes", "10", "--distractors", "1-5",
            "--seed", "0", "--conditioning", "language", "--n-envs", "4", "--no-progress", "--out",
            f"data/results/ch5_live_iteration{k}.json")


def _dagger_one_argv() -> tuple[str, ...]:
    return ("dagger", "--catalog", DEMOS_21, "--tasks", ONE_TASK, "--policy", shipped_checkpoint("language"),
            "--iterations", str(DAGGER_ITERATIONS), "--episodes", "10", "--train-steps", "500", "--expert-episodes",
            str(DAGGER_EXPERT_EPISODES), "--final-steps", str(ONE_FINAL_STEPS), "--seed", "0", "--workers", "1",
            "--out", ONE_RUN, "--no-progress")


def _expert_one_argv() -> tuple[str, ...]:
    return ("train", "--catalog", f"{DEMOS_21}/catalog.sqlite", "--tasks", ONE_TASK, "--conditioning", "language",
            "--balanced", "--steps", str(ONE_FINAL_STEPS), "--lr-schedule", "cosine", "--warmup-steps", "300",
            "--val-every", "1000", "--checkpoint-every", "500", "--threads", "1", "--seed", "0",
            "--out", f"{RUNS}/ch5_expert1", "--no-progress")


def _one_eval_argv(arm: str) -> tuple[str, ...]:
    return ("eval", "--checkpoint", _one_checkpoint(arm), "--tasks", ONE_TASK, "--episodes", "20", "--distractors", "1-5",
            "--seed", "0", "--conditioning", "language", "--n-envs", "4", "--no-progress", "--out",
            f"data/results/ch5_ablation_{arm}_1task.json")


def _oracle21_run(conditioning: str, start: str) -> str:
    return f"{RUNS}/ch5_dagger21_{conditioning}_{start}"


def oracle21_checkpoint(conditioning: str, k: int, start: str = "oracle") -> str:
    """The policy the oracle-supervised run ``start`` (:data:`ORACLE_STARTS`) trains in iteration ``k``
    (``k = 0``: the policy it starts from)."""
    if k == 0:
        return ORACLE_STARTS[start].checkpoint(conditioning)
    return f"{_oracle21_run(conditioning, start)}/iter_{k:02d}/train/policy.safetensors"


def _oracle21_result(conditioning: str, k: int, start: str) -> str:
    return f"data/results/ch5_dagger21_{conditioning}_{start}/iteration_{k:02d}.json"


def oracle21_eval_result(conditioning: str, k: int, start: str = "oracle") -> str:
    """Where chapter 4's evaluation of iteration ``k``'s policy goes (stage ``eval-21-<conditioning>-<start>-<k>``)."""
    return f"data/results/ch5_dagger21_{conditioning}_{start}/eval_iteration_{k:02d}.json"


def _oracle21_argv(conditioning: str, k: int, start: str) -> tuple[str, ...]:
    """``bcz dagger`` run to iteration ``k``: it skips the iterations already in the run folder, so each stage
    adds one (resumable within it, as ``bcz dagger`` is)."""
    return ("dagger", "--catalog", ORACLE_STARTS[start].catalog, "--family", "21-task", "--policy",
            oracle21_checkpoint(conditioning, 0, start), "--supervisor", "oracle", *ORACLE_STARTS[start].flags,
            "--iterations", str(k), "--episodes", str(ORACLE_EPISODES_21), "--train-steps", str(ORACLE_TRAIN_STEPS_21),
            "--seed", "0", "--workers", "1", "--out", _oracle21_run(conditioning, start), "--no-progress")


def _ship_iterations(run: str, name: str, argv: tuple[str, ...], iteration: int | None = None) -> None:
    """Copy a run's ``iterations.json`` (every row carries its commit) into ``data/results/<name>``, paths
    repo-relative; with ``iteration``, only that row, beside the run's config."""
    doc = json.loads((repo_root() / run / "iterations.json").read_text())
    if iteration is not None:
        row = next(r for r in doc["iterations"] if int(r["iteration"]) == iteration)
        doc = {"config": doc["config"], **row}
    doc = repo_relative({**doc, "command": "bcz " + shlex.join(argv)})
    dest = data_dir() / "results" / name
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_text(json.dumps(doc, indent=1))


def _ship_iteration(conditioning: str, k: int, start: str) -> None:
    """Copy iteration ``k``'s row of the oracle-supervised run into ``data/results``."""
    _ship_iterations(_oracle21_run(conditioning, start),
                     str(Path(_oracle21_result(conditioning, k, start)).relative_to("data/results")),
                     _oracle21_argv(conditioning, k, start), iteration=k)


#: Issue 21's policy of record per conditioning: the oracle-supervised run and iteration it is exported
#: from, chosen on chapter 4's evaluation (seed 0) before it is checked on a seed chosen by someone else.
#: Iteration 0 is the policy the run starts from: for language, attempt 8 itself (88/210 on seed 0), since
#: its own400 iteration 1 did no better (79/210).
RECORD_21: dict[str, tuple[str, int]] = {"onehot": ("own400", 1), "language": ("own400", 0)}
RECORD_DEPLOY = {"ensemble": 10}  # how it is run: chapter 4's temporal ensemble (bcz eval's default for it)
#: The seed the policy of record is checked on: picked by a helper from the SHA-256 of a phrase of its own
#: ("copper lanterns drift over quiet marsh"), after the one-hot record was chosen on seed 0.
RECORD_CHECK_SEED = 421528951


def record_checkpoint(conditioning: str) -> str:
    """The 21-task policy of record (issue 21): ``data/checkpoints/policy21_<conditioning>.safetensors``."""
    return f"data/checkpoints/policy21_{conditioning}.safetensors"


def _record_source(conditioning: str) -> str:
    """Which policy the record is: ``run <start>, iteration <k>`` or, at k = 0, what that run starts from."""
    start, k = RECORD_21[conditioning]
    return f"HG-DAgger run {start}'s iteration {k}" if k else f"{Path(oracle21_checkpoint(conditioning, 0, start)).name} (chapter 4's attempt 8)"


def _export_record(conditioning: str) -> None:
    """fp16 copy of :data:`RECORD_21`'s policy with :data:`RECORD_DEPLOY`, and the command that made it: the
    ``bcz dagger`` run's, or (iteration 0) the one the starting checkpoint already records."""
    start, k = RECORD_21[conditioning]
    source = repo_root() / oracle21_checkpoint(conditioning, k, start)
    export_checkpoint(source if k == 0 else source.parent,
                      data_dir() / Path(record_checkpoint(conditioning)).relative_to("data"),
                      "bcz " + shlex.join(_oracle21_argv(conditioning, k, start)) if k else None, deploy=RECORD_DEPLOY)


#: "A learner that uses the aggregate better" (issue 21): the record's source trained on, on its run's
#: aggregate (the 400 demos per task and both iterations' take-overs), EXTEND_STEPS_21 more steps at the
#: iterations' fine-tuning rate and recipe: their validation loss was still falling when each 3,000 ended.
EXTEND_STEPS_21 = 12000
EXTEND_AFTER_21 = 2  # the aggregate as its run's iteration 2 leaves it (both runs have two)


def extend21_checkpoint(conditioning: str) -> str:
    """The policy ``extend-21-<conditioning>`` trains (stage ``eval-21-<conditioning>-extend`` evaluates it)."""
    return f"{RUNS}/ch5_dagger21_{conditioning}_extend/policy.safetensors"


def extend21_eval_result(conditioning: str) -> str:
    return f"data/results/ch5_dagger21_{conditioning}_extend.json"


def _aggregate21(conditioning: str, start: str) -> str:
    """The run's aggregate (its demonstrations and every iteration's take-overs), as extend-21 reads it."""
    return f"{_oracle21_run(conditioning, start)}/dataset/catalog.sqlite"


def _extend21_argv(conditioning: str) -> tuple[str, ...]:
    """``bcz train`` with the recipe ``bcz dagger`` fine-tunes an iteration with (:func:`bcz_lib.dagger.train_config`
    at 12,000 steps: rate 3e-4, cosine, warm-up 500, validation every 3,000; the failed episodes' take-overs kept),
    seed 1, from :data:`RECORD_21`'s policy, on its run's aggregate after iteration :data:`EXTEND_AFTER_21` (its
    training split: the 400 demos per task and those iterations' take-overs)."""
    start, k = RECORD_21[conditioning]
    return ("train", "--catalog", _aggregate21(conditioning, start), "--family", "21-task",
            "--conditioning", conditioning, "--balanced", "--failed-takeovers", "--init-from",
            oracle21_checkpoint(conditioning, k, start), "--steps", str(EXTEND_STEPS_21), "--lr", "0.0003",
            "--lr-schedule", "cosine", "--warmup-steps", "500", "--val-every", str(EXTEND_STEPS_21 // 4),
            "--checkpoint-every", "500", "--threads", "1", "--seed", "1",
            "--out", str(Path(extend21_checkpoint(conditioning)).parent), "--no-progress")


def record_check_result(conditioning: str) -> str:
    return f"data/results/ch4_21task_record_{conditioning}_check.json"


def _record_check_argv(conditioning: str) -> tuple[str, ...]:
    """The issue's check, as it reads: ``bcz eval --checkpoint <record> --family 21-task --seed S --json``, with
    chapter 4's 1-5 distractors; the temporal ensemble is the checkpoint's own (``deploy``)."""
    return ("eval", "--checkpoint", record_checkpoint(conditioning), "--family", "21-task", "--distractors", "1-5",
            "--seed", str(RECORD_CHECK_SEED), "--json", "--n-envs", "4", "--no-progress",
            "--out", record_check_result(conditioning))


#: Chapter 5's equal-data ablation (App. K; issue 21), run by ``bcz bench learn``'s pixel arm (App. B's
#: single-task recipe; on several tasks one policy conditioned on a one-hot) on bench-learn-check's seed: the
#: same number of episodes per task, 100 % expert vs 50 % expert + 50 % HG-DAgger, and full DAgger beside it at
#: the labels HG-DAgger asked for. The expert demos are plain (no DART noise), as the paper's teleoperated ones
#: are. As in the paper, each arm's evaluated policy is trained from scratch on its final dataset with the same
#: steps (the rounds' policies, which only collect, cost extra); "hgdagger-finetuned" evaluates HG-DAgger's last
#: round's fine-tune (fine-tuned round by round, the same total steps as the expert's) instead. DAgger's label
#: cap is HG-DAgger's per round over all tasks together: the same supervisor effort, spread as DAgger spreads it.
EQUAL_EPISODES = 40  # per arm and task: the paper's single-task check's 40 demos (App. B)
EQUAL_SEED = 2094320647  # bench-learn-check's seed (bcz_lib.reproduce.CHECK_SEED): the first 20 demos are shared
EQUAL_ROUNDS = 2  # HG-DAgger (or DAgger) rounds of EQUAL_EPISODES / 4 episodes per task, after EQUAL_EPISODES / 2 demos


class EqualScope(NamedTuple):
    """Where the ablation runs: bench learn's task flags, evaluation episodes per task, and the recipe's steps
    (on the demonstrations, then per round; the expert arm takes them all on its demonstrations); ``heldout``:
    held-out demos per task for the offline step-0 error (a diagnostic)."""

    flags: tuple[str, ...]
    episodes: int
    demo_steps: int
    round_steps: int
    heldout: int


EQUAL_SCOPES: dict[str, EqualScope] = {
    "1task": EqualScope((), 50, 4000, 1500, 20),  # bench learn's recipe as it stands (bench-learn-check)
    # 8x the data: twice the steps; 20 evaluation episodes and 5 held-out demos a task (the session's budget)
    "8task": EqualScope(("--family", "8-task"), 20, 8000, 3000, 5),
}
_HALF = EQUAL_EPISODES // 2
#: hgdagger-labels: HG-DAgger episodes until its take-overs label about as many states as the expert arm's other
#: 20 demos (a take-over episode labels about 9 states on the one task, a demonstration about 37): 4 x 20 of them
EQUAL_LABEL_ROUNDS = 4
EQUAL_LABEL_EPISODES = 20
EQUAL_ARMS: dict[str, str] = {  # arm: what it is
    "expert": f"{EQUAL_EPISODES} expert demos per task",
    "expert-half": f"{_HALF} expert demos per task and nothing else, the same steps: what the mixed arms start "
                   "from (their first demos are these)",
    "hgdagger": f"{_HALF} expert demos + {_HALF} HG-DAgger episodes per task in {EQUAL_ROUNDS} rounds (the oracle's "
                "gate takes over; only its take-overs labelled)",
    "dagger": f"{_HALF} expert demos + {_HALF} DAgger episodes per task in {EQUAL_ROUNDS} rounds, each round held to "
              "the labels HG-DAgger's got (drawn from the states DAgger labels)",
    "dagger-all": f"{_HALF} expert demos + {_HALF} DAgger episodes per task in {EQUAL_ROUNDS} rounds, every state "
                  "labelled (more labels than HG-DAgger's)",
    "hgdagger-finetuned": "as hgdagger, the last round's fine-tuned policy evaluated (not retrained on the aggregate)",
    "hgdagger-hold40": "as hgdagger, each take-over held at least 40 steps before the gate hands back (the rule: 10), "
                       "so that one labels about as many states as a demonstration does",
    "hgdagger-labels": f"{_HALF} expert demos + HG-DAgger episodes in {EQUAL_LABEL_ROUNDS} rounds of "
                       f"{EQUAL_LABEL_EPISODES}, about the labels of {_HALF} more demos (equal labels, not episodes)",
}
EQUAL_HOLD = 40  # hgdagger-hold40's least take-over, steps: a 1-task demonstration labels about 37 states
EQUAL_RUNS = (*((scope, arm) for scope in EQUAL_SCOPES for arm in ("expert", "hgdagger", "dagger")),
              ("1task", "dagger-all"), ("1task", "hgdagger-finetuned"), ("1task", "hgdagger-hold40"),
              ("1task", "expert-half"), ("1task", "hgdagger-labels"))


def equal_data_result(scope: str, arm: str) -> str:
    """Where the equal-data arm ``arm`` (:data:`EQUAL_ARMS`) of ``scope`` (:data:`EQUAL_SCOPES`) writes its result."""
    return f"data/results/ch5_equal_data_{scope}_{arm.replace('-', '_')}.json"


def _equal_data_argv(scope: str, arm: str) -> tuple[str, ...]:
    sc = EQUAL_SCOPES[scope]
    steps = sc.demo_steps + EQUAL_ROUNDS * sc.round_steps  # what the evaluated policy of every arm trains
    if arm in ("expert", "expert-half"):
        flags = ("--demos", str(EQUAL_EPISODES if arm == "expert" else _HALF), "--iterations", "0",
                 "--pixel-steps", str(steps))
    else:
        rounds, episodes = ((EQUAL_LABEL_ROUNDS, EQUAL_LABEL_EPISODES) if arm == "hgdagger-labels"
                            else (EQUAL_ROUNDS, _HALF // EQUAL_ROUNDS))
        flags = ("--demos", str(_HALF), "--iterations", str(rounds), "--dagger-episodes",
                 str(episodes), "--pixel-steps", str(sc.demo_steps), "--pixel-finetune-steps",
                 str(sc.round_steps), *{"hgdagger": ("--supervision", "hg"),
                                        "hgdagger-labels": ("--supervision", "hg"),
                                        "hgdagger-finetuned": ("--supervision", "hg"),
                                        "hgdagger-hold40": ("--supervision", "hg", "--hg-hold", str(EQUAL_HOLD)),
                                        "dagger": ("--dagger-labels-like", equal_data_result(scope, "hgdagger")),
                                        "dagger-all": ()}[arm],
                 *(("--final-steps", str(steps)) if arm != "hgdagger-finetuned" else ()))
    return ("bench", "learn", "--seed", str(EQUAL_SEED), "--arms", "random", *sc.flags, "--noise", "0", *flags,
            "--episodes", str(sc.episodes), "--heldout", str(sc.heldout), "--threads", "1",
            "--out", equal_data_result(scope, arm))


def _expert_arm_argv() -> tuple[str, ...]:
    return ("train", "--catalog", f"{DEMOS_21}/catalog.sqlite", "--tasks", *_eight_tasks(), "--conditioning",
            "language", "--balanced", "--steps", str(DAGGER_FINAL_STEPS), "--lr-schedule", "cosine",
            "--warmup-steps", "500", "--val-every", "1500", "--checkpoint-every", "500", "--threads", "1",
            "--seed", "0", "--out", f"{RUNS}/ch5_expert8", "--no-progress")


def _eight_task_eval_argv(checkpoint: str, out: str) -> tuple[str, ...]:
    return ("eval", "--checkpoint", checkpoint, "--tasks", *_eight_tasks(), "--episodes", "10", "--distractors",
            "1-5", "--seed", "0", "--conditioning", "language", "--n-envs", "4", "--no-progress", "--out", out)


def _ablation_eval_argv(arm: str) -> tuple[str, ...]:
    return _eight_task_eval_argv(_ablation_checkpoint(arm), f"data/results/ch5_ablation_{arm}_8task.json")


def _iteration_eval_argv(k: int) -> tuple[str, ...]:
    """Iteration ``k`` deploys the shipped policy (k = 1) or the one iteration ``k - 1`` trained."""
    return _eight_task_eval_argv(_iteration_checkpoint(k), f"data/results/ch5_iteration{k}_8task.json")


def _oracle21_stage(c: str, k: int, start: str) -> Stage:
    """``dagger-21-<c>-<start>-<k>``: one oracle-supervised iteration; the record's run's iteration
    :data:`EXTEND_AFTER_21` also leaves the aggregate ``extend-21-<c>`` reads."""
    return Stage(f"dagger-21-{c}-{start}-{k}", f"issue 21: HG-DAgger iteration {k} over the 21-task family, the oracle "
                                               f"supervising and labelling its take-overs ({ORACLE_EPISODES_21} "
                                               f"episodes per task, {ORACLE_TRAIN_STEPS_21} fine-tuning steps), from "
                                               f"{ORACLE_STARTS[start].describe}",
                 (_oracle21_result(c, k, start),), lambda: [_oracle21_argv(c, k, start)],
                 after=lambda: _ship_iteration(c, k, start),
                 inputs=tuple(dict.fromkeys((catalog_file(ORACLE_STARTS[start].catalog),
                                             oracle21_checkpoint(c, 0, start), oracle21_checkpoint(c, k - 1, start)))),
                 leaves=(oracle21_checkpoint(c, k, start),
                         *((_aggregate21(c, start),) if (start, k) == (RECORD_21[c][0], EXTEND_AFTER_21) else ())),
                 minutes=ORACLE_STARTS[start].minutes)


_ORACLE21 = [(c, k, start) for start in ORACLE_STARTS for c in ("onehot", "language")
             for k in range(1, ORACLE_ITERATIONS_21 + 1)]

STAGES: tuple[Stage, ...] = (
    # the iterations up to EXTEND_AFTER_21, the extend stages, then the later iterations: declared in that
    # order so that a whole run reads the aggregate before a third iteration adds to it (declaration breaks ties)
    *(_oracle21_stage(c, k, start) for c, k, start in _ORACLE21 if k <= EXTEND_AFTER_21),
    *(Stage(f"extend-21-{c}", f"issue 21: the {c} record's policy ({_record_source(c)}) trained "
                              f"{EXTEND_STEPS_21} more steps on its HG-DAgger run's aggregate after iteration "
                              f"{EXTEND_AFTER_21}, the iterations' fine-tuning recipe", (extend21_checkpoint(c),),
            lambda c=c: [_extend21_argv(c)],
            inputs=tuple(dict.fromkeys((_aggregate21(c, RECORD_21[c][0]),
                                        oracle21_checkpoint(c, RECORD_21[c][1], RECORD_21[c][0]),
                                        oracle21_checkpoint(c, EXTEND_AFTER_21, RECORD_21[c][0])))), minutes=45)
      for c in RECORD_21),
    *(_oracle21_stage(c, k, start) for c, k, start in _ORACLE21 if k > EXTEND_AFTER_21),
    *(Stage(f"record-21-{c}", f"issue 21: the 21-task {c} policy of record, {_record_source(c)} in fp16, "
                              f"deployed through a temporal ensemble of "
                              f"{RECORD_DEPLOY['ensemble']}", (record_checkpoint(c),), lambda: [],
            after=lambda c=c: _export_record(c), inputs=(oracle21_checkpoint(c, RECORD_21[c][1], RECORD_21[c][0]),),
            minutes=1)
      for c in RECORD_21),
    *(Stage(f"check-21-{c}", f"issue 21: the {c} policy of record on the 21 tasks, 10 episodes each, 1-5 "
                             f"distractors, on the seed a helper chose ({RECORD_CHECK_SEED})",
            (record_check_result(c),), lambda c=c: [_record_check_argv(c)], inputs=(record_checkpoint(c),),
            minutes=30)
      for c in RECORD_21),
    *(Stage(f"equal-data-{scope}-{arm}", f"chapter 5's equal-data ablation, {scope.replace('task', ' task')}"
                                          f"{'s' if scope != '1task' else ''}, bench learn's pixel arm: "
                                          f"{EQUAL_ARMS[arm]}", (equal_data_result(scope, arm),),
            lambda scope=scope, arm=arm: [_equal_data_argv(scope, arm)],
            inputs=(equal_data_result(scope, "hgdagger"),) if arm == "dagger" else (),
            minutes=(15 if arm in ("expert", "hgdagger-finetuned") else 45 if arm == "hgdagger-labels" else 25)
            if scope == "1task" else 60)
      for scope, arm in EQUAL_RUNS),
    Stage("dagger-8", f"chapter 5: {DAGGER_ITERATIONS} HG-DAgger iterations on the 8-task subset from "
                      f"{DAGGER_EXPERT_EPISODES} expert demos per task, then a policy from scratch on the aggregate",
          ("data/results/ch5_dagger_8task.json",), lambda: [_dagger_argv()],
          after=lambda: _ship_iterations(DAGGER_RUN, "ch5_dagger_8task.json", _dagger_argv()),
          inputs=(catalog_file(DEMOS_21), shipped_checkpoint("language")), leaves=(*map(_iteration_checkpoint, range(2, DAGGER_ITERATIONS + 1)), _ablation_checkpoint("hgdagger")), minutes=50),
    Stage("dagger-live", "chapter 5's live metric: 3 HG-DAgger iterations on the four tasks the shipped policy "
                         "sometimes does alone (knocking over, pushing, the arm circle)",
          ("data/results/ch5_dagger_live.json",), lambda: [_dagger_live_argv()],
          after=lambda: _ship_iterations(LIVE_RUN, "ch5_dagger_live.json", _dagger_live_argv()),
          inputs=(catalog_file(DEMOS_21), shipped_checkpoint("language")), leaves=tuple(map(_live_checkpoint, (2, 3))), minutes=25),
    *(Stage(f"eval-5-live-iteration-{k}", f"chapter 5: the policy deployed in live-run iteration {k}, evaluated "
                                           "autonomously on its four tasks",
            (f"data/results/ch5_live_iteration{k}.json",), lambda k=k: [_live_eval_argv(k)],
            inputs=(_live_checkpoint(k),), minutes=2)
      for k in (1, 2, 3)),
    Stage("train-5-expert", f"chapter 5: the equal-data arm, {2 * DAGGER_EXPERT_EPISODES} expert demos per task of "
                            "the 8-task subset, the same recipe from scratch",
          (f"{RUNS}/ch5_expert8/policy.safetensors",), lambda: [_expert_arm_argv()],
          inputs=(catalog_file(DEMOS_21),), minutes=16),
    *(Stage(f"eval-5-iteration-{k}", f"chapter 5: the policy deployed in HG-DAgger iteration {k}, evaluated "
                                      "autonomously on the 8-task subset (the live metric's success axis)",
            (f"data/results/ch5_iteration{k}_8task.json",), lambda k=k: [_iteration_eval_argv(k)],
            inputs=(_iteration_checkpoint(k),), minutes=3)
      for k in range(1, DAGGER_ITERATIONS + 1)),
    *(Stage(f"eval-5-{arm}", f"chapter 5: the {arm} arm on the 8-task subset, 10 episodes each",
            (f"data/results/ch5_ablation_{arm}_8task.json",), lambda arm=arm: [_ablation_eval_argv(arm)],
            inputs=(_ablation_checkpoint(arm),), minutes=3)
      for arm in ("expert", "hgdagger")),
    Stage("dagger-1", "chapter 5: the equal-data ablation on the paper's one task, 4 short HG-DAgger iterations "
                      f"from {DAGGER_EXPERT_EPISODES} expert demos, then a policy from scratch",
          ("data/results/ch5_dagger_1task.json",), lambda: [_dagger_one_argv()],
          after=lambda: _ship_iterations(ONE_RUN, "ch5_dagger_1task.json", _dagger_one_argv()),
          inputs=(catalog_file(DEMOS_21), shipped_checkpoint("language")), leaves=(_one_checkpoint("hgdagger"),), minutes=15),
    Stage("train-5-expert-1", f"chapter 5: the one-task expert arm, {2 * DAGGER_EXPERT_EPISODES} demos, the same recipe",
          (f"{RUNS}/ch5_expert1/policy.safetensors",), lambda: [_expert_one_argv()],
          inputs=(catalog_file(DEMOS_21),), minutes=8),
    *(Stage(f"eval-5-{arm}-1", f"chapter 5: the one-task {arm} arm, 20 episodes",
            (f"data/results/ch5_ablation_{arm}_1task.json",), lambda arm=arm: [_one_eval_argv(arm)],
            inputs=(_one_checkpoint(arm),), minutes=1)
      for arm in ("expert", "hgdagger")),
)


__all__ = ["DAGGER_EXPERT_EPISODES", "DAGGER_FINAL_STEPS", "DAGGER_ITERATIONS", "DAGGER_RUN", "LIVE_RUN",
           "LIVE_TASKS", "ONE_FINAL_STEPS", "ONE_RUN", "ORACLE_EPISODES_21", "ORACLE_ITERATIONS_21", "ORACLE_STARTS",
           "ORACLE_TRAIN_STEPS_21", "OracleStart", "STAGES", "extend21_checkpoint", "extend21_eval_result",
           "oracle21_checkpoint", "oracle21_eval_result"]
