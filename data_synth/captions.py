"""Captions from a small grammar: subjects, verb synonyms, paraphrases, adverbs of speed and direction.

Each action gives verb phrases in two forms, finite ("walks forward quickly") and gerund ("walking
forward quickly"), so that compositions read naturally: "X, then Y" for a sequence and "X while Y"
for concurrent actions. Lines are written in HumanML3D's text format `caption#tokens#start#end`,
tokens as word/POS with verbs lemmatised, start and end 0.0 for the whole clip.
"""

from __future__ import annotations

import numpy as np

SUBJECTS = ("a person", "someone", "a man", "a woman", "the person", "a figure", "the subject", "a human")
SEQUENCE_JOINS = ("{a}, then {b}", "{a} and then {b}", "first {a}, then {b}", "{a}, and after that {b}")
# {a} is the locomotion, {b} the arm action; the last form is the paper's conflict prompt's order:
# "a person claps with both hands while walking forward".
CONCURRENT_JOINS = ("{a} while {b_gerund}", "{a}, {b_gerund} at the same time", "{a} and {b} at the same time",
                    "{b} while {a_gerund}")

def _speed_adverb(speed: float, slow: float, fast: float, rng) -> str:
    if speed < slow:
        return str(rng.choice(["slowly", "at a slow pace", "leisurely", "unhurriedly"]))
    if speed > fast:
        return str(rng.choice(["quickly", "briskly", "at a fast pace", "hurriedly"]))
    return str(rng.choice(["", "steadily", "at a normal pace"]))


def _hand(side: str, rng) -> str:
    return str(rng.choice([f"with the {side} hand", f"with their {side} hand", f"using the {side} arm"]))


