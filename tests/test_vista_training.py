"""vista_training.py: a short Stage 2 run lowers the loss, its snapshots keep the state at every interval, runs are named by config,
the mixed steps' learning-rate restart."""

import numpy as np
import torch
from helpers import VISTA_CONFIG, batches, classifier, tiny_vista

from minivista.cross_batch import TermGuard, cross_batch_step
from minivista.vista_training import Stage2Config
from minivista.training import TrainConfig, Trainer


def test_a_short_training_run_lowers_the_loss(tmp_path):
    model, config = tiny_vista(), Stage2Config(vista=VISTA_CONFIG)
    trainer = Trainer(model, TrainConfig(steps=80, lr=3e-3, ema_decay=None), tmp_path / "ckpt.pt")
    fixed = [batches(seed) for seed in range(4)]
    guard, cls = TermGuard(), classifier()
    history = trainer.fit(lambda step, _fraction, _shard: cross_batch_step(model, config, fixed[step % 4], cls, guard, run_cycle=step % 2 == 0,
                                                      generator=torch.Generator().manual_seed(step)))
    first = np.mean([h["content/diffusion"] + h["style/diffusion"] for h in history[:10]])
    last = np.mean([h["content/diffusion"] + h["style/diffusion"] for h in history[-10:]])
    assert last < 0.8 * first and guard.skipped == 0
    assert any("cycle/recovery" in h for h in history)


def test_snapshots_keep_the_state_at_every_interval(tmp_path):
    from minivista.training import load_checkpoint, snapshot_path
    model, config = tiny_vista(), Stage2Config(vista=VISTA_CONFIG, use_cycle_pass=False)
    trainer = Trainer(model, TrainConfig(steps=6, lr=1e-3, ema_decay=0.9), tmp_path / "checkpoint.pt", snapshot_every=3)
    fixed, cls, guard = batches(), classifier(), TermGuard()
    trainer.fit(lambda step, _fraction, _shard: cross_batch_step(model, config, fixed, cls, guard, run_cycle=False))
    assert sorted(p.name for p in (tmp_path / "snapshots").iterdir()) == ["step-000003.pt", "step-000006.pt"]
    third, sixth = load_checkpoint(snapshot_path(tmp_path / "checkpoint.pt", 3)), load_checkpoint(tmp_path / "checkpoint.pt")
    assert third["step"] == 3 and sixth["step"] == 6
    assert any(not torch.equal(third["ema"][k], sixth["ema"][k]) for k in third["ema"])  # a copy of then, not of now


def test_the_attention_bias_names_a_run_of_its_own_and_off_keeps_the_old_names():
    from dataclasses import replace
    from pathlib import Path

    from minivista.vista_training import STAGE2_PRESETS, run_name
    small, stage1 = replace(STAGE2_PRESETS["small"], mixed_lr_restart=False), Path("runs/dualae/checkpoint.pt")
    assert run_name(small, stage1) == "vista-06c9fbb9"                       # the name from before the field existed
    alibi = replace(small, vista=replace(small.vista, attention_bias="alibi"))
    assert run_name(alibi, stage1) != run_name(small, stage1)


def test_the_mixed_steps_learning_rate_restart_names_a_run_of_its_own_and_needs_content_first_steps():
    from dataclasses import replace
    from pathlib import Path

    import pytest

    from minivista.vista_training import STAGE2_PRESETS, run_name
    restarted, stage1 = STAGE2_PRESETS["small"], Path("runs/dualae/checkpoint.pt")
    small = replace(restarted, mixed_lr_restart=False)
    assert restarted.mixed_lr_restart and STAGE2_PRESETS["ci"].mixed_lr_restart   # the synthetic presets restart
    assert run_name(small, stage1) == "vista-06c9fbb9" != run_name(restarted, stage1)   # off: the old name
    with pytest.raises(ValueError, match="content_first_steps"):
        replace(small, mixed_lr_restart=True, content_first_steps=0)
