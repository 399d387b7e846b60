"""Step-level evaluation of GUI-agent predictions against gold trajectories.

Files
    **Gold** is a JSONL file written by ``m2 export jsonl`` (native trajectories: ``id``,
    ``steps[i].action`` in mobile_use arguments and device pixels, ``steps[i].element``
    bounds, ``width``/``height``) or by ``m2 export androidcontrol`` (episodes: the
    element box of a click is looked up in the step's accessibility tree file, relative to
    the gold file).

    **Predictions** are JSONL, one step a line::

        {"id": "<trajectory or episode id>", "step": 0, "action": {"action": "click", "coordinate": [540, 1200]}}
        {"id": "...", "step": 1, "output": "Thought: ...\\n<tool_call>\\n{...}\\n</tool_call>"}

    ``action`` (mobile_use arguments, or null for "no valid action") or ``output`` (the raw
    model answer, parsed like the InferAgent's).  Coordinates are device pixels unless the
    line has ``"image_size": [w, h]``: the size of the image the model saw (a Qwen2.5-VL
    model answers in smart-resized pixels), mapped to the gold screen.  A step without a
    prediction, or whose action does not parse, counts as wrong.  A line that is not a JSON
    object, lacks ``id``/``step``, names an unknown trajectory or step, or repeats one is
    an error naming the line.

Rule sets (``RULES``; they differ, so every report names its own)
    ``androidcontrol`` — AndroidControl as evaluated for Qwen2.5-VL: a click / long press
    is right inside the gold element's box enlarged 1.2x about its centre, or within a
    normalised L2 distance of 0.04 (x / width, y / height); type and open: case-insensitive
    substring either way; swipe: the direction of the dominant axis (AndroidControl's
    scroll direction is flipped up<->down to a finger direction); system button: the same
    button; wait, terminate: the type alone.
    ``aitw`` — box enlarged 1.4x or L2 <= 0.14; swipes on the main axis's direction; type,
    open: the type alone; a system button is its own action type in AITW (same button).
    ``aitz`` — box enlarged 1.2x (L2 <= 0.14 where the gold has no box); scroll direction
    equal; type, open: substring or Levenshtein ratio > 0.8; same button; wait / terminate by
    type.  Keys (``key``) need the same key name under every rule set.

Numbers
    TP (action-type accuracy) and SR (step success rate), overall and per gold action type,
    and episode success (every step of the trajectory right).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from dataset.formats.androidcontrol import BUTTON_OF, SCROLL_TO_FINGER
from m2core.actions import Action, ActionError, action_from_json, parse_action, swipe_direction
from m2core.agents import Step as AgentStep
from m2core.environment import Observation, element_at
from m2core.errors import UsageError
from m2core.uitree import UITreeError, parse_uiautomator_xml

TYPES = ("click", "long_press", "swipe", "type", "system_button", "wait", "terminate", "open", "key")


class EvalError(UsageError):
    """A file the user must fix; the message names the file and line."""


@dataclass(frozen=True)
class RuleSet:
    name: str
    box_scale: float
    l2: float | None  # normalised distance that also counts (None: box only)
    l2_without_box: float  # distance rule where the gold has no element box
    text: str  # "substring" | "substring_or_levenshtein" | "type_only"
    levenshtein: float = 0.8  # ratio must exceed this (substring_or_levenshtein)


RULES: dict[str, RuleSet] = {
    "androidcontrol": RuleSet("androidcontrol", box_scale=1.2, l2=0.04, l2_without_box=0.04, text="substring"),
    "aitw": RuleSet("aitw", box_scale=1.4, l2=0.14, l2_without_box=0.14, text="type_only"),
    "aitz": RuleSet("aitz", box_scale=1.2, l2=None, l2_without_box=0.14, text="substring_or_levenshtein"),
}
_EPS = 1e-9


@dataclass(frozen=True)
class GoldStep:
    episode: str
    step: int
    action: str  # mobile_use type
    coordinate: tuple[int, int] | None = None
    direction: str | None = None  # finger direction of a swipe
    text: str | None = None
    button: str | None = None
    status: str | None = None
    box: tuple[int, int, int, int] | None = None  # the element the gold action hit
    width: int = 1
    height: int = 1


@dataclass(frozen=True)
class Prediction:
    action: Action | None
    error: str | None = None


# -- matching -------------------------------------------------------------------------
def in_box(point: tuple[float, float], box: Sequence[float], scale: float) -> bool:
    """Whether ``point`` lies in ``box`` (l, t, r, b) enlarged ``scale`` times about its centre (edges count)."""
    left, t, r, b = box
    cx, cy = (left + r) / 2, (t + b) / 2
    hw, hh = (r - left) * scale / 2, (b - t) * scale / 2
    return abs(point[0] - cx) <= hw + _EPS and abs(point[1] - cy) <= hh + _EPS


def l2_normalised(a: Sequence[float], b: Sequence[float], width: int, height: int) -> float:
    """The distance between two points with x divided by ``width`` and y by ``height``."""
    return math.hypot((a[0] - b[0]) / width, (a[1] - b[1]) / height)


def levenshtein_ratio(a: str, b: str) -> float:
    """python-Levenshtein's ``ratio``: 1 - indel distance / (len a + len b) = 2 LCS / (len a + len b)."""
    if not a and not b:
        return 1.0
    prev = [0] * (len(b) + 1)
    for ca in a:
        cur = [0]
        for j, cb in enumerate(b, 1):
            cur.append(prev[j - 1] + 1 if ca == cb else max(prev[j], cur[j - 1]))
        prev = cur
    return 2 * prev[-1] / (len(a) + len(b))


