"""Classifier-free guidance with separate text and style conditions (docs/background.md §4).

Every diffusion step evaluates ε under a few conditions (branches) and blends them; ε(t, s) has
text t and style s, and 0 in a slot means the null condition (zero text vector, zero style token):

    2-way             ε = ε(0,0) + s · (ε(t,s) − ε(0,0))
    3-way (additive)  ε = ε(0,0) + s_text · (ε(t,0) − ε(0,0)) + s_style · (ε(0,s) − ε(0,0))
    3-way style-first ε = ε(0,0) + s_style · (ε(0,s) − ε(0,0)) + s_text · (ε(t,s) − ε(0,s))
    3-way text-first  ε = ε(0,0) + s_text · (ε(t,0) − ε(0,0)) + s_style · (ε(t,s) − ε(t,0))

The text-first form is SMooDi's decomposed guidance (its defaults s_text 7.5, s_style 1.5): the
style term is measured with the text on, so it pulls style into what the text already asks for.

Additive 3-way gives the user two independent dials: text pulls content, style pulls style.
All branches see the same x_t (one chain, so the same noise in every branch), and are evaluated as
one batched forward: a (branches · N) batch costs about one pass, not `branches` passes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

TEXT_AND_STYLE, NULL, TEXT_ONLY, STYLE_ONLY = (True, True), (False, False), (True, False), (False, True)
BRANCHES = {
    "none": (TEXT_AND_STYLE,),
    "2way": (TEXT_AND_STYLE, NULL),
    "3way": (TEXT_ONLY, STYLE_ONLY, NULL),
    "3way-style-first": (STYLE_ONLY, TEXT_AND_STYLE, NULL),
    "3way-text-first": (TEXT_ONLY, TEXT_AND_STYLE, NULL),
}


@dataclass(frozen=True)
class Guidance:
    mode: str = "2way"                 # "none", "2way", "3way" (additive), "3way-style-first" or "3way-text-first"
    s_text: float = 4.5                # the text scale (2-way: its single scale s)
    s_style: float = 2.0               # the style scale (3-way only)

    def __post_init__(self):
        if self.mode not in BRANCHES:
            raise ValueError(f"unknown guidance {self.mode!r}; choose one of {sorted(BRANCHES)}")

    @property
    def branches(self) -> tuple:
        return BRANCHES[self.mode]


def combine(guidance: Guidance, epsilon: dict) -> torch.Tensor:
    """Blend the branches' ε (a dict keyed by (text on, style on)) by the guidance formula."""
    e = epsilon
    if guidance.mode == "none":
        return e[TEXT_AND_STYLE]
    if guidance.mode == "2way":
        return e[NULL] + guidance.s_text * (e[TEXT_AND_STYLE] - e[NULL])
    if guidance.mode == "3way":
        return e[NULL] + guidance.s_text * (e[TEXT_ONLY] - e[NULL]) + guidance.s_style * (e[STYLE_ONLY] - e[NULL])
    if guidance.mode == "3way-text-first":
        return (e[NULL] + guidance.s_text * (e[TEXT_ONLY] - e[NULL])
                + guidance.s_style * (e[TEXT_AND_STYLE] - e[TEXT_ONLY]))
    return (e[NULL] + guidance.s_style * (e[STYLE_ONLY] - e[NULL])
            + guidance.s_text * (e[TEXT_AND_STYLE] - e[STYLE_ONLY]))


def branch_weights(guidance: Guidance) -> dict:
    """The weight each branch's ε gets in the blend (they sum to 1): every form is a weighted sum.

    Expanding the formulas shows what a pair of scales does: at 2-way s = 4.5 the null branch gets
    1 - s = -3.5; at additive 3-way 4.5 / 2.0 the text-only branch gets 4.5, the style-only 2.0 and
    the null -5.5, and no branch sees text and style together.
    """
    s_text, s_style = guidance.s_text, guidance.s_style
    return {
        "none": {TEXT_AND_STYLE: 1.0},
        "2way": {TEXT_AND_STYLE: s_text, NULL: 1 - s_text},
        "3way": {TEXT_ONLY: s_text, STYLE_ONLY: s_style, NULL: 1 - s_text - s_style},
        "3way-text-first": {TEXT_ONLY: s_text - s_style, TEXT_AND_STYLE: s_style, NULL: 1 - s_text},
        "3way-style-first": {STYLE_ONLY: s_style - s_text, TEXT_AND_STYLE: s_text, NULL: 1 - s_style},
    }[guidance.mode]


def guided_epsilon(net, guidance: Guidance, contexts: dict, style_token, batched: bool = True) -> Callable:
    """ε̂(x_t (N, C), t (N,)) guided, for every step of one sampling chain: contexts[branch] (N, Z),
    style_token (N, S) or None. Each branch's condition goes through `net.fixed_condition` once here,
    not once a step (the diffusion step does not change it); `net.denoise` does each step's work."""
    branches = guidance.branches
    null_style = torch.zeros_like(style_token) if style_token is not None else None

    def style_for(branch):
        return style_token if branch[1] else null_style
    if batched:
        count = len(branches)
        fixed = net.fixed_condition(torch.cat([contexts[b] for b in branches]),
                                    torch.cat([style_for(b) for b in branches]) if style_token is not None else None)

        def epsilon(x_t, t):
            return combine(guidance, dict(zip(branches, net.denoise(x_t.repeat(count, 1), t.repeat(count), fixed).chunk(count))))
    else:
        fixed_per_branch = {b: net.fixed_condition(contexts[b], style_for(b)) for b in branches}

        def epsilon(x_t, t):
            return combine(guidance, {b: net.denoise(x_t, t, fixed_per_branch[b]) for b in branches})
    return epsilon
