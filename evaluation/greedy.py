"""Greedy episodes: the InferAgent's top proposal at every step, until the JudgeAgent says
the episode is over; the virtual phone's ground-truth check says whether the task was really
done.  Measures agents without the search (``bench/offline_greedy.py``)."""

from __future__ import annotations

from typing import Any, Callable

from m2core.agents import Step


def run_episode(phone, task, infer, judge, max_steps: int, log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """One greedy episode of ``task`` on ``phone``: its steps, the judge's last verdict and the
    ground truth; ``log`` (if given) hears each step."""
    say = log or (lambda _line: None)
    obs = phone.reset(task)
    history: list[Step] = []
    verdict = "intermediate"
    for _ in range(max_steps):
        out = judge.outcome(task.intent, obs, history)
        if out.status != "intermediate":
            verdict = out.status
            say(f"    judge: {out.status}: {out.rationale}")
            break
        cand = infer.propose(task.intent, obs, history, [])
        say(f"    {len(history)}: [{obs.foreground_app}] {cand.description or cand.error}")
        if cand.action is None:
            break
        if cand.action.action == "terminate":
            verdict = "terminated-" + (cand.action.status or "")
            break
        res = phone.execute(cand.action)
        if not res.ok:
            say(f"       error: {res.error}")
        history.append(Step(cand.action, cand.description, observation=obs))
        obs = phone.observe()
    else:
        out = judge.outcome(task.intent, obs, history)
        verdict = out.status
    return {"task": task.task_id, "length": task.length, "steps": len(history), "judge": verdict,
            "success": bool(phone.check(task))}


__all__ = ["run_episode"]