def verb_phrases(action: str, params: dict, rng: np.random.Generator) -> list[tuple[str, str]]:
    """Paraphrases of one action as (finite, gerund) verb phrases."""
    speed = params.get("speed", 1.0)
    side = params.get("direction", "left")
    if action == "walk":
        adverb = _speed_adverb(speed, 1.0, 1.35, rng)
        options = [("walks forward", "walking forward"), ("walks straight ahead", "walking straight ahead"),
                   ("strolls forward", "strolling forward"), ("moves forward on foot", "moving forward on foot"),
                   ("takes steps forward", "taking steps forward")]
        return [(f"{a} {adverb}".strip(), f"{g} {adverb}".strip()) for a, g in options]
    if action == "run":
        adverb = _speed_adverb(speed, 2.4, 2.9, rng)
        options = [("runs forward", "running forward"), ("jogs forward", "jogging forward"),
                   ("sprints ahead", "sprinting ahead"), ("runs straight ahead", "running straight ahead")]
        return [(f"{a} {adverb}".strip(), f"{g} {adverb}".strip()) for a, g in options]
    if action == "run_backward":
        return [("runs backward", "running backward"), ("jogs backwards", "jogging backwards"),
                ("runs in reverse", "running in reverse")]
    if action == "walk_backward":
        adverb = _speed_adverb(speed, 0.65, 0.85, rng)
        options = [("walks backward", "walking backward"), ("steps backwards", "stepping backwards"),
                   ("walks in reverse", "walking in reverse"), ("backs up", "backing up")]
        return [(f"{a} {adverb}".strip(), f"{g} {adverb}".strip()) for a, g in options]
    if action in ("sidestep", "sidestep_run"):
        fast = "quickly " if action == "sidestep_run" else ""
        return [(f"{fast}steps sideways to the {side}", f"{fast}stepping sideways to the {side}"),
                (f"{fast}sidesteps to the {side}", f"{fast}sidestepping to the {side}"),
                (f"{fast}shuffles to the {side}", f"{fast}shuffling to the {side}"),
                (f"moves sideways to their {side}", f"moving sideways to their {side}")]
    if action == "turn_in_place":
        angle = params["angle"]
        amount = "around" if angle > 150 else ("a quarter turn" if angle < 110 else "partly around")
        return [(f"turns {amount} to the {side}", f"turning {amount} to the {side}"),
                (f"turns to the {side} in place", f"turning to the {side} in place"),
                (f"rotates {side} on the spot", f"rotating {side} on the spot"),
                (f"spins {side} without moving forward", f"spinning {side} without moving forward")]
    if action == "walk_circle":
        shape = "a circle" if params["speed"] * params["frames"] / 20 > 2 * np.pi * params["radius"] * 0.8 else "a curve"
        wide = "wide " if params["radius"] > 2.0 else ("small " if params["radius"] < 1.5 else "")
        return [(f"walks in a {wide}{shape[2:]} to the {side}", f"walking in a {wide}{shape[2:]} to the {side}"),
                (f"walks along {shape} turning {side}", f"walking along {shape} turning {side}"),
                (f"circles around to the {side}", f"circling around to the {side}"),
                (f"walks forward while curving {side}", f"walking forward while curving {side}")]
    if action == "jump_in_place":
        high = "high " if params["height"] > 0.22 else ""
        return [(f"jumps {high}in place", f"jumping {high}in place"), (f"jumps {high}up and down", f"jumping {high}up and down"),
                (f"hops {high}on the spot", f"hopping {high}on the spot"), ("leaps straight up", "leaping straight up")]
    if action == "jump_forward":
        far = "far " if params["distance"] > 0.7 else ""
        return [(f"jumps {far}forward", f"jumping {far}forward"), (f"leaps {far}ahead", f"leaping {far}ahead"),
                ("does a forward jump", "doing a forward jump"), (f"hops {far}forward with both feet", f"hopping {far}forward with both feet")]
    if action == "kick":
        leg = params["leg"]
        return [(f"kicks with the {leg} leg", f"kicking with the {leg} leg"), (f"kicks forward with their {leg} foot", f"kicking forward with their {leg} foot"),
                (f"does a {leg} front kick", f"doing a {leg} front kick")]
    if action == "squat":
        times, noun = {1: ("once", "a squat"), 2: ("twice", "two squats"), 3: ("three times", "three squats")}[params["repetitions"]]
        deep = "deeply " if params["depth"] > 0.3 else ""
        return [(f"squats {deep}{times}", f"squatting {deep}{times}"), (f"crouches down {times}", f"crouching down {times}"),
                (f"bends the knees and squats {times}", f"bending the knees and squatting {times}"), (f"does {noun}", f"doing {noun}")]
    if action == "sit_down_stand_up":
        return [("sits down and stands back up", "sitting down and standing back up"), ("sits on a chair and gets up again", "sitting on a chair and getting up again"),
                ("takes a seat and then rises", "taking a seat and then rising"), ("lowers into a seat and stands up", "lowering into a seat and standing up")]
    if action == "wave":
        hand = _hand(params["hand"], rng)
        return [(f"waves {hand}", f"waving {hand}"), (f"waves hello {hand}", f"waving hello {hand}"),
                ("raises a hand and waves", "raising a hand and waving"), (f"greets someone {hand}", f"greeting someone {hand}")]
    if action == "clap":
        return [("claps with both hands", "clapping with both hands"), ("claps", "clapping"),
                ("applauds", "applauding"), ("claps their hands together", "clapping their hands together")]
    if action == "punch":
        hand = "alternating hands" if params["hand"] == "alternate" else f"the {params['hand']} fist"
        return [(f"punches forward with {hand}", f"punching forward with {hand}"), ("throws punches", "throwing punches"),
                (f"boxes the air with {hand}", f"boxing the air with {hand}"), ("strikes forward", "striking forward")]
    if action == "raise_arms":
        return [("raises both arms", "raising both arms"), ("lifts both arms up", "lifting both arms up"),
                ("puts both hands up in the air", "putting both hands up in the air"), ("raises their arms overhead", "raising their arms overhead")]
    if action == "bow":
        deep = "deeply" if params["depth"] > 0.8 else "slightly"
        return [(f"bows {deep}", f"bowing {deep}"), ("bends forward at the waist", "bending forward at the waist"),
                ("takes a bow", "taking a bow"), (f"leans forward {deep} and straightens up", f"leaning forward {deep} and straightening up")]
    if action == "idle":
        return [("stands still", "standing still"), ("stands in place", "standing in place"),
                ("stands idle, shifting weight", "standing idle, shifting weight"), ("waits without moving", "waiting without moving")]
    raise ValueError(f"no captions for action {action!r}")


