"""The paper's two baselines, adapted to video as its "Baseline Adaptation to Video Conditioning" says.

    smoodi.py     a frozen latent diffusion prior (MLD's role) over the DualAE's motion tokens,
                  steered by a ControlNet copy of its input half; the style encoder reads the
                  DualAE's video latents; SMooDi's decomposed guidance
    lora_mdm.py   a frozen MDM over motion frames with rank-5 LoRA on its attention, the raw ViViT
                  features as prefix tokens, the three-phase curriculum, prior preservation
    denoiser.py   what both share: the transformer layer, timestep embedding, masked loss, guided sampler

Both train on the same tokens, captions and frozen video features as VISTA and are sampled and
scored by the same evaluation protocol: a baseline has `generate_from_references`, which
`sampling.generate_features` calls in place of VISTA's sampler.
"""

METHODS = ("vista", "smoodi", "lora-mdm")