def _norm(s: str | None) -> str:
    return " ".join((s or "").split()).casefold()


def text_matches(gold: str | None, pred: str | None, rules: RuleSet) -> bool:
    """Whether a predicted text matches the gold one under ``rules`` (substring, equal or Levenshtein)."""
    if rules.text == "type_only":
        return True
    g, p = _norm(gold), _norm(pred)
    if g and p and (g in p or p in g):
        return True
    if g == p:
        return True
    return rules.text == "substring_or_levenshtein" and levenshtein_ratio(g, p) > rules.levenshtein + _EPS


def point_matches(gold: GoldStep, point: tuple[int, int], rules: RuleSet) -> bool:
    """Whether a tap point hits the gold element's box (scaled) or lies near enough the gold point."""
    assert gold.coordinate is not None
    if gold.box is not None:
        if in_box(point, gold.box, rules.box_scale):
            return True
        return rules.l2 is not None \
            and l2_normalised(point, gold.coordinate, gold.width, gold.height) <= rules.l2 + _EPS
    return l2_normalised(point, gold.coordinate, gold.width, gold.height) <= rules.l2_without_box + _EPS


def step_matches(gold: GoldStep, pred: Action | None, rules: RuleSet) -> tuple[bool, bool]:
    """(action type right, step right) under ``rules``."""
    if pred is None or pred.action != gold.action:
        return False, False
    kind = gold.action
    if kind in ("click", "long_press"):
        return True, point_matches(gold, pred.coordinate, rules)
    if kind == "swipe":
        return True, swipe_direction(pred) == gold.direction
    if kind in ("type", "open"):
        return True, text_matches(gold.text, pred.text, rules)
    if kind == "key":
        return True, _norm(gold.text) == _norm(pred.text)
    if kind == "system_button":
        return True, pred.button == gold.button
    return True, True  # wait, terminate: the type alone


# -- gold -----------------------------------------------------------------------------
def _gold_native(rec: dict[str, Any]) -> list[GoldStep]:
    out = []
    for i, s in enumerate(rec["steps"]):
        a = action_from_json(s["action"])
        box = s.get("element", {}) or {}
        out.append(GoldStep(
            episode=str(rec["id"]), step=i, action=a.action, coordinate=a.coordinate,
            direction=swipe_direction(a) if a.action == "swipe" else None, text=a.text, button=a.button,
            status=a.status, box=tuple(box["bounds"]) if box.get("bounds") else None,
            width=int(s.get("width") or rec["width"]), height=int(s.get("height") or rec["height"])))
    return out


