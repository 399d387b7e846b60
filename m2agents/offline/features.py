"""Features and weights of the offline agents' scorers: the one place their numbers live.

The InferAgent (and the OrchestraAgent, which ranks with it) scores each option a screen
affords with a linear model over :data:`FEATURES`; the JudgeAgent's process logit is a
linear model over :data:`JUDGE_FEATURES`.  :data:`WEIGHTS` / :data:`JUDGE_WEIGHTS` are the
shipped defaults; ``trainer.scorers`` learns them (``warm_start``: on the reference
solutions of the virtual phone's templates) and writes ``weights.json`` beside this
module, which the defaults are read from when present.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

FEATURES: tuple[str, ...] = (
    # one-hot action kind (acts as a per-kind bias)
    "is_click",
    "is_long_press",
    "is_type",
    "is_enter",
    "is_scroll",
    "is_back",
    "is_home",
    "is_wait",
    "is_open",
    "is_done",
    "is_give_up",
    # what the option targets, against the intent
    "sim",  # cosine(intent, target text)
    "sim_gap",  # sim minus the best sim on this screen (<= 0)
    "overlap",  # fraction of the target's words found in the intent
    "value",  # the target shows one of the intent's values (a name, a number, a quoted text)
    "field_fit",  # type / focus: how well the best unused value fits the field
    "field_done",  # click a field whose content is already an intent value
    "pending",  # click elsewhere while the focused field still waits for a value that fits it
    "clear",  # clear a field that holds text the intent does not ask for
    "submit",  # a submit-like button (Save, Send, OK) once the intent's values are entered
    "early_submit",  # the same button while some of the intent's texts (not names) are not entered (share missing)
    "toggle",  # a switch the intent asks to flip, in the wrong state
    "toggle_ok",  # a switch already in the state the intent asks for
    "long_press_cue",  # the intent says delete / remove / pin / long press
    "sponsored",  # an advertisement (a distractor)
    "item",  # a row whose inner texts hold an intent value (the email with that subject)
    "nav_up",  # the app's own Back ("Navigate up")
    "dismiss",  # Cancel / No / Close: dismisses what is open
    "choice",  # an unselected option in a row of choices that the intent names (Walk, XL)
    "off_choice",  # an option of a row of choices the intent names another one of (Drive, when it says walk)
    "slot_fit",  # a control named like the kind of an intent value not shown yet ("Time" for 10:30)
    "append",  # type into a field that holds text already (typing appends to it)
    # a control that starts something new (Compose, New event), for an intent that makes something, no form open yet
    "creates",
    "confirm",  # the label the last step tapped, offered again on the screen it led to (a confirmation)
    # a stepper (Increase / Decrease) next to a count: +1 toward the intent's number, -1 away from it or past it
    "step",
    "destroys",  # a control that deletes or removes something, for an intent that asks to delete nothing
    # what the path did
    "visited",  # this target was acted on earlier in the path
    "loop",  # doing this again from a screen the path has already been on
    "nowhere",  # the same action as the previous step, which did not change the screen
    # the screen as a whole
    "loading",  # the screen shows a loading indicator (wait)
    "lost",  # 1 - best match of anything on screen to the intent (back)
    "unseen",  # scroll: wanted values / words are not visible yet
    "scrolled",  # scroll: how many times the path already scrolled this way
    "done",  # the judge's confidence that the intent is achieved (terminate)
    "filled",  # enter: the focused field holds an intent value
    "app_named",  # open: the intent names an app that no icon on this screen shows
    "app_hint",  # a launcher icon of the app this kind of intent belongs in (email → Mail)
    "home_screen",  # the screen is the launcher
    "depth",  # steps in the path so far / 10
)

HAND_WEIGHTS: dict[str, float] = {  # the starting point of learning
    "is_click": 0.0,
    "is_long_press": -0.9,
    "is_type": 0.2,
    "is_enter": -0.4,
    "is_scroll": -0.15,
    "is_back": -0.55,
    "is_home": -1.2,
    "is_wait": -1.5,
    "is_open": -1.0,
    "is_done": -1.4,
    "is_give_up": -2.5,
    "sim": 1.0,
    "sim_gap": 0.6,
    "overlap": 0.6,
    "value": 0.8,
    "field_fit": 1.3,
    "field_done": -0.8,
    "pending": -0.8,
    "clear": 1.4,
    "submit": 0.7,
    "early_submit": -1.5,
    "toggle": 0.9,
    "toggle_ok": -0.8,
    "long_press_cue": 1.0,
    "sponsored": -1.0,
    "item": 0.8,
    "nav_up": -0.6,
    "dismiss": -0.6,
    "choice": 1.0,
    "off_choice": -1.0,
    "slot_fit": 0.8,
    "append": -0.8,
    "confirm": 1.0,
    "creates": 1.0,
    "visited": -0.35,
    "loop": -1.2,
    "nowhere": -2.0,
    "loading": 3.0,
    "lost": 0.55,
    "unseen": 1.0,
    "scrolled": -0.2,
    "done": 2.6,
    "filled": 0.9,
    "app_named": 1.6,
    "app_hint": 0.9,
    "home_screen": 0.0,
    "step": 2.0,
    "destroys": -1.5,
    "depth": 0.0,
}

# The process model's logit_valid is a weighted sum of these (logit_invalid = 0).
JUDGE_FEATURES: tuple[str, ...] = (
    "bias",
    "relevance",  # best cosine of an element on screen with the intent
    "screen_sim",  # cosine of the whole screen text with the intent
    "coverage",  # fraction of the intent's values / key words visible or typed
    "progress",  # the path's step descriptions against the intent
    "wrong_typed",  # texts typed that are not in the intent
    "error",  # the screen shows an error
    "loop",  # the path revisits a screen
    "nowhere",  # the last step did not change the screen
    "depth",  # steps / 10
    "advance",  # share of the intent's values that the last step made appear (shown or entered)
    "right_app",  # the app in front is the one the intent names or belongs in
    "wrong_app",  # another app than the one the intent belongs in (not the home screen)
    "ad",  # the last step tapped an advertisement
    "entry",  # a field on screen fits a value of the intent that is not entered yet (a search box, a form)
    "policy",  # how likely the action scorer found the last step on the screen it was taken on (0..1)
    "misfit",  # a field holds text the intent cannot want there (two values run together, a value in the wrong field)
    # what the last step changed, against the intent (a right step brings the intent closer)
    "gain",  # relevance now minus relevance on the screen the step was taken on
    "new_sim",  # best cosine with the intent of the lines the last step made appear
    "lost_values",  # share of the intent's values shown before the last step and gone now
    "policy_top",  # the last step was the action scorer's first choice where it was taken
    "lookahead",  # tanh of the action scorer's best option here minus its best where the step was taken
    "ahead",  # tanh of the action scorer's best option on this screen (a screen that affords a fitting next step)
    "back_step",  # the last step went back (Back, Navigate up)
    # the last step submitted (Send, Save, Enter) while some of the intent's texts (not names) were not entered
    "premature",
    "loading",  # the screen shows a loading indicator (the last step started something)
    # the last step tapped a list row that shows none of the intent's values, for an intent that names a name
    "off_item",
    # the last step opened the page of a thing the intent names and asks for what it says ("the item on my note")
    "read",
)
HAND_JUDGE_WEIGHTS: dict[str, float] = {
    "bias": -2.2,
    "relevance": 2.2,
    "screen_sim": 1.5,
    "coverage": 1.6,
    "progress": 0.8,
    "wrong_typed": -2.0,
    "error": -1.5,
    "loop": -2.0,
    "nowhere": -3.0,
    "depth": -0.3,
    "advance": 2.0,
    "right_app": 0.8,
    "wrong_app": -1.5,
    "ad": -2.5,
    "entry": 1.2,
    "policy": 2.0,
    "misfit": -3.0,
    "gain": 0.0,
    "new_sim": 0.0,
    "lost_values": 0.0,
    "policy_top": 0.0,
    "lookahead": 0.0,
    "ahead": 0.0,
    "back_step": 0.0,
    "premature": -1.5,
    "loading": 1.0,
    "off_item": -0.5,
    "read": 1.5,
}

# The shipped weights: learned on the reference solutions of the virtual phone's task templates
# (``python -m trainer.scorers warm-start``); the hand-set ones where no learned file is present.
LEARNED = Path(__file__).with_name("weights.json")


def _stored(kind: str, names: Sequence[str]) -> dict | None:
    """The learned entry of ``kind``, if it was learned on these features or on a part of them
    (features added since keep their hand weights, and the hidden layer does not read them);
    None when a feature it was learned on is gone (then all are hand-set)."""
    try:
        data = json.loads(LEARNED.read_text(encoding="utf-8"))[kind]
    except (FileNotFoundError, KeyError):
        return None
    return data if set(data["features"]) <= set(names) else None


def _learned(kind: str, names: Sequence[str], hand: dict[str, float]) -> dict[str, float]:
    data = _stored(kind, names)
    if data is None:
        return dict(hand)
    learned = {n: float(w) for n, w in zip(data["features"], data["weights"])}
    return {n: learned.get(n, hand.get(n, 0.0)) for n in names}


WEIGHTS: dict[str, float] = _learned("infer", FEATURES, HAND_WEIGHTS)
JUDGE_WEIGHTS: dict[str, float] = _learned("judge", JUDGE_FEATURES, HAND_JUDGE_WEIGHTS)


def _learned_hidden(kind: str, names: Sequence[str]) -> dict[str, list] | None:
    """The hidden layer learned beside the linear weights (None: a linear scorer), its input
    columns laid out as ``names`` (zero for a feature added since it was learned)."""
    data = _stored(kind, names)
    hidden = data.get("hidden") if data is not None else None
    if hidden is None or list(data["features"]) == list(names):
        return hidden
    col = {n: i for i, n in enumerate(data["features"])}
    w1 = [[row[col[n]] if n in col else 0.0 for n in names] for row in hidden["w1"]]
    return {**hidden, "w1": w1}


# The learned hidden layers: ``{"w1": H x F, "b1": H, "w2": H, "b2": float}`` (None: linear).
HIDDEN: dict[str, list] | None = _learned_hidden("infer", FEATURES)
JUDGE_HIDDEN: dict[str, list] | None = _learned_hidden("judge", JUDGE_FEATURES)

# A scorer maps an (n, len(FEATURES)) float32 matrix to n scores.
Scorer = Callable[[np.ndarray], np.ndarray]


def row_sums(x: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``x @ w`` (w a vector or, broadcast, a matrix), each product summed on its own.

    Not BLAS: a BLAS product rounds a row by where it falls in the batch (its kernels take rows
    in blocks, the last ones apart), and each CPU blocks them its own way, so two options with
    the same features scored ~1e-7 apart on one processor and alike on another — and a tie
    that the agent's rule breaks (a seeded jitter, the earliest option) was broken by the CPU
    instead.  Summed on its own, a row scores the same in any batch, alone or not."""
    return (x * w).sum(axis=-1)


