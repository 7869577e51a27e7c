"""Prompts in a user's own words: does the action a prompt names come out as often as it does for
the world's own captions?

Every caption of the synthetic world comes from one small grammar (data_synth/captions.py), and
the frozen text encoder saw nothing else in training. A user writes "somebody boots an imaginary
ball", not "a person kicks with the left leg". `OWN_WORDS` holds two such prompts for each of the
world's 19 single actions, written without the grammar's words for that action (a test checks
it). The check samples them beside as many grammar captions of the same action, at the same
lengths, and asks an action classifier (a GRU trained on the content set's single-action ground
truth, its held-out accuracy reported) which action came out:

    rate(prompts) = share of samples classified as the action their prompt names
    ratio         = rate(own words) / rate(grammar captions)          target: >= 0.8

Both with no style and with style references of every style, at a given guidance.
"""

from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from .evaluation_protocol import Setting, clip_frames, sample_motions
from .evaluators import (EvaluatorConfig, classify_styles, load_evaluator, save_evaluator, train_style_evaluator, version_key)
from .guidance import Guidance
from .metrics import mean_interval
from .sampling import style_by_name

OWN_WORDS = {  # action -> prompts that avoid the grammar's words for it
    "walk": ("somebody ambles along a path", "a guy marches on at an easy tempo"),
    "run": ("somebody dashes off at top speed", "a person races along at full speed"),
    "run_backward": ("somebody dashes rearwards without turning around", "a person retreats at speed, facing the other way"),
    "walk_backward": ("someone retreats carefully without turning around", "a person edges rearwards, eyes to the front"),
    "sidestep": ("somebody slides over to the left like a crab", "a person edges along to the right"),
    "sidestep_run": ("a person darts over to the left crab-style", "someone scoots rapidly over to the right"),
    "turn_in_place": ("somebody pivots to face the other way", "a person swivels round to the left"),
    "walk_circle": ("somebody loops in a big ring", "a person paces a round path to the right"),
    "jump_in_place": ("somebody bounces off the ground with both feet", "a person springs upward and lands where they started"),
    "jump_forward": ("somebody bounds over a puddle in front of them", "a person springs a long way to the front"),
    "kick": ("somebody boots an imaginary ball", "a person swings a leg out to strike something"),
    "squat": ("somebody sinks low and rises again", "a person lowers their hips toward the floor and comes back up"),
    "sit_down_stand_up": ("somebody perches on a stool for a moment, then is back on their feet",
                          "a person drops onto a bench and pops back upright"),
    "wave": ("somebody says goodbye to a friend across the street", "a person signals hi with one arm high"),
    "clap": ("somebody gives a round of applause", "a person cheers by smacking one palm on the other"),
    "punch": ("somebody jabs like a boxer in the ring", "a person hits out hard at an invisible target"),
    "raise_arms": ("somebody reaches for the sky", "a person stretches both hands high above the head"),
    "bow": ("a person thanks the audience with a polite dip of the torso", "someone tips the upper body down respectfully"),
    "idle": ("somebody just hangs around doing nothing", "a person remains motionless"),
}
ACTIONS = tuple(sorted(OWN_WORDS))


def single_action_clips(data, split: str) -> list:
    """The content set's clips of one action (not sequences or concurrent pairs) in a split."""
    return [clip for clip in data.content[split] if clip.meta.get("mode") == "single" and clip.meta.get("action") in OWN_WORDS]


def action_classifier(data, config: EvaluatorConfig, folder: Path, seed: int = 0, device: str = "cpu"):
    """A GRU classifier of the 19 single actions, trained once on the content set's train split and
    cached in `folder`; (model, report) with its top-1 accuracy on the test split's ground truth."""
    train, test = single_action_clips(data, "train"), single_action_clips(data, "test")
    config = replace(config, num_styles=len(ACTIONS))  # the style evaluator's network, one class per action
    path = Path(folder) / f"action-{version_key('action', config, [c.id for c in train], seed)}.pt"
    if path.exists():
        return load_evaluator(path, "style")
    model = train_style_evaluator([c.motion for c in train], [ACTIONS.index(c.meta["action"]) for c in train], config, seed,
                                  device)
    predicted = classify_styles(model, [c.motion for c in test], device=device)
    truth = np.array([ACTIONS.index(c.meta["action"]) for c in test])
    report = {"ground_truth_top1": float((predicted == truth).mean()), "test_clips": len(test),
              "chance": float(np.bincount(truth).max() / len(truth))}
    save_evaluator(path, model, "style", report)
    return model.eval(), report