def _episode_key(rec: dict[str, Any]) -> str:
    """The id predictions name an episode by: m2's trajectory id where the export kept it
    (``m2_id``; AndroidControl's own ``episode_id`` is a number), else the episode id."""
    return str(rec.get("m2_id") or rec["episode_id"])


def _gold_androidcontrol(rec: dict[str, Any], base: Path) -> list[GoldStep]:
    out = []
    trees = rec.get("accessibility_trees") or []
    for i, a in enumerate(rec["actions"]):
        kind = a.get("action_type")
        w, h = int(rec["screenshot_widths"][i]), int(rec["screenshot_heights"][i])
        common = dict(episode=_episode_key(rec), step=i, width=w, height=h)
        if kind in ("click", "long_press"):
            pt = (int(a["x"]), int(a["y"]))
            box = None
            if i < len(trees) and trees[i] and (base / trees[i]).is_file():
                try:
                    els = parse_uiautomator_xml((base / trees[i]).read_bytes())
                except UITreeError:
                    els = ()
                wants = ("clickable",) if kind == "click" else ("long_clickable", "clickable")
                for want in wants:
                    el = element_at(els, *pt, want)
                    if el is not None:
                        box = el.bounds
                        break
            out.append(GoldStep(action=kind, coordinate=pt, box=box, **common))
        elif kind == "scroll":
            out.append(GoldStep(action="swipe", direction=SCROLL_TO_FINGER[a["direction"]], **common))
        elif kind == "input_text":
            out.append(GoldStep(action="type", text=a["text"], **common))
        elif kind == "open_app":
            out.append(GoldStep(action="open", text=a["app_name"], **common))
        elif kind in BUTTON_OF:
            out.append(GoldStep(action="system_button", button=BUTTON_OF[kind], **common))
        elif kind == "key":
            out.append(GoldStep(action="key", text=a["text"], **common))
        elif kind == "wait":
            out.append(GoldStep(action="wait", **common))
        elif kind == "status":
            out.append(GoldStep(action="terminate",
                                status="success" if a.get("goal_status") == "successful" else "failure", **common))
        else:
            raise ValueError(f"unknown AndroidControl action_type {kind!r}")
    return out


def load_gold(path: str | Path) -> dict[str, list[GoldStep]]:
    """Gold steps by trajectory id, from a native or an AndroidControl export file."""
    p = Path(path)
    if not p.is_file():
        raise EvalError(f"gold file {p} does not exist; write one with 'm2 export jsonl OUT' (OUT/<split>.jsonl)")
    out: dict[str, list[GoldStep]] = {}
    with open(p, encoding="utf-8") as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
                if "steps" in rec:
                    steps = _gold_native(rec)
                elif "episode_id" in rec and "actions" in rec:
                    steps = _gold_androidcontrol(rec, p.parent)
                else:
                    raise ValueError("neither a native trajectory (steps) "
                                     "nor an AndroidControl episode (episode_id, actions)")
            except (json.JSONDecodeError, KeyError, TypeError, ValueError, ActionError) as err:
                raise EvalError(f"{p} line {n}: not a gold trajectory: {_why(err)}") from None
            if steps:
                out[steps[0].episode] = steps
            else:
                out[str(rec["id"]) if "id" in rec else _episode_key(rec)] = []
    return out


def _why(err: Exception) -> str:
    if isinstance(err, KeyError):
        return f"missing field {err.args[0]!r}"
    if isinstance(err, json.JSONDecodeError):
        return f"invalid JSON ({err.msg} at column {err.colno})"
    return str(err) or type(err).__name__


