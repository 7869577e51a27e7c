import numpy as np
import pytest
import torch

from minivista.dualae import Discriminator, DualAE, DualAEConfig, dualae_losses, latent_length, phase_weights
from minivista.io import atomic_save_npz
from minivista.training import TrainConfig, Trainer, load_checkpoint
from minivista.video_features import load_features

CONFIG = DualAEConfig(width=32, latent_dim=16, video_dim=24, num_styles=5, style_token_dim=48)


def batch(frames=40, b=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(b, frames, 67, generator=g), torch.randn(b, frames, 67, generator=g),
            torch.randn(b, 2, frames // 4, 24, generator=g), torch.tensor([0, 3, 1])[:b])


def test_time_alignment_motion_and_video_latents_match():
    model = DualAE(CONFIG)
    motion, _, video, _ = batch(frames=48)
    assert model.encode_motion(motion).shape == model.encode_video(video).shape == (3, 16, 12)
    assert model.decode(model.encode_motion(motion)).shape == motion.shape
    assert latent_length(48) == 12
    with pytest.raises(ValueError, match="multiple of 4"):
        model.encode_motion(torch.zeros(1, 42, 67))


def test_alignment_loss_leaves_no_gradient_on_the_motion_encoder():
    model, critic = DualAE(CONFIG), Discriminator(CONFIG)
    losses = dualae_losses(model, critic, *batch(), progress=0.0, decode_video=True)
    losses["alignment"].backward()
    assert all(p.grad is None or p.grad.abs().max() == 0 for p in model.motion_encoder.parameters())
    assert any(p.grad is not None and p.grad.abs().max() > 0 for p in model.video_encoder.parameters())


def test_curriculum_phases_switch_on_at_their_boundaries():
    assert phase_weights(CONFIG, 0.2)["adversarial"] == 0 and phase_weights(CONFIG, 0.26)["adversarial"] > 0
    assert phase_weights(CONFIG, 0.5)["cycle"] == 0 and phase_weights(CONFIG, 0.6)["cycle"] > 0
    off = DualAEConfig(use_cycle=False, use_alignment=False)
    assert phase_weights(off, 0.9)["cycle"] == 0 and phase_weights(off, 0.9)["alignment"] == 0
    model, critic = DualAE(CONFIG), Discriminator(CONFIG)
    early = dualae_losses(model, critic, *batch(), progress=0.1, decode_video=False)
    late = dualae_losses(model, critic, *batch(), progress=0.9, decode_video=False)
    assert early["cycle"] == 0 and early["adversarial"] == 0 and late["cycle"] > 0 and late["adversarial"] > 0


@pytest.mark.parametrize("pooling, pooled", [("meanstd", 32), ("mean", 16)])
def test_style_token_shape_and_pooling(pooling, pooled):
    model = DualAE(DualAEConfig(**{**CONFIG.__dict__, "pooling": pooling}))
    latent = torch.randn(4, 16, 10)
    assert model.pool(latent).shape == (4, pooled) and model.style_token(latent).shape == (4, 48)
    steady = torch.ones(1, 16, 10)
    moving = steady + torch.tensor([1.0, -1.0] * 5)  # same mean over time, different spread
    changes = not torch.allclose(model.style_token(steady), model.style_token(moving), atol=1e-4)
    assert changes == (pooling == "meanstd")  # only mean+std pooling sees how the latent varies in time


def _tiny_trainer(tmp_path, steps, seed=0):
    torch.manual_seed(seed)
    model = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.Linear(8, 1))
    model[0].requires_grad_(False)  # a frozen part
    config = TrainConfig(steps=steps, lr=1e-2, ema_decay=0.9, checkpoint_every=2, seed=seed)
    return model, Trainer(model, config, tmp_path / "ckpt.pt", run_config={"name": "tiny"})


def _step(model):
    def step(index, progress):
        g = torch.Generator().manual_seed(index)
        x = torch.randn(16, 4, generator=g)
        return {"total": (model(x) - x.sum(1, keepdim=True)).pow(2).mean()}
    return step


def test_frozen_parameters_stay_and_resume_continues_exactly(tmp_path):
    straight_model, straight = _tiny_trainer(tmp_path / "a", 6)
    frozen_before = straight_model[0].weight.clone()
    straight.fit(_step(straight_model))
    assert torch.equal(straight_model[0].weight, frozen_before)

    half_model, half = _tiny_trainer(tmp_path / "b", 6)
    step = _step(half_model)

    def interrupted(index, progress):
        if index == 4:
            raise KeyboardInterrupt  # the run dies after its step-4 checkpoint
        return step(index, progress)
    with pytest.raises(KeyboardInterrupt):
        half.fit(interrupted)
    resumed_model, resumed = _tiny_trainer(tmp_path / "b", 6)
    assert resumed.step == 4 and len(resumed.history) == 4
    resumed.fit(_step(resumed_model))
    for a, b in zip(straight_model.parameters(), resumed_model.parameters()):
        assert torch.allclose(a, b, atol=1e-6)
    assert load_checkpoint(tmp_path / "b" / "ckpt.pt")["run_config"]["name"] == "tiny"


def test_resume_refuses_another_runs_checkpoint(tmp_path):
    model, trainer = _tiny_trainer(tmp_path, 2)
    trainer.fit(_step(model))
    with pytest.raises(ValueError, match="another run"):
        Trainer(model, trainer.config, tmp_path / "ckpt.pt", run_config={"name": "other"})


def test_non_finite_losses_are_skipped_and_counted(tmp_path):
    model, trainer = _tiny_trainer(tmp_path, 3)
    before = [p.clone() for p in model.parameters()]
    trainer.fit(lambda i, p: {"total": model(torch.ones(1, 4)).sum() * float("nan")})
    assert trainer.skipped == 3 and all(torch.equal(a, b) for a, b in zip(before, model.parameters()))


def test_bf16_autocast_trains_in_bf16_and_keeps_weights_losses_and_eval_in_fp32(tmp_path):
    from minivista.training import native_bf16, resolve_precision
    model, critic = DualAE(CONFIG), Discriminator(CONFIG)
    seen = []
    model.decoder.register_forward_hook(lambda module, inputs, output: seen.append(output.dtype))
    trainer = Trainer(model, TrainConfig(steps=2, precision="bf16", ema_decay=0.5), tmp_path / "ckpt.pt")
    before = [p.clone() for p in model.parameters()]

    def step(index, progress):
        losses = dualae_losses(model, critic, *batch(), progress=0.9, decode_video=bool(index % 2))
        assert all(losses[name].dtype == torch.float32 for name in ("total", "pose", "alignment", "style"))
        return losses
    trainer.fit(step)
    assert seen == [torch.bfloat16, torch.bfloat16]       # the convolutions ran in bf16 ...
    assert all(p.dtype == torch.float32 for p in model.parameters())  # ... the weights stay fp32 ...
    assert any(not torch.equal(a, b) for a, b in zip(before, model.parameters()))  # ... and trained
    assert load_checkpoint(tmp_path / "ckpt.pt")["run_config"]["precision"] == "bf16"
    assert model.decode(model.encode_motion(torch.zeros(1, 8, 67))).dtype == torch.float32  # outside fit: fp32
    assert resolve_precision("fp32", torch.device("cpu")) == "fp32"
    assert resolve_precision("auto", torch.device("cpu")) == ("bf16" if native_bf16(torch.device("cpu")) else "fp32")
    with pytest.raises(ValueError, match="precision must be one of"):
        resolve_precision("fp16", torch.device("cpu"))


def test_missing_or_corrupt_checkpoint_and_foreign_feature_cache(tmp_path):
    with pytest.raises(FileNotFoundError, match="train first"):
        load_checkpoint(tmp_path / "none.pt")
    (tmp_path / "half.pt").write_bytes(b"\x80\x02half")
    with pytest.raises(ValueError, match="corrupt"):
        load_checkpoint(tmp_path / "half.pt")
    atomic_save_npz(tmp_path / "f.npz", __key__=np.array("aaaa"), clip=np.zeros((2, 3, 4)))
    assert load_features(tmp_path / "f.npz", "aaaa")["clip"].shape == (2, 3, 4)
    with pytest.raises(ValueError, match="another|holds features of backbone"):
        load_features(tmp_path / "f.npz", "bbbb")
    with pytest.raises(FileNotFoundError, match="minivista features"):
        load_features(tmp_path / "none.npz", "aaaa")


def test_root_dims_weigh_more_in_reconstruction():
    from minivista.dualae import reconstruction_loss
    target = torch.zeros(2, 8, 67)
    root_error, joint_error = target.clone(), target.clone()
    root_error[..., 1] = 0.5      # the root's sideways velocity is off
    joint_error[..., 10] = 0.5    # one local joint coordinate is off by as much
    assert reconstruction_loss(root_error, target, 0.5, root_weight=10.0) > 5 * reconstruction_loss(joint_error, target, 0.5, root_weight=10.0)
    assert torch.isclose(reconstruction_loss(root_error, target, 0.5, 1.0), reconstruction_loss(joint_error, target, 0.5, 1.0))


def test_pose_loss_ignores_the_path_and_path_loss_ignores_the_pose():
    from minivista.dualae import joint_losses
    from minivista.motion import features_to_joints
    target = torch.randn(2, 12, 67, dtype=torch.float64) * 0.05
    drifted, bent = target.clone(), target.clone()
    drifted[..., 1:3] += 0.02     # the root walks elsewhere, the pose (facing unchanged) stays
    bent[..., 10] += 0.05         # one local joint coordinate moves, the root stays
    pose, path = joint_losses(features_to_joints(drifted), features_to_joints(target))
    assert pose < 1e-12 and path > 0.01
    pose, path = joint_losses(features_to_joints(bent), features_to_joints(target))
    assert path < 1e-12 and pose > 0.05 / 22 / 3 / 2


def test_load_dualae_restores_the_trained_weights_and_normaliser(tmp_path):
    from minivista.stage1 import load_dualae
    mean, std = torch.linspace(-1, 1, 67), torch.linspace(0.5, 2, 67)
    video_mean, video_std = torch.full((2, 24), 0.8), torch.linspace(0.02, 0.08, 48).reshape(2, 24)
    model = DualAE(CONFIG, mean, std, video_mean, video_std)
    trainer = Trainer(model, TrainConfig(steps=1, ema_decay=None), tmp_path / "ckpt.pt",
                      run_config={"dualae": CONFIG.__dict__})
    trainer.fit(lambda i, p: {"total": model.decode(model.encode_motion(torch.randn(2, 8, 67))).pow(2).mean()})
    loaded = load_dualae(tmp_path / "ckpt.pt")
    motion = torch.randn(1, 16, 67)
    assert torch.allclose(loaded.decode(loaded.encode_motion(motion)), model.eval().decode(model.encode_motion(motion)))
    assert torch.equal(loaded.feature_std, std) and loaded.to_joints(torch.zeros(1, 4, 67)).shape == (1, 4, 22, 3)
    video = torch.randn(1, 2, 4, 24)
    assert torch.allclose(loaded.encode_video(video), model.encode_video(video))


def test_video_features_are_standardised_before_the_first_convolution():
    from minivista.stage1 import TrainingClip, video_statistics
    rng = np.random.default_rng(0)
    offset, spread = rng.uniform(0.5, 1.0, (2, 1, 24)), rng.uniform(0.02, 0.08, (2, 1, 24))
    clips = [TrainingClip(str(i), np.zeros((8, 67)), (offset + spread * rng.standard_normal((2, 50, 24))).astype(np.float32))
             for i in range(4)]
    mean, std = video_statistics(clips)
    assert mean.shape == std.shape == (2, 24) and np.allclose(std, spread[:, 0], rtol=0.2)
    raw, standardised = DualAE(CONFIG), DualAE(CONFIG, video_mean=mean, video_std=std)
    standardised.load_state_dict({**raw.state_dict(), **{k: v for k, v in standardised.state_dict().items() if "video_encoder.feature" in k}})
    unit = torch.randn(1, 2, 4, 24)
    as_recorded = torch.from_numpy(mean)[None, :, None] + unit * torch.from_numpy(std)[None, :, None]  # (1, 2, 4, 24)
    assert torch.allclose(standardised.encode_video(as_recorded), raw.encode_video(unit), atol=1e-5)


def test_asking_for_cuda_without_it_is_a_clear_error():
    from minivista.training import resolve_device
    if torch.cuda.is_available():
        pytest.skip("CUDA is available here")
    with pytest.raises(RuntimeError, match="--device cpu"):
        resolve_device("cuda")
    assert resolve_device("cpu").type == "cpu"
