"""The FiLM ResNet-18 policy and the BC loss (chapter 4; paper §5.3, App. D)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from bcz_lib.policy import (ACTION_PARTS, LOSS_WEIGHTS, CheckpointError, CheckpointNotFoundError, Policy,
                            PolicyConfig, bc_loss, count_parameters, film, load_policy, save_policy, to_actions)

SMALL = PolicyConfig(width=8, image_size=64, embedding_dim=16)


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """Tiny models train faster on one thread, and much faster when other processes share the 2 cores."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _batch(config: PolicyConfig, b: int = 4, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    images = torch.randint(0, 256, (b, config.image_size, config.image_size, 3), generator=g, dtype=torch.uint8)
    z = torch.randn(b, config.embedding_dim, generator=g)
    L = config.trajectory_length
    targets = torch.cat([torch.randn(b, L, 3, generator=g) * 0.03, torch.randn(b, L, 3, generator=g) * 0.1,
                         torch.randint(0, 2, (b, L, 1), generator=g).float()], dim=-1)
    return images, z, targets


def _model(config: PolicyConfig = SMALL, seed: int = 0) -> Policy:
    torch.manual_seed(seed)
    return Policy(config)


# --------------------------------------------------------------------------- architecture
def test_film_outputs_3840_at_full_width():
    config = PolicyConfig(width=64)
    model = Policy(config)
    assert config.film_outputs == 3840
    assert [g.out_features for g in model.film_generators] == [2 * 2 * 64, 2 * 2 * 128, 2 * 2 * 256, 2 * 2 * 512]
    assert sum(g.out_features for g in model.film_generators) == 3840
    assert all(g.in_features == 384 for g in model.film_generators)
    assert PolicyConfig(width=32).film_outputs == 1920


def test_film_is_one_plus_gamma():
    h = torch.randn(2, 3, 4, 4)
    gamma, beta = torch.randn(2, 3), torch.randn(2, 3)
    out = film(h, torch.cat([gamma, beta], 1))
    assert torch.allclose(out, (1 + gamma[:, :, None, None]) * h + beta[:, :, None, None])
    assert film(h, None) is h


@pytest.mark.parametrize("train", [False, True])
def test_zero_film_generator_is_exactly_the_unconditioned_network(train):
    conditioned = _model()
    with torch.no_grad():
        for gen in conditioned.film_generators:
            gen.weight.zero_()
            gen.bias.zero_()
    plain = Policy(PolicyConfig(**{**SMALL.to_dict(), "film": False}))
    missing, unexpected = plain.load_state_dict(conditioned.state_dict(), strict=False)
    assert missing == [] and all(k.startswith("film_generators.") for k in unexpected) and unexpected
    conditioned.train(train)
    plain.train(train)
    images, z, _ = _batch(SMALL)
    a, b = conditioned(images, z), plain(images)
    for part in ACTION_PARTS:
        assert torch.equal(a[part], b[part]), part
    # and the embedding matters once FiLM is not zero
    torch.nn.init.normal_(conditioned.film_generators[0].weight)
    assert not torch.equal(conditioned(images, z)["xyz"], b["xyz"])


def test_head_output_shapes_and_actions():
    model = _model().eval()
    images, z, _ = _batch(SMALL, b=3)
    out = model(images, z)
    assert set(out) == {"xyz", "axis_angle", "gripper"}
    assert out["xyz"].shape == (3, 10, 3) and out["axis_angle"].shape == (3, 10, 3) and out["gripper"].shape == (3, 10, 1)
    actions = to_actions(out)
    assert actions.shape == (3, 10, 7)
    assert torch.all((actions[..., 6] >= 0) & (actions[..., 6] <= 1))
    assert torch.allclose(actions[..., :3], out["xyz"] * 0.05)  # back from the policy's units to metres
    assert torch.allclose(actions[..., 3:6], out["axis_angle"] * 0.25)
    # float channels-first input in [0, 1] is the same as the uint8 image
    as_float = images.permute(0, 3, 1, 2).float() / 255
    assert torch.allclose(model(as_float, z)["xyz"], out["xyz"], atol=1e-6)
    for width, size in [(16, 96), (8, 32)]:
        cfg = PolicyConfig(width=width, image_size=size, embedding_dim=100, trajectory_length=5)
        o = Policy(cfg).eval()(torch.zeros(2, size, size, 3, dtype=torch.uint8), torch.zeros(2, 100))
        assert o["gripper"].shape == (2, 5, 1)
    with pytest.raises(ValueError, match="embedding"):
        model(images, torch.zeros(3, 7))


