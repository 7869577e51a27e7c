"""mar.py: the training mask, corruption, the unmasking schedule and sampler, padding, the ALiBi bias."""

import math

import pytest
import torch

from minivista.mar import MARConfig, MARTransformer, alibi_bias, corrupt, iterative_unmask, masked_after, training_mask


def test_training_mask_ratio_and_at_least_one_token():
    g = torch.Generator().manual_seed(0)
    valid = torch.arange(40)[None] < torch.tensor([40, 25, 1] * 2000)[:, None]
    masked = training_mask(valid, g)
    assert not (masked & ~valid).any()
    assert (masked.sum(1) >= 1).all()
    # E[cos(π/2 u)] = 2/π of each clip's tokens
    assert abs((masked[::3].sum(1).float() / 40).mean().item() - 2 / math.pi) < 0.02


def test_corruption_proportions():
    g = torch.Generator().manual_seed(0)
    tokens = torch.randn(200, 50, 8, generator=g)
    masked = torch.ones(200, 50, dtype=torch.bool)
    mask_latent = torch.full((8,), 7.0)
    out, kind = corrupt(tokens, masked, mask_latent, g)
    n = masked.sum().item()
    assert abs(kind["random"].sum().item() / n - 0.10) < 0.01
    assert abs(kind["mask"].sum().item() / n - 0.88) < 0.01
    assert abs(kind["kept"].sum().item() / n - 0.02) < 0.005
    assert torch.equal(out[kind["mask"]], mask_latent.expand(int(kind["mask"].sum()), 8))
    assert torch.equal(out[kind["kept"]], tokens[kind["kept"]])


def test_unmasking_schedule_ends_at_zero_and_never_grows():
    for length in (1, 5, 18, 49):
        counts = masked_after(length, 18)
        assert counts[-1] == 0 and all(a >= b for a, b in zip([length] + counts, counts))


@pytest.mark.parametrize("policy", ["mar", "mardm"])
def test_unmasking_reveals_every_token_exactly_once(policy):
    valid = torch.arange(12)[None] < torch.tensor([12, 7, 3])[:, None]
    calls = []                                            # (masked, wanted) of every call

    def sample(tokens, masked, wanted):
        assert not (wanted & ~masked).any() and torch.equal(tokens[masked], torch.zeros_like(tokens[masked]))
        calls.append((masked.clone(), wanted.clone()))
        return torch.full(tokens.shape, float(len(calls)))  # token value = the call that sampled it
    tokens = iterative_unmask(sample, valid, 4, iterations=5, policy=policy, generator=torch.Generator().manual_seed(0))
    masks = [m for m, _ in calls] + [torch.zeros_like(valid)]
    revealed = sum((before & ~after).long() for before, after in zip(masks, masks[1:]))
    assert torch.equal(revealed, valid.long())            # each valid position revealed once, padding never
    assert torch.equal(calls[0][0], valid)
    assert (tokens[~valid] == 0).all()
    for k, (before, after) in enumerate(zip(masks, masks[1:])):   # a token keeps the value of the call revealing it
        assert (tokens[before & ~after] == k + 1).all()
    sampled = sum(w.long() for _, w in calls)
    if policy == "mar":
        assert torch.equal(sampled, valid.long())         # MAR samples each token exactly once
    else:
        assert (sampled[valid] >= 1).all() and sampled.sum() > valid.sum()


def test_the_trace_records_each_revealing_step_and_ends_at_the_result():
    valid = torch.ones(2, 10, dtype=torch.bool)
    sample = lambda tokens, masked, wanted: torch.randn(tokens.shape, generator=torch.Generator().manual_seed(int(masked.sum())))
    untraced = iterative_unmask(sample, valid, 3, iterations=6, policy="mardm", generator=torch.Generator().manual_seed(1))
    trace = []
    traced = iterative_unmask(sample, valid, 3, iterations=6, policy="mardm", generator=torch.Generator().manual_seed(1),
                              trace=trace)
    assert torch.equal(traced, untraced)                  # tracing changes nothing
    assert torch.equal(trace[-1]["tokens"], traced)
    assert torch.equal(sum(step["newly"].long() for step in trace), valid.long())
    assert all(torch.equal(step["wanted"] | step["newly"], step["wanted"]) for step in trace)  # revealed ones were sampled
    assert [step["step"] for step in trace] == sorted({step["step"] for step in trace})


@pytest.mark.parametrize("attention_bias", ["none", "alibi"])
def test_padding_does_not_change_the_valid_positions(attention_bias):
    torch.manual_seed(0)
    mar = MARTransformer(MARConfig(token_dim=6, width=16, depth=2, heads=2, condition_dim=5, attention_bias=attention_bias))
    for p in mar.parameters():
        torch.nn.init.normal_(p, std=0.3)
    tokens, text = torch.randn(1, 9, 6), torch.randn(1, 5)
    short = mar(tokens[:, :6], torch.ones(1, 6, dtype=torch.bool), text)
    padded_tokens = torch.cat([tokens[:, :6], torch.randn(1, 3, 6) * 50], dim=1)
    padded = mar(padded_tokens, torch.arange(9)[None] < 6, text)
    assert torch.allclose(short, padded[:, :6], atol=1e-5)
    with pytest.raises(ValueError, match="text must be"):
        mar(tokens, torch.ones(1, 9, dtype=torch.bool), torch.randn(1, 4))


def test_alibi_slopes_follow_the_paper_and_penalise_distance_symmetrically():
    bias = alibi_bias(6, 4)                                                   # (H, L, L)
    assert torch.allclose(-bias[:, 0, 1], torch.tensor([1 / 4, 1 / 16, 1 / 64, 1 / 256]))   # 2^(-8h/H)
    assert torch.equal(bias, bias.transpose(1, 2)) and (torch.diagonal(bias, dim1=1, dim2=2) == 0).all()
    assert torch.allclose(bias[:, 0, 5], 5 * bias[:, 0, 1])                   # linear in |i - j|


@pytest.mark.parametrize("attention_bias", ["none", "alibi"])
def test_with_equal_scores_the_alibi_bias_alone_decides_where_a_token_looks(attention_bias):
    mar = MARTransformer(MARConfig(token_dim=6, width=16, depth=1, heads=2, condition_dim=5, attention_bias=attention_bias))
    torch.nn.init.zeros_(mar.blocks[0].qkv.weight)                            # every score q.k is 0
    maps = []
    valid = torch.arange(8)[None] < 7                                          # the last key is padding
    mar(torch.randn(1, 8, 6), valid, torch.randn(1, 5), maps=maps)
    weights = maps[0][0]                                                       # (H, L, L)
    assert (weights[..., 7] == 0).all()                                        # padding is never read
    bias = alibi_bias(8, 2) if attention_bias == "alibi" else torch.zeros(2, 8, 8)
    assert torch.allclose(weights[..., :7], bias[..., :7].softmax(dim=-1), atol=1e-6)
    near, far = weights[:, 3, 2:5].sum(-1), weights[:, 3, [0, 6]].sum(-1)     # from position 3
    if attention_bias == "alibi":
        assert (near > 1.5 * far).all()                                        # neighbours first
    else:
        assert torch.allclose(near, 1.5 * far)                                 # 3 keys against 2: uniform


def test_an_unknown_attention_bias_is_refused():
    with pytest.raises(ValueError, match="attention_bias must be"):
        MARConfig(attention_bias="rope")
