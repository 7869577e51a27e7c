"""The content-beside-style measurements on cases with known answers."""

from types import SimpleNamespace

import numpy as np
import torch

from minivista.content_style import point, reference_leak, token_probes
from minivista.evaluation_protocol import Evaluators, Setting
from minivista.sampling import StyleReference
from minivista.text import HashEncoder

DIM = 64  # the hash encoder's width, and the stub evaluator's space


class IdentityTextMotion(torch.nn.Module):
    """A stand-in evaluator: a text is its vector, a motion is its first frame."""

    def embed_text(self, text):
        return text

    def embed_motion(self, motion, lengths):
        return motion[:, 0, :DIM]


def test_reference_leak_counts_outputs_nearer_the_references_caption_than_the_prompt():
    encoder = HashEncoder(dim=DIM)
    prompts = ["a person waves with the right hand.", "someone claps both hands.", "a man kicks with the left leg."]
    reference_captions = ["a person walks forward.", "someone runs backward.", "a woman stands still."]
    clips = [SimpleNamespace(id=f"Robot_FW_{k:03d}", captions=[caption]) for k, caption in enumerate(reference_captions)]
    data = SimpleNamespace(style={"test": clips})
    setting = Setting(prompts, [StyleReference("Robot", clip.id, np.zeros(1)) for clip in clips], [40] * 3, np.zeros(3, int),
                      [], None, [])
    evaluators = Evaluators(IdentityTextMotion(), None, {})

    def motions_at(vectors):  # (N, DIM) -> one 4-frame motion each whose embedding is that vector
        return [np.tile(np.pad(v, (0, 67 - DIM)), (4, 1)).astype(np.float32) for v in vectors.numpy()]
    assert reference_leak(motions_at(encoder.encode(prompts)), setting, evaluators, encoder, data) == 0.0
    assert reference_leak(motions_at(encoder.encode(reference_captions)), setting, evaluators, encoder, data) == 1.0
    mixed = torch.cat([encoder.encode(reference_captions[:1]), encoder.encode(prompts[1:])])
    assert abs(reference_leak(motions_at(mixed), setting, evaluators, encoder, data) - 1 / 3) < 1e-9


def test_token_probes_read_an_action_that_the_pooled_latent_holds():
    rng = np.random.default_rng(0)
    codes, styles = ["FW", "ID"], ["neutral", "Robot"]

    def clip(k):  # the pooled latent: style in dimension 0, action in dimension 1, noise elsewhere
        style, code = k % 2, (k // 2) % 2
        pooled = rng.standard_normal(8).astype(np.float32) * 0.1
        pooled[0], pooled[1] = style, code
        return SimpleNamespace(style=style, meta={"content_code": codes[code]}, pooled_video=pooled)
    data = SimpleNamespace(styles=styles, style={"train": [clip(k) for k in range(40)], "test": [clip(k) for k in range(20)]})
    model = SimpleNamespace(latent_mean=torch.zeros(1), style_token=lambda x: x[:, :1])  # a token that keeps style only
    probes = token_probes(model, data)
    assert probes["pooled_video"] == {"style": 1.0, "content_code": 1.0}
    assert probes["style_token"]["style"] == 1.0 and probes["style_token"]["content_code"] <= 0.6
    assert probes["chance"] == {"style": 0.5, "content_code": 0.5}


def test_a_point_carries_mpjpe_only_where_the_setting_has_paired_truth():
    styled = {"sra": {"top1": 0.9}, "r_precision": [0.2, 0.3, 0.4], "joint": 0.35, "skating": 0.02}
    assert point(styled, leak=0.1) == {"sra": 0.9, "rp3": 0.4, "joint": 0.35, "leak": 0.1, "skating": 0.02}
    assert point({**styled, "mpjpe_cm": 11.0}, leak=0.1)["mpjpe_cm"] == 11.0   # transfer: its true styled motions