def prompts(data, per_action: int = 2) -> dict:
    """Own-words prompts and grammar captions, the same number per action, at the same lengths
    (those of the action's held-out clips): {"own": [...], "grammar": [...]} of (text, action, frames)."""
    by_action: dict[str, list] = {}
    for clip in single_action_clips(data, "test"):
        by_action.setdefault(clip.meta["action"], []).append(clip)
    out = {"own": [], "grammar": []}
    for action in ACTIONS:
        clips = by_action.get(action, [])[:per_action]
        for text, clip in zip(OWN_WORDS[action], clips):
            frames = clip_frames(len(clip.motion))
            out["own"].append((text, action, frames))
            out["grammar"].append((clip.captions[0], action, frames))
    return out


def check(model, data, classifier, text_encoder, evaluation, guidance: Guidance, world: Path, features: dict, seed: int = 0,
          seeds: tuple = (0, 1), styled: bool = False) -> dict:
    """rate(own words), rate(grammar) and their ratio per sampling seed (offsets of `seed`) and as mean ±
    Student's t half-width; with `styled`, each prompt gets a reference of a style (every style in turn,
    from the `world` folder's style set and its cached video `features`)."""
    pairs = prompts(data)
    styles = [s for s in data.styles if s != "neutral"]
    per_seed = {"own": [], "grammar": [], "ratio": []}
    per_action = {kind: {action: [] for action in ACTIONS} for kind in pairs}
    for replication in seeds:
        rates = {}
        for kind, items in pairs.items():
            references = [style_by_name(styles[k % len(styles)], world, features, index=k) if styled else None for k in range(len(items))]
            setting = Setting([text for text, _, _ in items], references, [frames for _, _, frames in items], None, [], None, [])
            generated = sample_motions(model, setting, guidance, text_encoder, evaluation, seed + 1000 * replication)
            predicted = classify_styles(classifier, [g.numpy() for g in generated])
            hits = predicted == np.array([ACTIONS.index(action) for _, action, _ in items])
            rates[kind] = float(hits.mean())
            for (_, action, _), hit in zip(items, hits):
                per_action[kind][action].append(float(hit))
        per_seed["own"].append(rates["own"])
        per_seed["grammar"].append(rates["grammar"])
        per_seed["ratio"].append(rates["own"] / rates["grammar"] if rates["grammar"] else float("nan"))
    return {"guidance": asdict(guidance), "styled": styled, "seeds": list(seeds), "prompts_per_kind": len(pairs["own"]),
            "per_seed": per_seed, **{name: mean_interval(values) for name, values in per_seed.items()},
            "per_action": {kind: {action: float(np.mean(hits)) for action, hits in actions.items() if hits}
                           for kind, actions in per_action.items()}}


def nearest_caption_actions(data, text_encoder) -> dict:
    """Where the frozen text encoder itself puts the prompts: the share whose nearest training caption
    (cosine, among the content set's single-action clips) is one of the named action. It separates
    an encoder that cannot tell the prompt from other actions from a model that does not follow it."""
    train = single_action_clips(data, "train")
    captions = np.concatenate([clip.text for clip in train])                       # (N, Dt)
    actions = np.array([clip.meta["action"] for clip in train for _ in clip.captions])
    captions = captions / np.linalg.norm(captions, axis=1, keepdims=True)
    out = {}
    for kind, items in prompts(data).items():
        vectors = text_encoder.encode([text for text, _, _ in items]).numpy()
        vectors = vectors / np.linalg.norm(vectors, axis=1, keepdims=True)
        nearest = actions[np.argmax(vectors @ captions.T, axis=1)]
        out[kind] = float(np.mean(nearest == np.array([action for _, action, _ in items])))
    return out


def ratio_of_means(result: dict) -> float:
    """rate(own) / rate(grammar) over all seeds: the target's figure (the per-seed ratios are beside it)."""
    grammar = float(np.mean(result["per_seed"]["grammar"]))
    return float(np.mean(result["per_seed"]["own"])) / grammar if grammar else float("nan")

