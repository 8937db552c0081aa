"""Tests of `bcz train` (chapter 4; paper §5.3, App. D): run folder, checkpoints, exact resume, errors.

A tiny stand-in-expert catalog (2 tasks x 3 episodes, 32 px) and a width-8
policy at 32 px keep a step at a few milliseconds; one torch thread, so a busy
shared machine does not slow the tests by oversubscription.
"""

from __future__ import annotations

import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from bcz_lib.collect import collect  # noqa: E402
from bcz_lib.commands import main  # noqa: E402
from bcz_lib.dataset import DatasetError  # noqa: E402
from bcz_lib.policy import load_policy  # noqa: E402
from bcz_lib.runs import PROVENANCE  # noqa: E402
from bcz_lib.train import TrainConfig, TrainError, learning_rate, read_metrics, resume, train  # noqa: E402

T1, T2 = "pick up the ceramic cup", "knock the bottle over"


@pytest.fixture(scope="module")
def catalog(tmp_path_factory):
    out = tmp_path_factory.mktemp("train") / "demos"
    collect([T1, T2], 3, out, seed=1, expert="stand-in", max_steps=12, image_size=32, progress=False)
    return str(out)


def tiny(catalog: str, out, **kw) -> TrainConfig:
    base = dict(catalog=catalog, success=None, conditioning="onehot", width=8, image_size=32, batch_size=4,
                steps=20, lr=1e-3, seed=0, val_fraction=0.34, val_every=5, val_samples=16, checkpoint_every=5,
                out=str(out), threads=1, prefetch=2, progress=False)
    return TrainConfig(**{**base, **kw})


def train_losses(run_dir) -> list[float]:
    rows = read_metrics(run_dir, "train")
    assert [r["step"] for r in rows] == list(range(1, len(rows) + 1))
    return [r["loss"] for r in rows]


@pytest.fixture(scope="module")
def full_run(catalog, tmp_path_factory):
    return train(tiny(catalog, tmp_path_factory.mktemp("runs") / "full"))


def test_run_folder(full_run):
    d = full_run.run_dir
    assert full_run.step == 20 and len(full_run.losses) == 20 and not full_run.interrupted
    cfg = json.loads((d / "config.json").read_text())
    assert cfg["train"]["steps"] == 20 and cfg["policy"]["width"] == 8 and cfg["policy"]["embedding_dim"] == 100
    info = json.loads((d / "run.json").read_text())
    assert info["status"] == "finished" and info["wall_s"] > 0 and info["step"] == 20
    assert info["commit"] == "unknown" or len(info["commit"]) == 40
    assert set(PROVENANCE) <= set(info) and info["command"] is None  # the Python API, not a `bcz` command
    assert info["dataset"]["val_episodes"] == 2 and info["dataset"]["train_episodes"] == 4
    val = read_metrics(d, "val")
    assert [r["step"] for r in val] == [5, 10, 15, 20] and all(np.isfinite(r["val_loss"]) for r in val)
    assert full_run.val_loss == val[-1]["val_loss"]
    assert np.all(np.isfinite(full_run.losses))
    policy, config, extra = load_policy(d / "policy.safetensors")
    assert config.width == 8 and extra["step"] == 20 and extra["conditioning"] == "onehot"
    assert config.render_size == 32 == config.render_side  # the catalog's render size, for evaluation to match
    assert len(list((d / "checkpoints").glob("step_*.trainer.safetensors"))) == 2  # keep_checkpoints


def test_resume_reproduces_the_uninterrupted_losses(catalog, full_run, tmp_path):
    half = train(tiny(catalog, tmp_path / "half", steps=10))
    assert half.step == 10
    resumed = resume(tmp_path / "half", steps=20)
    assert resumed.step == 20 and len(resumed.losses) == 10
    np.testing.assert_allclose(train_losses(tmp_path / "half"), full_run.losses, rtol=0, atol=1e-6)
    val_a = [r["val_loss"] for r in read_metrics(tmp_path / "half", "val")]
    val_b = [r["val_loss"] for r in read_metrics(full_run.run_dir, "val")]
    np.testing.assert_allclose(val_a, val_b, rtol=0, atol=1e-6)
    assert json.loads((tmp_path / "half" / "run.json").read_text())["sessions"] == 2


def test_interrupt_saves_a_checkpoint_and_resume_continues(catalog, full_run, tmp_path):
    def stop(step, row):
        if step == 7:  # between periodic checkpoints (every 5)
            raise KeyboardInterrupt

    cut = train(tiny(catalog, tmp_path / "cut"), on_step=stop)
    assert cut.interrupted and cut.step == 7
    assert json.loads((tmp_path / "cut" / "run.json").read_text())["status"] == "interrupted"
    assert json.loads((tmp_path / "cut" / "checkpoint.json").read_text())["step"] == 7
    assert main(["train", "--resume", str(tmp_path / "cut"), "--no-progress"]) == 0
    np.testing.assert_allclose(train_losses(tmp_path / "cut"), full_run.losses, rtol=0, atol=1e-6)


