"""The own-words prompts avoid the world's words for their action, and are paired with grammar captions."""

from types import SimpleNamespace

import numpy as np

from data_synth.actions import ACTIONS as WORLD_ACTIONS
from data_synth.captions import verb_phrases
from minivista.own_words import ACTIONS, OWN_WORDS, prompts

# words a user may share with the grammar: function words, body parts, sides
SHARED = {"a", "an", "the", "to", "and", "of", "with", "their", "they", "both", "up", "in", "on", "at", "one", "as", "can",
          "is", "then", "for", "like", "it", "hands", "hand", "arm", "arms", "leg", "legs", "foot", "feet", "left", "right",
          "person", "someone", "somebody", "guy", "other", "way", "them", "by", "back"}
PARAMETERS = [{"speed": speed, "direction": side, "angle": angle, "radius": radius, "frames": 100, "height": height,
               "distance": distance, "leg": side, "repetitions": repetitions, "depth": depth, "hand": side}
              for speed in (0.5, 1.2, 3.0) for side in ("left", "right") for angle in (90, 130, 180) for radius in (1.0, 2.5)
              for height, distance, depth, repetitions in ((0.1, 0.5, 0.2, 1), (0.3, 0.9, 0.9, 3))]


def words(text):
    return set(text.lower().replace(",", " ").replace(".", " ").split())


def grammar_words(action):
    rng, found = np.random.default_rng(0), set()
    for params in PARAMETERS:
        for _ in range(3):
            for finite, gerund in verb_phrases(action, params, rng):
                found |= words(finite) | words(gerund)
    return found


def test_every_single_action_of_the_world_has_two_own_words_prompts():
    assert set(ACTIONS) == set(OWN_WORDS) == set(WORLD_ACTIONS)
    assert all(len(set(texts)) == 2 for texts in OWN_WORDS.values())


def test_own_words_avoid_the_grammar_words_of_their_action():
    for action, texts in OWN_WORDS.items():
        forbidden = grammar_words(action) - SHARED
        assert len(forbidden) >= 5, action  # the grammar was read
        for text in texts:
            assert not words(text) & forbidden, (action, text, words(text) & forbidden)


def test_prompts_pair_each_own_words_prompt_with_a_grammar_caption_of_its_action_at_its_length():
    def clip(index, action, mode="single"):
        return SimpleNamespace(id=f"C{index}", meta={"mode": mode, "action": action}, motion=np.zeros((60 + 8 * index, 67)),
                               captions=[f"a person does {action} number {index}."])
    clips = [clip(k, action) for k, action in enumerate(["kick", "kick", "kick", "wave"])] + [clip(9, "walk", "sequence")]
    pairs = prompts(SimpleNamespace(content={"test": clips}))
    assert [action for _, action, _ in pairs["own"]] == ["kick", "kick", "wave"] == [a for _, a, _ in pairs["grammar"]]
    assert [text for text, _, _ in pairs["own"]] == [*OWN_WORDS["kick"], OWN_WORDS["wave"][0]]
    assert [frames for _, _, frames in pairs["own"]] == [frames for _, _, frames in pairs["grammar"]] == [60, 68, 84]
    assert pairs["grammar"][2][0] == "a person does wave number 3."