class LinearScorer:
    """``features @ weights``: the default, hand-tuned scorer."""

    def __init__(self, weights: dict[str, float] | None = None, names: Sequence[str] = FEATURES):
        weights = WEIGHTS if weights is None else weights
        unknown = set(weights) - set(names)
        if unknown:
            raise ValueError(f"unknown feature(s) in weights: {', '.join(sorted(unknown))}")
        self.names = tuple(names)
        self.weights = np.array([weights.get(n, 0.0) for n in self.names], dtype=np.float32)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return row_sums(np.asarray(x, dtype=np.float32), self.weights)

    def to_torch(self):
        """An ``nn.Linear(len(FEATURES), 1)`` initialised with these weights (for fine-tuning)."""
        import torch

        layer = torch.nn.Linear(len(self.names), 1, bias=False)
        with torch.no_grad():
            layer.weight.copy_(torch.from_numpy(self.weights)[None, :])
        return layer


class ResidualScorer(LinearScorer):
    """``features @ weights + bound · tanh((w2 · relu(W1 @ features + b1) + b2) / bound)``: the
    linear scorer plus one small hidden layer, its share bounded, that learns what the features
    mean together (a value shown *and* a field focused; a submit *while* the form is incomplete).
    Without a hidden layer it is the linear scorer.  Pure numpy at inference: no torch in the
    search's inner loop."""

    def __init__(self, weights: dict[str, float] | None = None, hidden: dict[str, list] | None = None,
                 names: Sequence[str] = FEATURES):
        super().__init__(weights, names)
        self.hidden = hidden
        if hidden is not None:
            self.w1 = np.asarray(hidden["w1"], dtype=np.float32)
            self.b1 = np.asarray(hidden["b1"], dtype=np.float32)
            self.w2 = np.asarray(hidden["w2"], dtype=np.float32).reshape(-1)
            self.b2 = np.float32(hidden["b2"])
            self.bound = np.float32(hidden.get("bound", RESIDUAL_BOUND))
            if self.w1.shape != (self.b1.shape[0], len(self.names)) or self.w2.shape != self.b1.shape:
                raise ValueError(f"hidden layer of shape {self.w1.shape} does not fit {len(self.names)} features")

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float32)
        out = row_sums(x, self.weights)
        if self.hidden is not None:
            h = row_sums(np.maximum(row_sums(x[..., None, :], self.w1) + self.b1, 0.0), self.w2) + self.b2
            out = out + self.bound * np.tanh(h / self.bound)
        return out

    def to_torch(self):
        """A :func:`residual_module` holding these weights (for fine-tuning)."""
        import torch

        if self.hidden is None:
            return super().to_torch()
        module = residual_module(len(self.names), self.b1.shape[0], float(self.bound))
        with torch.no_grad():
            module.linear.weight.copy_(torch.from_numpy(self.weights)[None, :])
            module.hidden.weight.copy_(torch.from_numpy(self.w1))
            module.hidden.bias.copy_(torch.from_numpy(self.b1))
            module.out.weight.copy_(torch.from_numpy(self.w2)[None, :])
            module.out.bias.fill_(float(self.b2))
        return module