def test_act_returns_first_action_and_keeps_mode():
    model = _model().train()
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (96, 96, 3), dtype=np.uint8)  # the camera may render larger than the model
    z = rng.standard_normal(SMALL.embedding_dim).astype(np.float32)
    a = model.act(image, z)
    assert a.shape == (7,) and a.dtype == np.float32 and 0 <= a[6] <= 1
    assert model.training  # act() evaluates in eval mode and restores the mode
    traj = model.predict(image[None].repeat(2, 0), z[None].repeat(2, 0))
    assert traj.shape == (2, 10, 7)
    np.testing.assert_allclose(traj[0, 0], a, atol=1e-6)
    np.testing.assert_array_equal(model.act(image, z), a)


# --------------------------------------------------------------------------- loss
def _perfect_outputs(targets: torch.Tensor) -> dict[str, torch.Tensor]:
    return {"xyz": targets[..., 0:3].clone(), "axis_angle": targets[..., 3:6].clone(),
            "gripper": (targets[..., 6:7] * 2 - 1) * 40.0}  # logits of +-40: log loss ~ 0


@pytest.mark.parametrize("part,error,expected", [
    ("xyz", 0.1, 0.5 * 0.1**2),         # Huber, quadratic zone
    ("axis_angle", 3.0, 3.0 - 0.5),     # Huber, linear zone (delta 1)
    ("gripper", None, np.log(2.0)),     # logit 0 against a 0/1 target
])
def test_loss_weights(part, error, expected):
    _, _, targets = _batch(SMALL, b=5)
    out = _perfect_outputs(targets)
    assert bc_loss(out, targets)["loss"].item() < 1e-9
    if part == "gripper":
        out["gripper"] = torch.zeros_like(out["gripper"])
    else:
        out[part] = out[part] + error
    loss = bc_loss(out, targets)
    assert loss[part].item() == pytest.approx(expected, rel=1e-5)
    assert loss["loss"].item() == pytest.approx(LOSS_WEIGHTS[part] * expected, rel=1e-5)
    assert LOSS_WEIGHTS == {"xyz": 100.0, "axis_angle": 10.0, "gripper": 0.5}


def test_gripper_log_loss_takes_soft_targets():
    targets = torch.zeros(1, 1, 7)
    targets[..., 6] = 0.3
    out = {"xyz": torch.zeros(1, 1, 3), "axis_angle": torch.zeros(1, 1, 3), "gripper": torch.full((1, 1, 1), 0.5)}
    p = torch.sigmoid(torch.tensor(0.5))
    assert bc_loss(out, targets)["gripper"].item() == pytest.approx(float(-(0.3 * p.log() + 0.7 * (1 - p).log())), rel=1e-5)


def test_masked_steps_do_not_contribute():
    _, _, targets = _batch(SMALL, b=4)
    model = _model().eval()
    images, z, _ = _batch(SMALL, b=4)
    out = model(images, z)
    mask = torch.ones(4, 10, dtype=torch.bool)
    mask[:, 6:] = False
    mask[2, 1:] = False
    wild = targets.clone()
    wild[~mask] = float("nan")  # whatever sits under the mask
    masked = bc_loss(out, wild, mask)
    # the same loss from the valid (sample, step) pairs alone
    sub_out = {k: v[mask][None] for k, v in out.items()}
    reference = bc_loss(sub_out, targets[mask][None])
    for k in reference:
        assert torch.isfinite(masked[k])
        assert masked[k].item() == pytest.approx(reference[k].item(), rel=1e-5)
    # and gradients do not reach masked predictions
    leaf = {k: v.detach().requires_grad_(True) for k, v in out.items()}
    bc_loss(leaf, wild, mask)["loss"].backward()
    assert torch.all(leaf["xyz"].grad[~mask] == 0) and torch.all(torch.isfinite(leaf["xyz"].grad))
    # a shorter label trajectory scores only the first steps
    assert bc_loss(out, targets[:, :1], mask[:, :1])["loss"].item() == pytest.approx(
        bc_loss({k: v[:, :1] for k, v in out.items()}, targets[:, :1])["loss"].item())


# --------------------------------------------------------------------------- training
def test_one_optimizer_step_lowers_the_loss():
    model = _model().train()
    images, z, targets = _batch(SMALL, b=8)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    before = bc_loss(model(images, z), targets)["loss"]
    opt.zero_grad()
    before.backward()
    opt.step()
    after = bc_loss(model(images, z), targets)["loss"]
    assert after.item() < before.item()


