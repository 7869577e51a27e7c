"""diffmlp.py: zero output at initialisation, the loss's weights, per-row style tokens, late routing's needs."""

import pytest
import torch
from helpers import small_mlp


def test_diffmlp_output_is_zero_at_init_and_independent_of_style():
    torch.manual_seed(0)
    mlp = small_mlp()
    x, t, z = torch.randn(7, 6), torch.randint(0, 100, (7,)), torch.randn(7, 10)
    assert torch.equal(mlp.net(x, t, z, torch.randn(7, 5)), torch.zeros(7, 6))  # zero final layer
    assert [round(w, 3) for w in mlp.net.block_weights] == [round(2 / 3, 3), 1.0]


def test_diffmlp_loss_weights_and_learns():
    torch.manual_seed(0)
    mlp = small_mlp()
    target, context, style = torch.randn(64, 6) * 0.2 + 1.0, torch.randn(64, 10), torch.zeros(64, 5)
    out = mlp(target, context, style)
    assert out["x0"].shape == (64, 6) and out["loss"].item() == pytest.approx(1.0, abs=0.15)
    optimizer = torch.optim.Adam(mlp.parameters(), lr=3e-3)
    first = None
    for _ in range(150):
        loss = mlp(target, context, style)["loss"]
        first = first if first is not None else loss.item()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert loss.item() < 0.7 * first
    # once trained (ε̂ depends on x_t), a token of weight zero still does not count: garbage in it
    # leaves the loss unchanged under the same draws, and changes it when every token counts
    weight = (torch.arange(64) % 2).float()
    garbage = target.clone()
    garbage[weight == 0] = 1e3

    def loss_of(x, w):
        with torch.no_grad():
            return mlp(x, context, style, w, generator=torch.Generator().manual_seed(5))["loss"]
    assert torch.allclose(loss_of(target, weight), loss_of(garbage, weight), rtol=1e-6)
    assert not torch.allclose(loss_of(target, None), loss_of(garbage, None))


def test_distinct_style_tokens_with_an_index_equal_one_token_per_row():
    """Training passes a clip's style once with each row's index; it must equal the per-row form."""
    torch.manual_seed(0)
    mlp = small_mlp()
    for parameter in mlp.parameters():  # away from the zero init, so that the style matters
        torch.nn.init.normal_(parameter, std=0.3)
    x, t, z = torch.randn(7, 6), torch.randint(0, 100, (7,)), torch.randn(7, 10)
    styles, index = torch.randn(3, 5), torch.tensor([0, 0, 1, 2, 2, 2, 1])
    per_row = mlp.net(x, t, z, styles[index])
    assert torch.allclose(mlp.net(x, t, z, styles, index), per_row, atol=1e-5)
    assert not torch.allclose(mlp.net(x, t, z, styles[torch.tensor([1, 0, 1, 2, 2, 2, 1])]), per_row, atol=1e-3)
    draws = [mlp(x, z, s, generator=torch.Generator().manual_seed(3), style_index=i)
             for s, i in ((styles, index), (styles[index], None))]
    assert torch.allclose(draws[0]["loss"], draws[1]["loss"], atol=1e-5) and torch.allclose(draws[0]["x0"], draws[1]["x0"], atol=1e-4)


def test_diffmlp_needs_a_style_token_when_routing_late():
    mlp = small_mlp()
    with pytest.raises(ValueError, match="style token"):
        mlp.net(torch.randn(2, 6), torch.zeros(2, dtype=torch.long), torch.randn(2, 10))
