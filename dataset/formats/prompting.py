"""The InferAgent's prompt and answer for one step, exactly as the miner asks it.

The system prompt, the user text and the coordinate space are those of
:func:`m2agents.qwen.infer_request` (``m2core/prompts/infer_system.txt``,
``infer_user.txt``, ``mobile_use_tool.txt``): the screen is the smart-resized image the
model sees (:func:`m2agents.qwen.model_size` of the device size within the model's
``min_pixels``/``max_pixels``), the history is "Step 1: {...}; ..." in model pixels, and the
only image is the current screenshot, placed before the text.  The answer is what the
prompt asks for: a ``Thought:`` line (the candidate's; where it recorded none, one written
from the intent and the step, so that every target answers as the prompt asks), an
``Action:`` line (the action's description) and one ``<tool_call>`` in model pixels.

Train with the same image limits you export with (``--max-pixels``; LLaMA-Factory's
``image_max_pixels``, ms-swift's ``MAX_PIXELS``, the processor's ``max_pixels`` in TRL).
"""

from __future__ import annotations

import functools
from typing import Any, Sequence

from m2agents import qwen
from m2core import prompts
from m2core.actions import MAX_PIXELS, MIN_PIXELS, Action, to_model
from m2core.agents import Step as AgentStep
from m2core.environment import Observation

IMAGE_TAG = "<image>"  # LLaMA-Factory's and ms-swift's image placeholder


@functools.lru_cache(maxsize=64)
def system_prompt(model_w: int, model_h: int) -> str:
    """The InferAgent's system prompt for a model image of ``model_w`` × ``model_h``."""
    return qwen.system_prompt(model_w, model_h)


@functools.lru_cache(maxsize=64)
def model_size(width: int, height: int, min_pixels: int, max_pixels: int) -> tuple[int, int]:
    """The size the model sees a ``width`` × ``height`` screen at within the pixel bounds."""
    return qwen.model_size(width, height, min_pixels, max_pixels)


def _pixels(opts: Any) -> tuple[int, int]:
    return (opts.min_pixels or MIN_PIXELS, opts.max_pixels or MAX_PIXELS)


def _screen_only(width: int, height: int) -> Observation:
    return Observation(width=width, height=height, elements=(), foreground_app="", screenshot=b"")


@functools.lru_cache(maxsize=65536)
def _step_text(k: int, action: Action, time: str, description: str, width: int, height: int, lo: int, hi: int) -> str:
    """"Step k: {...}; " exactly as :func:`m2agents.qwen.history_text` writes it (``time``: the
    action's time as text, in the key: 0.0 and -0.0 make equal actions but not the same JSON)."""
    screen = _screen_only(width, height)
    one = qwen.history_text([AgentStep(action=action, description=description, observation=screen)], screen, lo, hi)
    assert one.startswith("Step 1: ")
    return f"Step {k}: " + one[len("Step 1: "):]


def history(steps: Sequence[Any], opts: Any) -> str:
    """The "Task progress" text for the steps before the current one (model pixels)."""
    lo, hi = _pixels(opts)
    return "".join(_step_text(k, s.action, repr(s.action.time), s.description, s.screen.width, s.screen.height,
                              lo, hi) for k, s in enumerate(steps, 1))


def user_text(intent: str, steps_before: Sequence[Any], opts: Any) -> str:
    """The InferAgent's user prompt: the intent and the steps before, without earlier candidates."""
    return prompts.load("infer_user").render(intent=intent, history=history(steps_before, opts), previous="")


def tool_call(action: Action, width: int, height: int, opts: Any) -> str:
    """The action as the model writes it, its coordinates mapped into the model's image."""
    lo, hi = _pixels(opts)
    a = to_model(action, (width, height), model_size(width, height, lo, hi))
    return a.to_tool_call()


def written_thought(intent: str, description: str, closing: bool = False) -> str:
    """The Thought line of a step whose candidate recorded none (a recycled step, the closing
    terminate, a backend that gives no reasoning): the intent and the step, in words, so that
    every target answers the prompt's "Thought: ..." as the prompt asks."""
    goal = " ".join(intent.split()).rstrip(".")
    if closing:
        return f'The screen shows that "{goal}" is done, so the task is complete.'
    step = " ".join(description.split()).rstrip(".")
    return f'To get on with "{goal}", the next step is to {step}.'


def answer(action: Action, description: str, thought: str, width: int, height: int, opts: Any,
           intent: str = "", closing: bool = False) -> str:
    """The InferAgent's answer: ``Thought:`` (the candidate's, or one written from the intent and
    the step: :func:`written_thought`), ``Action:`` (the description) and the tool call."""
    desc = " ".join((description.strip() or action.describe()).split())
    said = " ".join(thought.split()) or written_thought(intent, desc, closing)
    return "\n".join(["Thought: " + said, "Action: " + desc, tool_call(action, width, height, opts)])


def step_prompt(traj: Any, i: int, opts: Any) -> tuple[str, str, str]:
    """(system, user text without the image, assistant answer) for step ``i`` of ``traj``."""
    step = traj.steps[i]
    lo, hi = _pixels(opts)
    mw, mh = model_size(step.screen.width, step.screen.height, lo, hi)
    system = system_prompt(mw, mh)
    user = user_text(traj.intent, traj.steps[:i], opts)
    return system, user, answer(step.action, step.description, step.thought, step.screen.width, step.screen.height,
                                opts, traj.intent, step.closing)


def branch_answer(branch: Any, screen: Any, opts: Any, intent: str = "") -> str:
    """A wrong branch as the InferAgent would have answered it (its raw text if it did not parse)."""
    if branch.action is None:
        return branch.raw
    return answer(branch.action, branch.description, branch.thought, screen.width, screen.height, opts, intent)


def process_prompt(intent: str, steps: Sequence[Any], opts: Any) -> tuple[str, str]:
    """(system, user text) of the JudgeAgent's process model after ``steps`` (``process.txt``)."""
    return qwen.DEFAULT_SYSTEM, prompts.load("process").render(intent=intent, history=history(steps, opts))


__all__ = ["IMAGE_TAG", "answer", "branch_answer", "history", "model_size", "process_prompt", "step_prompt",
           "system_prompt", "tool_call", "user_text", "written_thought"]
