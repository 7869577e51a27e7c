"""dualae.py: time alignment, the alignment loss's stop-gradient, curriculum phases, pooling, the losses, video standardisation."""

import pytest
import torch
from helpers import STAGE1_CONFIG, stage1_batch

from minivista.dualae import Discriminator, DualAE, DualAEConfig, dualae_losses, latent_length, phase_weights


def test_time_alignment_motion_and_video_latents_match():
    model = DualAE(STAGE1_CONFIG)
    motion, _, video, _ = stage1_batch(frames=48)
    assert model.encode_motion(motion).shape == model.encode_video(video).shape == (3, 16, 12)
    assert model.decode(model.encode_motion(motion)).shape == motion.shape
    assert latent_length(48) == 12
    with pytest.raises(ValueError, match="multiple of 4"):
        model.encode_motion(torch.zeros(1, 42, 67))


def test_decode_each_reads_no_padding_past_a_motion_end():
    """A padded batch decoded at once lets a short motion's last frames read its batch-mates' padding;
    decode_each decodes each alone at its own length (the sampled motions of VISTA and SMooDi)."""
    model = DualAE(STAGE1_CONFIG).eval()
    latent = torch.randn(3, 16, 10)                                        # (B, C, L): lengths 10, 6, 6
    each = model.decode_each(latent, [10, 6, 6])
    assert [m.shape for m in each] == [(40, 67), (24, 67), (24, 67)]
    assert torch.allclose(each[1], model.decode(latent[1:2, :, :6])[0], atol=1e-6)
    assert torch.allclose(each[0], model.decode(latent[:1])[0], atol=1e-6)
    assert not torch.allclose(model.decode(latent)[1, :24], each[1], atol=1e-4)  # what batch decoding gave


def test_alignment_loss_leaves_no_gradient_on_the_motion_encoder():
    model, critic = DualAE(STAGE1_CONFIG), Discriminator(STAGE1_CONFIG)
    losses = dualae_losses(model, critic, *stage1_batch(), progress=0.0, decode_video=True)
    losses["alignment"].backward()
    assert all(p.grad is None or p.grad.abs().max() == 0 for p in model.motion_encoder.parameters())
    assert any(p.grad is not None and p.grad.abs().max() > 0 for p in model.video_encoder.parameters())


def test_curriculum_phases_switch_on_at_their_boundaries():
    assert phase_weights(STAGE1_CONFIG, 0.2)["adversarial"] == 0 and phase_weights(STAGE1_CONFIG, 0.26)["adversarial"] > 0
    assert phase_weights(STAGE1_CONFIG, 0.5)["cycle"] == 0 and phase_weights(STAGE1_CONFIG, 0.6)["cycle"] > 0
    off = DualAEConfig(use_cycle=False, use_alignment=False)
    assert phase_weights(off, 0.9)["cycle"] == 0 and phase_weights(off, 0.9)["alignment"] == 0
    model, critic = DualAE(STAGE1_CONFIG), Discriminator(STAGE1_CONFIG)
    early = dualae_losses(model, critic, *stage1_batch(), progress=0.1, decode_video=False)
    late = dualae_losses(model, critic, *stage1_batch(), progress=0.9, decode_video=False)
    assert early["cycle"] == 0 and early["adversarial"] == 0 and late["cycle"] > 0 and late["adversarial"] > 0


@pytest.mark.parametrize("pooling, pooled", [("meanstd", 32), ("mean", 16)])
def test_style_token_shape_and_pooling(pooling, pooled):
    model = DualAE(DualAEConfig(**{**STAGE1_CONFIG.__dict__, "pooling": pooling}))
    latent = torch.randn(4, 16, 10)
    assert model.pool(latent).shape == (4, pooled) and model.style_token(latent).shape == (4, 48)
    steady = torch.ones(1, 16, 10)
    moving = steady + torch.tensor([1.0, -1.0] * 5)  # same mean over time, different spread
    changes = not torch.allclose(model.style_token(steady), model.style_token(moving), atol=1e-4)
    assert changes == (pooling == "meanstd")  # only mean+std pooling sees how the latent varies in time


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