# -- predictions ----------------------------------------------------------------------
def load_predictions(path: str | Path, gold: Mapping[str, Sequence[GoldStep]]) -> dict[tuple[str, int], Prediction]:
    """The predictions of a JSON-lines file by (trajectory id, step); EvalError on a bad line."""
    p = Path(path)
    if not p.is_file():
        raise EvalError(f"predictions file {p} does not exist")
    out: dict[tuple[str, int], Prediction] = {}
    with open(p, encoding="utf-8") as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            where = f"{p} line {n}"
            try:
                rec = json.loads(line)
            except json.JSONDecodeError as err:
                raise EvalError(f"{where}: not valid JSON ({err.msg} at column {err.colno}); "
                                "one JSON object per line") from None
            if not isinstance(rec, dict):
                raise EvalError(f"{where}: expected a JSON object with id, step and action (or output), "
                                f"got {type(rec).__name__}")
            for key in ("id", "step"):
                if key not in rec:
                    raise EvalError(f"{where}: missing {key!r}; each line needs id, step and action (or output)")
            tid, step = rec["id"], rec["step"]
            if not isinstance(tid, str):
                raise EvalError(f"{where}: 'id' must be a string (a trajectory id from the gold file)")
            if isinstance(step, bool) or not isinstance(step, int):
                raise EvalError(f"{where}: 'step' must be an integer")
            if tid not in gold:
                raise EvalError(f"{where}: trajectory {tid!r} is not in the gold file")
            if not 0 <= step < len(gold[tid]):
                raise EvalError(f"{where}: trajectory {tid!r} has steps 0..{len(gold[tid]) - 1}, not {step}")
            if (tid, step) in out:
                raise EvalError(f"{where}: a second prediction for {tid!r} step {step}")
            if "action" not in rec and "output" not in rec:
                raise EvalError(f"{where}: needs 'action' (mobile_use arguments or null) "
                                "or 'output' (the model's answer)")
            action = rec.get("action")
            if action is not None and not isinstance(action, dict):
                raise EvalError(f"{where}: 'action' must be a JSON object of mobile_use arguments, or null")
            if "output" in rec and not isinstance(rec["output"], str):
                raise EvalError(f"{where}: 'output' must be a string")
            size = rec.get("image_size")
            if size is not None and not (isinstance(size, list) and len(size) == 2
                                         and all(isinstance(v, (int, float)) and v > 0 for v in size)):
                raise EvalError(f"{where}: 'image_size' must be [width, height] in pixels")
            out[(tid, step)] = _prediction(action if "action" in rec else rec["output"], size, gold[tid][step])
    return out


def _prediction(source: Any, size: Sequence[float] | None, gold: GoldStep) -> Prediction:
    if source is None:
        return Prediction(None, "no action")
    try:
        a = parse_action(source)
    except ActionError as err:
        return Prediction(None, str(err))
    if size is not None and a.coordinate is not None:
        a = a.scaled(gold.width / size[0], gold.height / size[1])
    return Prediction(a)


# -- scoring --------------------------------------------------------------------------
@dataclass
class _Tally:
    steps: int = 0
    type_right: int = 0
    step_right: int = 0

    def add(self, t: bool, s: bool) -> None:
        self.steps += 1
        self.type_right += t
        self.step_right += s

    def to_dict(self) -> dict[str, Any]:
        return {"steps": self.steps, "type_accuracy": _ratio(self.type_right, self.steps),
                "step_success": _ratio(self.step_right, self.steps)}


def _ratio(a: int, b: int) -> float | None:
    return round(a / b, 6) if b else None


@dataclass
class Report:
    rules: str
    steps: int
    episodes: int
    type_accuracy: float | None
    step_success: float | None
    episode_success: float | None
    missing: int
    invalid: int
    per_type: dict[str, dict[str, Any]] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The report's fields as a dict."""
        return dict(self.__dict__)


