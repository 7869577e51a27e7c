"""training.py: frozen parameters stay, resume continues exactly, foreign or corrupt checkpoints, non-finite losses, bf16, devices."""

import pytest
import torch
from helpers import STAGE1_CONFIG, stage1_batch

from minivista.dualae import Discriminator, DualAE, dualae_losses
from minivista.training import TrainConfig, Trainer, learning_rate_factor, load_checkpoint


def _tiny_trainer(tmp_path, steps, seed=0):
    torch.manual_seed(seed)
    model = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.Linear(8, 1))
    model[0].requires_grad_(False)  # a frozen part
    config = TrainConfig(steps=steps, lr=1e-2, ema_decay=0.9, checkpoint_every=2, seed=seed)
    return model, Trainer(model, config, tmp_path / "ckpt.pt", run_config={"name": "tiny"})


def _step(model):
    def step(index, progress, shard):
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

    def interrupted(index, progress, shard):
        if index == 4:
            raise KeyboardInterrupt  # the run dies after its step-4 checkpoint
        return step(index, progress, shard)
    with pytest.raises(KeyboardInterrupt):
        half.fit(interrupted)
    resumed_model, resumed = _tiny_trainer(tmp_path / "b", 6)
    assert resumed.step == 4 and len(resumed.history) == 4
    resumed.fit(_step(resumed_model))
    for a, b in zip(straight_model.parameters(), resumed_model.parameters()):
        assert torch.allclose(a, b, atol=1e-6)
    assert load_checkpoint(tmp_path / "b" / "ckpt.pt")["run_config"]["name"] == "tiny"


def test_the_warm_restart_begins_the_cosine_again_and_leaves_the_steps_before_it_alone(tmp_path):
    steps, restart = 2500, 1500
    assert learning_rate_factor(0, steps) == 1.0 and learning_rate_factor(steps, steps) == pytest.approx(0.1)
    assert all(learning_rate_factor(s, steps, restart) == learning_rate_factor(s, steps) for s in range(0, restart, 50))
    assert learning_rate_factor(restart - 1, steps, restart) < 0.42 < learning_rate_factor(restart, steps, restart) == 1.0
    assert learning_rate_factor(2000, steps, restart) == pytest.approx(0.55)      # halfway down its own cosine
    assert learning_rate_factor(steps, steps, restart) == pytest.approx(0.1)
    plain_model, plain = _tiny_trainer(tmp_path / "plain", 6)
    restarted_model = _tiny_trainer(tmp_path / "unused", 6)[0]                  # its own copy of the same weights
    restarted = Trainer(restarted_model, plain.config, tmp_path / "restarted" / "ckpt.pt", restart_at=3)
    plain.fit(_step(plain_model), until=4)
    restarted.fit(_step(restarted_model), until=4)
    assert plain.optimizer.param_groups[0]["lr"] == pytest.approx(plain.config.lr * learning_rate_factor(4, 6))
    assert restarted.optimizer.param_groups[0]["lr"] == pytest.approx(plain.config.lr * 0.775)  # a third down anew


def test_resume_refuses_another_runs_checkpoint(tmp_path):
    model, trainer = _tiny_trainer(tmp_path, 2)
    trainer.fit(_step(model))
    with pytest.raises(ValueError, match="another run"):
        Trainer(model, trainer.config, tmp_path / "ckpt.pt", run_config={"name": "other"})


def test_non_finite_losses_are_skipped_and_counted(tmp_path):
    model, trainer = _tiny_trainer(tmp_path, 3)
    before = [p.clone() for p in model.parameters()]
    trainer.fit(lambda i, p, shard: {"total": model(torch.ones(1, 4)).sum() * float("nan")})
    assert trainer.skipped == 3 and all(torch.equal(a, b) for a, b in zip(before, model.parameters()))


def test_bf16_autocast_trains_in_bf16_and_keeps_weights_losses_and_eval_in_fp32(tmp_path):
    from minivista.training import native_bf16, resolve_precision
    model, critic = DualAE(STAGE1_CONFIG), Discriminator(STAGE1_CONFIG)
    seen = []
    model.decoder.register_forward_hook(lambda module, inputs, output: seen.append(output.dtype))
    trainer = Trainer(model, TrainConfig(steps=2, precision="bf16", ema_decay=0.5), tmp_path / "ckpt.pt")
    before = [p.clone() for p in model.parameters()]

    def step(index, progress, shard):
        losses = dualae_losses(model, critic, *stage1_batch(), progress=0.9, decode_video=bool(index % 2))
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


def test_asking_for_cuda_without_it_is_a_clear_error():
    from minivista.training import resolve_device
    if torch.cuda.is_available():
        pytest.skip("CUDA is available here")
    with pytest.raises(RuntimeError, match="--device cpu"):
        resolve_device("cuda")
    assert resolve_device("cpu").type == "cpu"
