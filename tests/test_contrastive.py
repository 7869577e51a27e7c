"""The contrastive Stage 1 option (dualae.supervised_contrastive, DualAEConfig.style_objective): the
loss against its formula written as a loop, what it rewards, its errors, and the option through the
DualAE, the run names, the pipeline's variants, the CLI and Stage 2."""

import math
from dataclasses import replace

import pytest
import torch
from helpers import DUALAE, STAGE1_CONFIG, VISTA_CONFIG, stage1_batch

from minivista import pipeline
from minivista.config import get_scale
from minivista.domain_shift import stage1_reading
from minivista.dualae import Discriminator, DualAE, DualAEConfig, dualae_losses, supervised_contrastive
from minivista.dualae_training import STAGE1_PRESETS, run_name
from minivista.vista import VISTA

CONTRASTIVE = replace(STAGE1_CONFIG, style_objective="contrastive")


def looped_supervised_contrastive(embeddings, labels, temperature):
    """Khosla et al.'s L_out^sup term by term, as their equation (2) reads."""
    z = [e / e.norm() for e in embeddings.double()]
    terms = []
    for i in range(len(z)):
        positives = [p for p in range(len(z)) if p != i and labels[p] == labels[i]]
        if not positives:
            continue
        denominator = sum(math.exp(float(z[i] @ z[a]) / temperature) for a in range(len(z)) if a != i)
        terms.append(-sum(math.log(math.exp(float(z[i] @ z[p]) / temperature) / denominator) for p in positives) / len(positives))
    return sum(terms) / len(terms)


def test_supervised_contrastive_is_the_papers_equation():
    generator = torch.Generator().manual_seed(0)
    embeddings = torch.randn(9, 6, generator=generator)
    labels = torch.tensor([0, 1, 0, 2, 1, 0, 3, 2, 1])           # style 3 has no positive: it anchors nothing
    for temperature in (0.1, 0.5):
        assert supervised_contrastive(embeddings, labels, temperature).item() == pytest.approx(
            looped_supervised_contrastive(embeddings, labels, temperature), rel=1e-5)


def test_a_batch_with_no_two_clips_of_one_style_gives_a_zero_term_that_keeps_the_graph():
    embeddings = torch.randn(4, 6, requires_grad=True)
    loss = supervised_contrastive(embeddings, torch.tensor([0, 1, 2, 3]), 0.1)
    loss.backward()
    assert loss.item() == 0.0 and embeddings.grad is not None and embeddings.grad.abs().max() == 0


def test_supervised_contrastive_rewards_clusters_by_style_and_ignores_length():
    generator = torch.Generator().manual_seed(1)
    labels = torch.tensor([0, 0, 0, 1, 1, 1, 2, 2, 2])
    centres = torch.randn(3, 8, generator=generator) * 4
    clustered = centres[labels] + 0.1 * torch.randn(9, 8, generator=generator)
    mixed = clustered[torch.tensor([0, 3, 6, 1, 4, 7, 2, 5, 8])]   # the same points, labels scrambled
    assert supervised_contrastive(clustered, labels, 0.1) < 0.5 * supervised_contrastive(mixed, labels, 0.1)
    scaled = clustered * torch.linspace(0.5, 3, 9)[:, None]        # only directions count
    assert supervised_contrastive(scaled, labels, 0.1).item() == pytest.approx(supervised_contrastive(clustered, labels, 0.1).item(), rel=1e-5)


def test_the_config_needs_a_known_objective_and_a_positive_temperature():
    with pytest.raises(ValueError, match="style_objective"):
        DualAEConfig(style_objective="triplet")
    with pytest.raises(ValueError, match="temperature"):
        DualAEConfig(style_objective="contrastive", temperature=0.0)


def test_contrastive_dualae_has_no_style_heads_and_its_style_loss_trains_the_token():
    model, critic = DualAE(CONTRASTIVE), Discriminator(CONTRASTIVE)
    assert not hasattr(model, "style_head") and not hasattr(model, "token_head")
    assert hasattr(DualAE(STAGE1_CONFIG), "style_head")
    motion, video_motion, video, _ = stage1_batch()
    styles = torch.tensor([0, 3, 0])
    losses = dualae_losses(model, critic, motion, video_motion, video, styles, progress=0.0, decode_video=False)
    expected = (supervised_contrastive(model.encode_video(video).mean(-1), styles, 0.1)
                + supervised_contrastive(model.style_token(model.encode_video(video)), styles, 0.1))
    assert losses["style"].item() == pytest.approx(expected.item(), rel=1e-5)
    losses["style"].backward()
    assert all(p.grad is not None and p.grad.abs().max() > 0 for p in model.style_mlp.parameters())
    with pytest.raises(ValueError, match="style head"):
        stage1_reading(model, {}, {}, [])


def test_each_variant_gets_a_run_of_its_own_and_the_paper_recipe_keeps_its_name():
    small = STAGE1_PRESETS["small"]
    contrastive = pipeline.stage1_config(get_scale("small"), "contrastive")
    assert contrastive.dualae.style_objective == "contrastive" and contrastive.train == small.train
    assert contrastive.randomised_copies == small.randomised_copies == 2   # the variants change the preset, randomised
    assert run_name(contrastive) not in {run_name(small), run_name(replace(contrastive, dualae=replace(contrastive.dualae, temperature=0.2)))}
    paper = pipeline.stage1_config(get_scale("small"), "paper")
    assert (paper.randomised_copies, paper.view_dropout, small.view_dropout) == (0, 0.0, 0.25)
    assert run_name(paper) == "dualae-0bdb96c8"                         # the name the paper's recipe was trained under
    assert run_name(small) != run_name(paper)
    with pytest.raises(ValueError, match="unknown Stage 1 variant"):
        pipeline.stage1_config(get_scale("small"), "bigger")


def test_the_cli_takes_one_variant_at_a_time(capsys):
    from minivista.__main__ import main
    with pytest.raises(SystemExit):
        main(["train-dualae", "--scale", "ci", "--paper-stage1", "--contrastive"])
    assert "not allowed with argument" in capsys.readouterr().err


def test_stage2_builds_on_a_contrastive_dualae_and_trains_only_its_decoder():
    torch.manual_seed(0)
    dualae = DualAE(replace(DUALAE, style_objective="contrastive"))
    model = VISTA(VISTA_CONFIG, dualae)
    trainable = {name for name, p in model.dualae.named_parameters() if p.requires_grad}
    assert trainable and all(name.startswith("decoder.") for name in trainable)
    assert all(p.requires_grad for p in model.style_mlp.parameters())   # Stage 2's own copy of the token MLP


def test_runs_recorded_before_the_objective_existed_still_match_their_config():
    """A run checks its recorded config on resume: the default's record must read as it did before the
    objective's fields came, and a contrastive run's must name its objective."""
    from minivista.dualae_training import described_dualae
    recorded = described_dualae(DualAEConfig())
    assert "style_objective" not in recorded and "temperature" not in recorded
    assert DualAEConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in recorded.items()}) == DualAEConfig()
    contrastive = described_dualae(DualAEConfig(style_objective="contrastive", temperature=0.2))
    assert (contrastive["style_objective"], contrastive["temperature"]) == ("contrastive", 0.2)
