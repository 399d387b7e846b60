"""m2 eval steps / run / quality on a mined store's export."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from m2.cli import cli


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture(scope="module")
def gold(mined, tmp_path_factory):
    out = tmp_path_factory.mktemp("gold") / "export"
    r = run("export", "jsonl", out, "--store", mined)
    assert r.exit_code == 0, r.output
    return out / "data.jsonl"


def lines(path):
    return [json.loads(x) for x in path.read_text().splitlines()]


def test_gold_predicted_perfectly_scores_one(gold, tmp_path):
    preds = tmp_path / "p.jsonl"
    rows = []
    for t in lines(gold):
        for i, s in enumerate(t["steps"]):
            rows.append({"id": t["id"], "step": i, "action": s["action"]})
    preds.write_text("".join(json.dumps(r) + "\n" for r in rows))
    r = run("eval", "steps", preds, gold, "--json")
    assert r.exit_code == 0, r.output
    rep = json.loads(r.output)
    assert rep["rules"] == "androidcontrol" and rep["steps"] == len(rows)
    assert rep["type_accuracy"] == rep["step_success"] == rep["episode_success"] == 1.0
    assert rep["per_type"]["terminate"]["steps"] == len(lines(gold))


def test_wrong_and_missing_predictions_count_against(gold, tmp_path):
    trajs = lines(gold)
    t = trajs[0]
    preds = tmp_path / "p.jsonl"
    # step 0 right (as raw model output), step 1 the wrong type, the rest missing
    rows = [{"id": t["id"], "step": 0, "output": "Thought: go\n<tool_call>\n" + json.dumps(
        {"name": "mobile_use", "arguments": t["steps"][0]["action"]}) + "\n</tool_call>"},
            {"id": t["id"], "step": 1, "action": {"action": "wait", "time": 1}}]
    preds.write_text("".join(json.dumps(r) + "\n" for r in rows))
    rep = json.loads(run("eval", "steps", preds, gold, "--json").output)
    total = sum(len(x["steps"]) for x in trajs)
    assert rep["steps"] == total and rep["missing"] == total - 2
    assert rep["step_success"] == pytest.approx(round(1 / total, 6))
    assert rep["episode_success"] == 0.0


def test_image_size_maps_model_pixels_to_the_screen(gold, tmp_path):
    t = next(t for t in lines(gold) if t["steps"][0]["action"]["action"] == "click")
    x, y = t["steps"][0]["action"]["coordinate"]
    preds = tmp_path / "p.jsonl"
    # the model saw a half-size image and answered in its pixels
    preds.write_text(json.dumps({"id": t["id"], "step": 0, "image_size": [540, 1200],
                                 "action": {"action": "click", "coordinate": [x // 2, y // 2]}}) + "\n")
    rep = json.loads(run("eval", "steps", preds, gold, "--json").output)
    assert rep["per_type"]["click"]["step_success"] > 0


@pytest.mark.parametrize("line,message", [
    ("{not json", "not valid JSON"),
    ("[1, 2]", "expected a JSON object"),
    ('{"step": 0, "action": null}', "missing 'id'"),
    ('{"id": "nope", "step": 0, "action": null}', "trajectory 'nope' is not in the gold file"),
    ('{"id": "ID", "step": 99, "action": null}', "trajectory 'ID' has steps 0.."),
    ('{"id": "ID", "step": 0, "action": null}', "a second prediction"),
    ('{"id": "ID", "step": 1, "action": "click"}', "'action' must be a JSON object"),
    ('{"id": "ID", "step": 1}', "needs 'action'"),
])
def test_a_bad_predictions_file_gives_one_line_naming_the_line(gold, tmp_path, line, message):
    tid = lines(gold)[0]["id"]
    preds = tmp_path / "p.jsonl"
    preds.write_text(json.dumps({"id": tid, "step": 0, "action": None}) + "\n" + line.replace("ID", tid) + "\n")
    r = run("eval", "steps", preds, gold)
    assert r.exit_code == 1, r.output
    assert len(r.output.strip().splitlines()) == 1 and f"{preds} line 2: " in r.output
    assert message.replace("ID", tid) in r.output


def test_unknown_gold_and_rules_are_one_line(gold, tmp_path):
    r = run("eval", "steps", gold, tmp_path / "missing.jsonl")
    assert r.exit_code == 1 and "does not exist" in r.output and len(r.output.strip().splitlines()) == 1


def test_eval_run_offline_then_steps(mined, tmp_path):
    data = tmp_path / "export"
    assert run("export", "jsonl", data, "--store", mined, "--split", "train=0.5,test=0.5", "--split-by",
               "trajectory").exit_code == 0
    split = "test" if (data / "test.jsonl").exists() else "train"
    preds = tmp_path / "pred.jsonl"
    r = run("eval", "run", "--backend", "offline", "--data", data, "--split", split, "--out", preds)
    assert r.exit_code == 0, r.output
    gold = data / f"{split}.jsonl"
    n_steps = sum(len(t["steps"]) for t in lines(gold))
    got = lines(preds)
    assert len(got) == n_steps and all(p["action"] is None or "action" in p["action"] for p in got)
    rep = json.loads(run("eval", "steps", preds, gold, "--json").output)
    assert rep["missing"] == 0 and rep["steps"] == n_steps
    # the offline agent mined these very trajectories, so its top proposal reproduces some of
    # their clicks (not all: the search also executed lower-ranked siblings); a predictor
    # whose coordinates were mapped wrongly, or that read the wrong screen, would score 0
    assert rep["per_type"]["click"]["step_success"] > 0.0
    r = run("eval", "run", "--data", data, "--split", "nope", "--out", preds)
    assert r.exit_code == 1 and "no split 'nope'" in r.output


def test_quality_agrees_with_a_direct_computation(mined):
    from environments.phone import VirtualPhone
    from m2core.actions import action_from_json
    from m2core.environment import Task
    from m2store import Store

    r = run("eval", "quality", "--store", mined, "--json")
    assert r.exit_code == 0, r.output
    rep = json.loads(r.output)
    with Store.open(mined, create=False) as store:
        _, trees = store.sql("SELECT tree_id, app, task_length, success FROM trees")
        _, trajs = store.sql("SELECT t.tree_id, t.actions, t.observations FROM trajectories t "
                             "WHERE t.status = 'success'")
        tasks = {tid: store.fold(tid) for tid, *_ in trees}
    confirmed = same = 0
    for tid, actions, observations in trajs:
        state = tasks[tid]
        task = Task.from_dict(state.task)
        phone = VirtualPhone(seed=state.seed)
        phone.reset(task)
        for a in actions:
            phone.execute(action_from_json(json.loads(a)))
        confirmed += phone.check(task)
        same += phone.observe().ui_hash() == json.loads(observations[-1])["ui_hash"]
    overall = rep["overall"]
    assert overall["trees"] == len(trees)
    assert overall["mining_success_ratio"] == pytest.approx(sum(s for *_, s in trees) / len(trees), abs=1e-6)
    assert overall["trajectories"] == overall["checked"] == len(trajs)
    assert overall["confirmed"] == confirmed and overall["reproduced"] == same
    by_app = {}
    for _, app, _, s in trees:
        by_app.setdefault(app, []).append(s)
    for g in rep["groups"]:
        assert g["trees"] == len(by_app[g["app"]])
    r = run("eval", "quality", "--store", mined)
    assert "overall" in r.output and "reproducible" in r.output


def test_androidcontrol_gold_round_trip(mined, gold, tmp_path):
    """The mined actions score 1.0 against the AndroidControl export of the same trajectories
    (scrolls flipped back, click boxes looked up in the accessibility trees)."""
    from evaluation.steps import load_gold

    out = tmp_path / "ac"
    assert run("export", "androidcontrol", out, "--store", mined).exit_code == 0
    ac = load_gold(out / "data.jsonl")
    assert all(g.box is not None for steps in ac.values() for g in steps if g.action == "click")
    preds = tmp_path / "p.jsonl"
    rows = [{"id": t["id"], "step": i, "action": s["action"]}
            for t in lines(gold) for i, s in enumerate(t["steps"]) if not s.get("closing")]
    preds.write_text("".join(json.dumps(r) + "\n" for r in rows))
    rep = json.loads(run("eval", "steps", preds, out / "data.jsonl", "--json").output)
    assert rep["steps"] == len(rows) and rep["step_success"] == 1.0 and rep["episode_success"] == 1.0