def test_cosine_schedule_warms_up_peaks_and_decays_to_the_floor():
    cfg = TrainConfig(steps=100, lr=1e-3, lr_schedule="cosine", warmup_steps=10, min_lr_fraction=0.1)
    rates = [learning_rate(cfg, k) for k in range(100)]
    np.testing.assert_allclose(rates[:10], [1e-3 * (k + 1) / 10 for k in range(10)])
    assert rates[10] == pytest.approx(1e-3) and max(rates) == pytest.approx(1e-3)
    assert all(a >= b for a, b in zip(rates[10:], rates[11:]))  # monotone decay after the warm-up
    assert rates[-1] == pytest.approx(1e-4, rel=0.01) and rates[55] == pytest.approx(0.55e-3, rel=0.01)
    assert learning_rate(TrainConfig(lr=3e-4), 57) == 3e-4  # constant
    with pytest.raises(TrainError, match="lr_schedule"):
        TrainConfig(lr_schedule="linear")


def test_cosine_run_resumes_exactly(catalog, tmp_path):
    kw = dict(lr_schedule="cosine", warmup_steps=3, steps=12, checkpoint_every=4)
    whole = train(tiny(catalog, tmp_path / "whole", **kw))

    def stop(step, row):
        if step == 6:
            raise KeyboardInterrupt

    cut = train(tiny(catalog, tmp_path / "cut", **kw), on_step=stop)
    assert cut.interrupted and resume(tmp_path / "cut").step == 12
    np.testing.assert_allclose(train_losses(tmp_path / "cut"), whole.losses, rtol=0, atol=1e-6)
    assert whole.losses != train(tiny(catalog, tmp_path / "const", steps=12, checkpoint_every=4)).losses


def test_cli_config_file_flags_and_errors(catalog, tmp_path, capsys):
    cfg = tiny(catalog, tmp_path / "cli").to_dict()
    (tmp_path / "c.json").write_text(json.dumps({**cfg, "steps": 50}))
    assert main(["train", "--config", str(tmp_path / "c.json"), "--steps", "3", "--json"]) == 0  # flags win
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["step"] == 3
    assert main(["train", "--config", str(tmp_path / "c.json"), "--steps", "3"]) == 2  # the run folder exists
    assert "--resume" in capsys.readouterr().err
    assert main(["train", "--catalog", str(tmp_path / "none"), "--out", str(tmp_path / "x"), "--no-progress"]) == 2
    assert "bcz collect" in capsys.readouterr().err
    with pytest.raises(DatasetError, match="bcz collect"):  # the default query keeps successes: there are none
        train(tiny(catalog, tmp_path / "empty", success=True))
    with pytest.raises(TrainError, match="cannot change"):
        resume(tmp_path / "cli", lr=0.1)
    with pytest.raises(TrainError, match="unknown"):
        TrainConfig.from_dict({"stepz": 3})


def test_language_conditioning_with_an_encoder(catalog, tmp_path):
    class Stub:
        def embed(self, sentences):
            return np.stack([np.full(12, i, np.float32) for i, _ in enumerate(sentences)])

    res = train(tiny(catalog, tmp_path / "lang", conditioning="language", steps=2, val_every=0,
                     checkpoint_every=0), encoder=Stub())
    _, config, _ = load_policy(res.policy_path)
    assert config.embedding_dim == 12 and res.step == 2 and res.val_loss is None


def test_init_from_starts_from_the_checkpoint_weights(catalog, full_run, tmp_path):
    import torch

    run = train(tiny(catalog, tmp_path / "ft", steps=1, init_from=str(full_run.run_dir / "policy.safetensors"),
                     lr=1e-12))
    before = load_policy(full_run.run_dir / "policy.safetensors").policy.state_dict()
    after = load_policy(run.run_dir / "policy.safetensors").policy.state_dict()
    conv = next(k for k in before if k.endswith("conv1.weight"))
    torch.testing.assert_close(after[conv], before[conv], rtol=0, atol=1e-6)  # a 1e-12 step barely moves them
    assert load_policy(run.run_dir / "policy.safetensors").extra["init_from"].endswith("policy.safetensors")
    with pytest.raises(TrainError, match="does not exist"):
        train(tiny(catalog, tmp_path / "ft2", init_from=str(tmp_path / "nope.safetensors")))
    with pytest.raises(TrainError, match="task vectors"):
        TrainConfig(conditioning="video")