def test_overfits_a_handful_of_samples():
    config = PolicyConfig(width=16, image_size=64, embedding_dim=16)
    model = _model(config).train()
    images, z, targets = _batch(config, b=8, seed=1)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    losses = []
    for _ in range(150):
        loss = bc_loss(model(images, z), targets)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.01 * losses[0], (losses[0], losses[-1])
    assert losses[-1] < 0.01
    assert bc_loss(model.eval()(images, z), targets)["loss"].item() < 0.02  # batch-norm statistics caught up too


def test_seeded_runs_are_identical():
    def run() -> list[float]:
        model = _model(seed=3).train()
        images, z, targets = _batch(SMALL, b=4, seed=3)
        opt = torch.optim.Adam(model.parameters(), lr=1e-3)
        out = []
        for _ in range(3):
            loss = bc_loss(model(images, z), targets)["loss"]
            opt.zero_grad()
            loss.backward()
            opt.step()
            out.append(loss.item())
        return out

    assert run() == run()
    a, b = _model(seed=0), _model(seed=1)
    assert not torch.equal(a.stem.weight, b.stem.weight)


# --------------------------------------------------------------------------- checkpoints
def test_checkpoint_round_trip(tmp_path):
    model = _model().train()
    images, z, targets = _batch(SMALL, b=4)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    bc_loss(model(images, z), targets)["loss"].backward()
    opt.step()  # moves weights and batch-norm statistics away from their init
    model.eval()
    path = save_policy(tmp_path / "run" / "policy.safetensors", model, extra={"step": 1, "seed": 0})
    loaded = load_policy(path)
    assert loaded.config == SMALL and loaded.extra == {"step": 1, "seed": 0}
    assert not loaded.policy.training
    assert torch.equal(loaded.policy(images, z)["xyz"], model(images, z)["xyz"])
    policy, config, extra = loaded  # unpacks
    half = load_policy(save_policy(tmp_path / "half.safetensors", model, half=True)).policy
    assert half.stem.weight.dtype == torch.float32
    assert torch.allclose(half(images, z)["xyz"], model(images, z)["xyz"], atol=1e-2)
    assert not list(tmp_path.glob("**/*.tmp*"))


def test_missing_and_corrupt_checkpoints_say_what_to_do(tmp_path):
    missing = tmp_path / "nope.safetensors"
    with pytest.raises(CheckpointNotFoundError, match=r"nope\.safetensors.*bcz train"):
        load_policy(missing)
    with pytest.raises(FileNotFoundError):
        load_policy(missing)
    garbage = tmp_path / "garbage.safetensors"
    garbage.write_bytes(b"\x00\x01not a checkpoint" * 10)
    with pytest.raises(CheckpointError, match=r"garbage\.safetensors.*bcz train"):
        load_policy(garbage)
    good = save_policy(tmp_path / "good.safetensors", _model())
    truncated = tmp_path / "truncated.safetensors"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(CheckpointError, match=r"truncated\.safetensors.*bcz train"):
        load_policy(truncated)


def test_parameter_counts():
    # ResNet-18 torso (11.2M at full width) + 3 heads + FiLM generators
    full = count_parameters(Policy(PolicyConfig(width=64)))
    half = count_parameters(Policy(PolicyConfig(width=32)))
    assert 12e6 < full < 14e6 and 3e6 < half < 5e6


# --------------------------------------------------------------------------- the keypoint head
def test_spatial_softmax_finds_the_hot_pixel():
    from bcz_lib.policy import SpatialSoftmax

    layer = SpatialSoftmax(channels=1, keypoints=1)
    with torch.no_grad():
        layer.score.weight.fill_(1.0)
        layer.score.bias.zero_()
        layer.log_temperature.fill_(-3.0)  # sharp: the expectation sits on the maximum
    x = torch.zeros(2, 1, 8, 8)
    x[0, 0, 0, 7] = 10.0  # top right
    x[1, 0, 7, 0] = 10.0  # bottom left
    xy = layer(x)
    assert xy.shape == (2, 2)
    assert torch.allclose(xy, torch.tensor([[1.0, -1.0], [-1.0, 1.0]]), atol=1e-3)


def test_keypoints_widen_the_heads_and_still_train():
    config = PolicyConfig(width=8, image_size=64, embedding_dim=16, keypoints=4, keypoint_stage=2)
    model = _model(config).train()
    images, z, targets = _batch(config, b=4)
    assert model.features(images, z).shape == (4, 8 * 8 + 2 * 4)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    before = float(bc_loss(model(images, z), targets)["loss"])
    for _ in range(5):
        loss = bc_loss(model(images, z), targets)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss) < before
    assert model.keypoints.score.weight.grad.abs().sum() > 0


