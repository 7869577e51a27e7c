"""vivit.py: the golden test against transformers.VivitModel, token shapes and order, preprocessing, windows, the paper preset."""

import pytest
import torch

from minivista.vivit import PRESETS, ViViT, ViViTConfig, clip_windows, preprocess


def small_config():
    return ViViTConfig(image_size=32, num_frames=8, tubelet=(2, 8, 8), width=48, depth=2, heads=4, mlp_dim=96)


@pytest.mark.parametrize("renamed", [False, True])
def test_golden_against_transformers_vivit(renamed):
    transformers = pytest.importorskip("transformers", reason="transformers is a test extra: pip install -e '.[test]'")
    config = small_config()
    hf_config = transformers.VivitConfig(image_size=32, num_frames=8, tubelet_size=[2, 8, 8], hidden_size=48,
                                         num_hidden_layers=2, num_attention_heads=4, intermediate_size=96,
                                         hidden_act="gelu_pytorch_tanh", layer_norm_eps=1e-6)
    torch.manual_seed(0)
    reference = transformers.VivitModel(hf_config, add_pooling_layer=False).eval()
    state = reference.state_dict()
    if renamed:  # the hub checkpoint's (transformers 4) names, as docs/background.md §7 lists them
        old = {"attention.q_proj": "attention.attention.query", "attention.k_proj": "attention.attention.key",
               "attention.v_proj": "attention.attention.value", "attention.o_proj": "attention.output.dense",
               "mlp.fc1": "intermediate.dense", "mlp.fc2": "output.dense"}
        converted = {}
        for name, tensor in state.items():
            for new, legacy in old.items():
                name = name.replace(new, legacy)
            converted[name.replace("layers.", "encoder.layer.")] = tensor
        state = converted
    ours = ViViT(config).eval()
    ours.load_hf_state_dict(state)
    pixels = torch.rand(2, 8, 3, 32, 32) * 2 - 1
    with torch.no_grad():
        expected = reference(pixel_values=pixels).last_hidden_state
        got = ours(pixels)
    assert got.shape == expected.shape == (2, 1 + 4 * 4 * 4, 48)
    assert (got - expected).abs().max() < 1e-5


def test_token_shapes_and_time_major_order():
    model = ViViT(small_config())
    assert small_config().grid == (4, 4, 4) and small_config().num_tokens == 64
    pixels = torch.zeros(1, 8, 3, 32, 32)
    pixels[:, 2:4] = 1.0  # only the second tubelet step differs
    tokens = model.embed(pixels)
    differs = (tokens - model.embed(torch.zeros_like(pixels))).abs().sum(-1)[0]   # (64,)
    assert torch.nonzero(differs > 1e-6).flatten().tolist() == list(range(16, 32))
    assert model.pooled_steps(pixels).shape == (1, 4, 48)


def test_preprocess_scales_to_minus_one_one():
    frames = torch.tensor([0, 255], dtype=torch.uint8).reshape(1, 2, 1, 1, 1).expand(1, 2, 4, 4, 3)
    pixels = preprocess(frames)
    assert pixels.shape == (1, 2, 3, 4, 4) and pixels.min() == -1 and pixels.max() == 1


def test_wrong_clip_size_is_a_clear_error():
    with pytest.raises(ValueError, match="render at the backbone's resolution"):
        ViViT(small_config())(torch.zeros(1, 8, 3, 64, 64))
    with pytest.raises(ValueError, match="missing"):
        ViViT(small_config()).load_hf_state_dict({"embeddings.cls_token": torch.zeros(1, 1, 48)})


def test_windows_cover_the_clip():
    video = torch.arange(21).reshape(21, 1, 1, 1).expand(21, 2, 2, 3)
    windows = clip_windows(video, 8)
    assert windows.shape == (3, 8, 2, 2, 3) and windows[2, -1, 0, 0, 0] == 20 and windows[1, 0, 0, 0, 0] == 8


def test_paper_preset_size():
    with torch.device("meta"):
        model = ViViT("b16x2")
    assert PRESETS["b16x2"].num_tokens == 16 * 14 * 14
    assert abs(model.parameter_count() - 88.6e6) < 1.0e6  # ViViT-B/16x2 without its pooler: ~88.6M
