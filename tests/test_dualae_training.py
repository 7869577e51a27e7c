"""dualae_training.py: a trained DualAE loads back with its normaliser, checkpoints (whole or mapped) and feature caches refuse what is not theirs, video statistics, the ablation table."""

from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import STAGE1_CONFIG

from minivista.dualae import DualAE
from minivista.dualae_training import ABLATION_COLUMNS, ablation_table
from minivista.atomic_io import atomic_save_npz
from minivista.training import TrainConfig, Trainer, load_checkpoint
from minivista.video_features import load_features


def in_a_mapping_of(tensor, path):
    """Whether the tensor's data lies in a memory mapping of the file `path`; None where the OS does not say."""
    maps = Path("/proc/self/maps")
    if not maps.exists():
        return None
    address = tensor.untyped_storage().data_ptr()
    for line in maps.read_text().splitlines():
        fields = line.split(maxsplit=5)
        if len(fields) == 6 and fields[5] == str(path.resolve()):
            start, end = (int(bound, 16) for bound in fields[0].split("-"))
            if start <= address < end:
                return True
    return False


def test_missing_or_corrupt_checkpoint_and_foreign_feature_cache(tmp_path):
    with pytest.raises(FileNotFoundError, match="train first"):
        load_checkpoint(tmp_path / "none.pt")
    (tmp_path / "half.pt").write_bytes(b"\x80\x02half")
    for mmap in (False, True):
        with pytest.raises(ValueError, match="corrupt"):
            load_checkpoint(tmp_path / "half.pt", mmap)
    weights = torch.randn(5, 3)
    torch.save({"step": 7, "weights": weights}, tmp_path / "whole.pt")
    mapped = load_checkpoint(tmp_path / "whole.pt", mmap=True)   # the tensors read from the file when touched
    assert mapped["step"] == 7 and mapped["weights"].equal(weights)
    whole = load_checkpoint(tmp_path / "whole.pt")
    assert in_a_mapping_of(mapped["weights"], tmp_path / "whole.pt") is not False  # False: read into memory
    assert in_a_mapping_of(whole["weights"], tmp_path / "whole.pt") is not True
    atomic_save_npz(tmp_path / "f.npz", __key__=np.array("aaaa"), clip=np.zeros((2, 3, 4)))
    assert load_features(tmp_path / "f.npz", "aaaa")["clip"].shape == (2, 3, 4)
    with pytest.raises(ValueError, match="another|holds features of backbone"):
        load_features(tmp_path / "f.npz", "bbbb")
    with pytest.raises(FileNotFoundError, match="minivista features"):
        load_features(tmp_path / "none.npz", "aaaa")


def test_load_dualae_restores_the_trained_weights_and_normaliser(tmp_path):
    from minivista.dualae_training import load_dualae
    mean, std = torch.linspace(-1, 1, 67), torch.linspace(0.5, 2, 67)
    video_mean, video_std = torch.full((2, 24), 0.8), torch.linspace(0.02, 0.08, 48).reshape(2, 24)
    model = DualAE(STAGE1_CONFIG, mean, std, video_mean, video_std)
    trainer = Trainer(model, TrainConfig(steps=1, ema_decay=None), tmp_path / "ckpt.pt",
                      run_config={"dualae": STAGE1_CONFIG.__dict__})
    trainer.fit(lambda i, p, shard: {"total": model.decode(model.encode_motion(torch.randn(2, 8, 67))).pow(2).mean()})
    loaded = load_dualae(tmp_path / "ckpt.pt")
    motion = torch.randn(1, 16, 67)
    assert torch.allclose(loaded.decode(loaded.encode_motion(motion)), model.eval().decode(model.encode_motion(motion)))
    assert torch.equal(loaded.feature_std, std) and loaded.to_joints(torch.zeros(1, 4, 67)).shape == (1, 4, 22, 3)
    video = torch.randn(1, 2, 4, 24)
    assert torch.allclose(loaded.encode_video(video), model.encode_video(video))


def test_video_features_are_standardised_before_the_first_convolution():
    from minivista.dualae_training import TrainingClip, video_statistics
    rng = np.random.default_rng(0)
    offset, spread = rng.uniform(0.5, 1.0, (2, 1, 24)), rng.uniform(0.02, 0.08, (2, 1, 24))
    clips = [TrainingClip(str(i), np.zeros((8, 67)), (offset + spread * rng.standard_normal((2, 50, 24))).astype(np.float32))
             for i in range(4)]
    mean, std = video_statistics(clips)
    assert mean.shape == std.shape == (2, 24) and np.allclose(std, spread[:, 0], rtol=0.2)
    raw, standardised = DualAE(STAGE1_CONFIG), DualAE(STAGE1_CONFIG, video_mean=mean, video_std=std)
    standardised.load_state_dict({**raw.state_dict(), **{k: v for k, v in standardised.state_dict().items() if "video_encoder.feature" in k}})
    unit = torch.randn(1, 2, 4, 24)
    as_recorded = torch.from_numpy(mean)[None, :, None] + unit * torch.from_numpy(std)[None, :, None]  # (1, 2, 4, 24)
    assert torch.allclose(standardised.encode_video(as_recorded), raw.encode_video(unit), atol=1e-5)


def test_ablation_table_prints_every_row_under_its_columns():
    figures = {column: float(k) for k, column in enumerate(ABLATION_COLUMNS)}
    table = ablation_table({"all losses": figures, "no alignment": {**figures, "mpjpe_video_cm": 9.5}}).splitlines()
    assert len(table) == 3 and table[0].split() == [column[:20] for column in ABLATION_COLUMNS]
    assert table[1].split() == ["all", "losses"] + [f"{k:.3f}" for k in range(len(ABLATION_COLUMNS))]
    assert table[2].split()[3] == "9.500"