def captions(parts: list[tuple[str, dict]], mode: str, rng: np.random.Generator, count: int = 3) -> list[str]:
    """`count` different captions for one action (mode "single"), a sequence or a concurrent pair."""
    results: list[str] = []
    for attempt in range(50 * count):
        subject = str(rng.choice(SUBJECTS))
        options = [verb_phrases(name, params, rng) for name, params in parts]
        chosen = [opt[int(rng.integers(len(opt)))] for opt in options]
        if mode == "single":
            body = chosen[0][0]
        elif mode == "sequence":
            body = str(rng.choice(SEQUENCE_JOINS)).format(a=chosen[0][0], b=chosen[1][0])
        elif mode == "concurrent":
            body = str(rng.choice(CONCURRENT_JOINS)).format(a=chosen[0][0], a_gerund=chosen[0][1],
                                                              b=chosen[1][0], b_gerund=chosen[1][1])
        else:
            raise ValueError(f"unknown composition mode {mode!r}")
        caption = f"{subject} {body}".replace("  ", " ").strip().rstrip(",") + "."
        caption = caption[0].upper() + caption[1:] if attempt % 2 else caption
        if caption.lower() not in {c.lower() for c in results}:
            results.append(caption)
        if len(results) == count:
            break
    return results


# ---------------------------------------------------------------------------------------------
# HumanML3D's text format
# ---------------------------------------------------------------------------------------------

_POS = {
    **{w: "DET" for w in ("a", "an", "the", "their")},
    **{w: "ADP" for w in ("to", "in", "on", "with", "at", "along", "without", "into", "of", "up", "after", "around")},
    **{w: "CCONJ" for w in ("and", "while")},
    **{w: "ADV" for w in ("then", "first", "forward", "backward", "backwards", "quickly", "slowly", "briskly", "hurriedly",
                          "steadily", "leisurely", "unhurriedly", "straight", "ahead", "sideways", "again", "back",
                          "deeply", "slightly", "once", "twice", "still", "together", "overhead", "far", "high", "down")},
    **{w: "ADJ" for w in ("left", "right", "slow", "fast", "normal", "wide", "small", "both", "same", "idle", "front", "quarter")},
    **{w: "PRON" for w in ("someone", "they", "which")},
    **{w: "NUM" for w in ("two", "three")},
}
_LEMMA = {"walks": "walk", "walking": "walk", "runs": "run", "running": "run", "jogs": "jog", "jogging": "jog",
          "sprints": "sprint", "strolls": "stroll", "steps": "step", "stepping": "step", "turns": "turn", "turning": "turn",
          "jumps": "jump", "jumping": "jump", "hops": "hop", "leaps": "leap", "kicks": "kick", "squats": "squat",
          "sits": "sit", "stands": "stand", "standing": "stand", "waves": "wave", "waving": "wave", "claps": "clap",
          "clapping": "clap", "punches": "punch", "raises": "raise", "raising": "raise", "lifts": "lift", "bows": "bow",
          "bends": "bend", "moves": "move", "moving": "move", "takes": "take", "does": "do", "puts": "put",
          "circles": "circle", "rotates": "rotate", "spins": "spin", "shuffles": "shuffle", "sidesteps": "sidestep",
          "crouches": "crouch", "greets": "greet", "throws": "throw", "boxes": "box", "strikes": "strike",
          "applauds": "applaud", "lowers": "lower", "rises": "rise", "gets": "get", "leans": "lean", "waits": "wait",
          "backs": "back", "curving": "curve", "straightens": "straighten"}
_VERBS = set(_LEMMA.values())


def tokenize(caption: str) -> str:
    words = caption.lower().replace(",", " ").replace(".", " ").split()
    tokens = []
    for word in words:
        lemma = _LEMMA.get(word, word)
        pos = _POS.get(word) or ("VERB" if lemma in _VERBS or word.endswith("ing") else "NOUN")
        tokens.append(f"{lemma}/{pos}")
    return " ".join(tokens)


def text_file_lines(caption_list: list[str]) -> str:
    return "".join(f"{caption}#{tokenize(caption)}#0.0#0.0\n" for caption in caption_list)