# The residual's reach: it moves a score by less than this either way, so it reorders options
# the linear scorer finds close and never overturns a clear linear verdict (off the training
# data, an unbounded hidden layer extrapolates: a scroll outscored the button the intent names)
RESIDUAL_BOUND = 2.0


def residual_module(n_features: int, hidden: int, bound: float = RESIDUAL_BOUND):
    """The torch module a :class:`ResidualScorer` is trained as:
    ``linear(x) + bound * tanh(out(relu(hidden(x))) / bound)``, the residual starting at zero
    (so training starts from the linear scorer it is given)."""
    import torch

    class Residual(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.linear = torch.nn.Linear(n_features, 1, bias=False)
            self.hidden = torch.nn.Linear(n_features, hidden)
            self.out = torch.nn.Linear(hidden, 1)
            self.bound = bound
            torch.nn.init.zeros_(self.out.weight)
            torch.nn.init.zeros_(self.out.bias)

        def residual(self, x):
            return self.bound * torch.tanh(self.out(torch.relu(self.hidden(x))) / self.bound)

        def forward(self, x):
            return self.linear(x) + self.residual(x)

    return Residual()


def hidden_of(module) -> dict[str, list] | None:
    """The hidden layer of a trained :func:`residual_module` as :data:`HIDDEN` stores it (None: linear)."""
    if not hasattr(module, "hidden"):
        return None
    return {"w1": [[round(float(v), 6) for v in row] for row in module.hidden.weight.detach().tolist()],
            "b1": [round(float(v), 6) for v in module.hidden.bias.detach().tolist()],
            "w2": [round(float(v), 6) for v in module.out.weight.detach().reshape(-1).tolist()],
            "b2": round(float(module.out.bias.detach().reshape(-1)[0]), 6), "bound": float(module.bound)}


def default_scorer() -> ResidualScorer:
    """The shipped action scorer: the learned weights and hidden layer of ``weights.json``."""
    return ResidualScorer(WEIGHTS, HIDDEN)


class TorchScorer:
    """Wrap a trained ``torch.nn.Module`` (features → one score per row) as a :data:`Scorer`."""

    def __init__(self, module):
        self.module = module.eval()

    def __call__(self, x: np.ndarray) -> np.ndarray:
        import torch

        with torch.inference_mode():
            out = self.module(torch.as_tensor(np.asarray(x, dtype=np.float32)))
        return out.reshape(-1).cpu().numpy().astype(np.float32)