@pytest.mark.parametrize("bad", [dict(keypoints=-1), dict(keypoint_stage=0), dict(keypoint_stage=5)])
def test_keypoint_settings_are_checked(bad):
    with pytest.raises(ValueError, match="keypoint"):
        PolicyConfig(**bad)


def test_train_flops_grow_with_the_square_of_width_and_of_image_side() -> None:
    from bcz_lib.throughput import train_flops_per_sample

    base = train_flops_per_sample(PolicyConfig(width=16, embedding_dim=1))
    # the stem alone: 16 maps of 32 x 32 outputs, 3 x 7 x 7 multiply-adds each, x2 FLOPs, x3 forward+backward
    assert base > 16 * 32 * 32 * 3 * 49 * 2 * 3
    assert 3.5 < train_flops_per_sample(PolicyConfig(width=32, embedding_dim=1)) / base < 4.05  # convs dominate
    assert 3.5 < train_flops_per_sample(PolicyConfig(width=16, image_size=128, embedding_dim=1)) / base < 4.05


def test_bench_train_reports_its_share_of_the_matmul_ceiling(capsys) -> None:
    import json

    from bcz_lib.commands import main

    assert main(["bench", "train", "--json", "--width", "8", "--steps", "1", "--threads", "1"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["matmul_gflops"] > 1 and out["gflop_per_sample"] > 0
    assert abs(out["ratio_to_ceiling"] - out["samples_per_s"] * out["gflop_per_sample"] / out["matmul_gflops"]) < 0.01
    assert 0 < out["ratio_to_ceiling"] < 1.5
    assert out["samples_per_s_nchw"] > 0
    assert abs(out["channels_last_speedup"] - out["samples_per_s"] / out["samples_per_s_nchw"]) < 0.01
    with pytest.raises(SystemExit, match="width-4 network cannot be timed channels-last .* pass --width 8"):
        main(["bench", "train", "--width", "4", "--steps", "1", "--threads", "1"])


def test_channels_last_is_the_layout_and_changes_no_number(tmp_path) -> None:
    from bcz_lib.policy import MIN_CHANNELS_LAST_WIDTH

    assert SMALL.width >= MIN_CHANNELS_LAST_WIDTH
    toy = Policy(dataclasses.replace(SMALL, width=MIN_CHANNELS_LAST_WIDTH // 2))  # a toy too narrow for oneDNN's NHWC kernels
    assert toy.memory_format == torch.contiguous_format and toy.stem.weight.is_contiguous()
    model = _model().train()  # SMALL is wide enough
    images, z, targets = _batch(SMALL, b=4)
    assert model.stem.weight.is_contiguous(memory_format=torch.channels_last)
    assert model.preprocess(images).is_contiguous(memory_format=torch.channels_last)
    nchw = _model().set_memory_format(torch.contiguous_format).train()
    assert nchw.stem.weight.is_contiguous() and not nchw.preprocess(images).is_contiguous(
        memory_format=torch.channels_last)
    for m in (model, nchw):
        bc_loss(m(images, z), targets)["loss"].backward()
    assert torch.allclose(model(images, z)["xyz"], nchw(images, z)["xyz"], atol=1e-5)
    for (name, a), b in zip(model.named_parameters(), nchw.parameters()):  # the same gradients
        assert torch.allclose(a.grad, b.grad, rtol=1e-3, atol=1e-6), name
    loaded = load_policy(save_policy(tmp_path / "p.safetensors", nchw.eval())).policy  # loads channels-last
    assert loaded.stem.weight.is_contiguous(memory_format=torch.channels_last)
    assert torch.allclose(loaded(images, z)["xyz"], nchw(images, z)["xyz"], atol=1e-4)


def test_bench_scale_projects_the_papers_scale_from_the_costs_it_measured(tmp_path, capsys) -> None:
    import json

    from bcz_lib.commands import main

    out_file = tmp_path / "scale.json"
    assert main(["bench", "scale", "--json", "--episodes", "1", "--width", "8", "--steps", "1",
                 "--out", str(out_file)]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    per_episode, rate = out["episode_s_one_core"], out["train_samples_per_s"]
    assert per_episode > 0 and rate > 0 and out["paper_episodes"] == 25_877 and out["paper_batch"] == 4096
    assert out["paper_episodes_core_hours"] == pytest.approx(25_877 * per_episode / 3600, rel=0.01)
    assert out["hours_per_1000_steps_of_paper_batch"] == pytest.approx(1000 * 4096 / rate / 3600, rel=0.01)
    assert json.loads(out_file.read_text())["command"].startswith("bcz bench scale")