def score(gold: Mapping[str, Sequence[GoldStep]], preds: Mapping[tuple[str, int], Prediction],
          rules: str | RuleSet = "androidcontrol") -> Report:
    """Score the predictions against the gold steps: type accuracy, step success, episode success."""
    rs = RULES[rules] if isinstance(rules, str) else rules
    total, per = _Tally(), {}
    episodes_right = missing = invalid = 0
    for tid in sorted(gold):
        ok_all = True
        for g in gold[tid]:
            p = preds.get((tid, g.step))
            if p is None:
                missing += 1
            elif p.action is None:
                invalid += 1
            t, s = step_matches(g, p.action if p else None, rs)
            total.add(t, s)
            per.setdefault(g.action, _Tally()).add(t, s)
            ok_all &= s
        episodes_right += ok_all
    order = {k: i for i, k in enumerate(TYPES)}
    return Report(rules=rs.name, steps=total.steps, episodes=len(gold),
                  type_accuracy=_ratio(total.type_right, total.steps),
                  step_success=_ratio(total.step_right, total.steps),
                  episode_success=_ratio(episodes_right, len(gold)), missing=missing, invalid=invalid,
                  per_type={k: per[k].to_dict() for k in sorted(per, key=lambda k: order.get(k, 99))})


def evaluate(predictions: str | Path, gold: str | Path, rules: str = "androidcontrol") -> Report:
    """Score a predictions file against a gold export file under the named rule set."""
    if rules not in RULES:
        raise EvalError(f"unknown rule set {rules!r}; choose one of {', '.join(RULES)}")
    g = load_gold(gold)
    return score(g, load_predictions(predictions, g), rules)


# -- predictions of an agent ------------------------------------------------------------
def predict(agent: Any, data_file: str | Path, out: str | Path) -> int:
    """Ask ``agent`` (an InferAgent) for each step of a native export file, the gold history
    before it as context; write the predictions (its top proposal per step).  Returns the count."""
    data = Path(data_file)
    base = data.parent

    def observation(s: dict[str, Any]) -> Observation:
        ui = parse_uiautomator_xml((base / s["ui"]).read_bytes()) if s.get("ui") else ()
        fmt = "jpeg" if s["screenshot"].endswith((".jpg", ".jpeg")) else "png"
        return Observation(width=int(s["width"]), height=int(s["height"]), elements=ui,
                           foreground_app=s.get("foreground_app") or "",
                           screenshot=(base / s["screenshot"]).read_bytes(),
                           image_format=fmt)

    n = 0
    tmp = Path(str(out) + ".tmp")
    with open(data, encoding="utf-8") as f, open(tmp, "w", encoding="utf-8") as w:
        for lineno, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
                steps = rec["steps"]
            except (json.JSONDecodeError, KeyError, TypeError):
                raise EvalError(f"{data} line {lineno}: not a native trajectory "
                                "(m2 export jsonl writes them)") from None
            history: list[AgentStep] = []
            for i, s in enumerate(steps):
                obs = observation(s)
                cand = agent.propose(rec["intent"], obs, history, [])
                w.write(json.dumps({"id": rec["id"], "step": i,
                                    "action": cand.action.to_args() if cand.action is not None else None,
                                    "raw": cand.raw, "error": cand.error}, ensure_ascii=False) + "\n")
                n += 1
                history.append(AgentStep(action=action_from_json(s["action"]), description=s.get("description") or "",
                                         observation=obs))
    tmp.replace(out)
    return n


def format_report(r: Report) -> str:
    """The report as text: the counts, a row per action type, the overall row, episode success."""
    def pct(v: float | None) -> str:
        return "-" if v is None else f"{100 * v:.1f}"

    lines = [f"rules: {r.rules}    {r.episodes} trajectories, {r.steps} steps "
             f"({r.missing} without a prediction, {r.invalid} unparsable)",
             f"{'action type':<14} {'steps':>6} {'TP %':>6} {'SR %':>6}"]
    for k, v in r.per_type.items():
        lines.append(f"{k:<14} {v['steps']:>6} {pct(v['type_accuracy']):>6} {pct(v['step_success']):>6}")
    lines.append(f"{'overall':<14} {r.steps:>6} {pct(r.type_accuracy):>6} {pct(r.step_success):>6}")
    lines.append(f"episode success: {pct(r.episode_success)} %")
    return "\n".join(lines)


__all__ = ["EvalError", "GoldStep", "Prediction", "RULES", "Report", "RuleSet", "TYPES", "evaluate", "format_report",
           "in_box", "l2_normalised", "levenshtein_ratio", "load_gold", "load_predictions", "predict", "score",
           "step_matches", "text_matches"]
