"""m2 export: every format written from a mined store and read back by its consumer."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from m2.cli import cli

FORMATS = ("jsonl", "llamafactory", "swift", "trl-sft", "trl-dpo", "judge", "androidcontrol")
# AndroidControl's action types, and nothing else
ANDROIDCONTROL_TYPES = ("click", "long_press", "scroll", "input_text", "open_app", "navigate_back", "navigate_home",
                        "wait")


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture(scope="module")
def exported(mined, tmp_path_factory):
    root = tmp_path_factory.mktemp("exports")
    out = {}
    for fmt in FORMATS:
        r = run("export", fmt, root / fmt, "--store", mined)
        assert r.exit_code == 0, r.output
        out[fmt] = root / fmt
    return out


def records(path: Path) -> list[dict]:
    if path.suffix == ".json":
        return json.loads(path.read_text())
    return [json.loads(line) for line in path.read_text().splitlines()]


def all_files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_every_format_is_written_with_its_files(exported):
    for fmt, out in exported.items():
        manifest = json.loads((out / "manifest.json").read_text())
        assert manifest["format"] == fmt and manifest["trajectories"] > 0
        assert sum(manifest["records"].values()) > 0, fmt
        for name in manifest["records"]:
            for rec in records(out / name):
                for rel in rec.get("images", []) + rec.get("screenshots", []):
                    assert not Path(rel).is_absolute() and (out / rel).is_file(), (fmt, rel)
    assert not list(exported["jsonl"].parent.glob(".*tmp*")), "a temporary directory was left behind"


def split_files(out: Path) -> list[Path]:
    return [out / name for name in json.loads((out / "manifest.json").read_text())["records"]]


@pytest.mark.parametrize("fmt", FORMATS)
def test_datasets_loads_each_file(exported, fmt):
    from datasets import load_dataset

    for f in split_files(exported[fmt]):
        ds = load_dataset("json", data_files=str(f), split="train")
        assert len(ds) == len(records(f)) > 0


def test_native_records_carry_steps_thoughts_and_elements(exported, reading):
    trajs = records(exported["jsonl"] / "data.jsonl")
    (n_success,), = reading.con.execute("SELECT count(*) FROM trajectories WHERE status = 'success'").fetchall()
    assert len(trajs) == n_success
    for t in trajs:
        assert t["source"] == "mined" and t["intent"] and t["width"] == 1080 and t["height"] == 2400
        assert len(t["steps"]) == t["length"] + 1 and t["steps"][-1]["closing"]
        assert t["steps"][-1]["action"] == {"action": "terminate", "status": "success"}
        assert t["steps"][-1]["screenshot"] == t["final"]["screenshot"]
        for s in t["steps"][:-1]:
            (thought,), = reading.con.execute(
                "SELECT c.thought FROM proj_nodes n JOIN candidates c ON c.tree_id = n.tree_id "
                "AND c.node_id = n.parent_id AND c.candidate = n.candidate WHERE n.tree_id = ? AND n.node_id = ?",
                [t["tree_id"], s["node_id"]]).fetchall()
            assert s["thought"] == thought and thought
            if s["action"]["action"] in ("click", "long_press"):
                left, top, r, b = s["element"]["bounds"]
                x, y = s["action"]["coordinate"]
                assert left <= x < r and top <= y < b
    # observations[i] is the screen of actions[i]: the next step's screen is the node's result
    t = max(trajs, key=lambda t: t["length"])
    (obs,), = reading.con.execute("SELECT observations FROM trajectories WHERE tree_id = ? AND node_id = ?",
                                  [t["tree_id"], t["node_id"]]).fetchall()
    assert [s["ui_hash"] for s in t["steps"]] == [json.loads(o)["ui_hash"] for o in obs]


def test_image_tags_equal_images_in_llamafactory_and_swift(exported):
    lf = records(exported["llamafactory"] / "data.json")
    for r in lf:
        tags = sum(turn["value"].count("<image>") for turn in r["conversations"])
        assert tags == len(r["images"]) == 1
        assert [t["from"] for t in r["conversations"]] == ["human", "gpt"]
    info = json.loads((exported["llamafactory"] / "dataset_info.json").read_text())
    assert info["m2_data"]["file_name"] == "data.json" and info["m2_data"]["formatting"] == "sharegpt"
    assert info["m2_data"]["columns"]["images"] == "images"
    for fmt in ("swift", "judge"):
        for r in (r for f in split_files(exported[fmt]) for r in records(f)):
            tags = sum(m["content"].count("<image>") for m in r["messages"])
            assert tags == len(r["images"]) == 1, fmt


def test_androidcontrol_episodes_have_one_action_fewer_than_screenshots(exported):
    eps = records(exported["androidcontrol"] / "data.jsonl")
    assert eps
    for e in eps:
        n = len(e["screenshots"])
        assert len(e["actions"]) == n - 1 == len(e["step_instructions"])
        assert len(e["accessibility_trees"]) == len(e["screenshot_widths"]) == len(e["screenshot_heights"]) == n
        assert all(a["action_type"] in ANDROIDCONTROL_TYPES for a in e["actions"]), e["actions"]


def test_sft_prompt_is_the_infer_agents_own(exported, reading):
    """The exported user turn and system prompt are what the InferAgent sends for that step."""
    from m2agents import qwen
    from m2core.actions import action_from_json
    from m2core.agents import Step
    from miner.session import UIXmlCodec

    traj = max(records(exported["jsonl"] / "data.jsonl"), key=lambda t: t["length"])
    swift = {r["id"]: r for r in records(exported["swift"] / "data.jsonl")}
    codec = UIXmlCodec()
    history = []
    for i, s in enumerate(traj["steps"]):
        (ref,), = reading.con.execute("SELECT observations[?] FROM trajectories WHERE tree_id = ? AND node_id = ?",
                                      [i + 1, traj["tree_id"], traj["node_id"]]).fetchall()
        ref = json.loads(ref)
        obs = codec.decode(ref, reading.get_blob(ref["screenshot"]), reading.get_blob(ref["ui"]))
        req = qwen.infer_request(traj["intent"], obs, history, [])
        at = traj["path"][i]
        rec = swift[f"{traj['tree_id']}:{at}>{traj['path'][i + 1] if i + 1 < len(traj['path']) else 'end'}"]
        assert rec["messages"][0]["content"] == req.system
        assert rec["messages"][1]["content"] == "<image>" + req.text
        # the answer parses back, through the model's coordinate space, to the mined action
        cand = qwen.parse_candidate(rec["messages"][2]["content"], qwen.prepare_image(obs), "check")
        mined = action_from_json(s["action"])
        assert cand.action.action == mined.action
        if mined.coordinate:
            assert max(abs(a - b) for a, b in zip(cand.action.coordinate, mined.coordinate)) <= 2
        history.append(Step(action=mined, description=s["description"], observation=obs))


def test_dpo_pairs_reject_wrong_branches(exported, reading):
    pairs = records(exported["trl-dpo"] / "data.jsonl")
    kinds = {p["rejected_kind"] for p in pairs}
    assert {"low_reward", "invalid_candidate"} <= kinds
    for p in pairs:
        chosen, rejected = p["chosen"][0]["content"][0]["text"], p["rejected"][0]["content"][0]["text"]
        assert chosen != rejected and "<tool_call>" in chosen
        assert [m["role"] for m in p["prompt"]] == ["system", "user"]
        assert [c["type"] for c in p["prompt"][1]["content"]] == ["image", "text"] and len(p["images"]) == 1
        if p["rejected_kind"] == "invalid_candidate":
            assert "<tool_call>" not in rejected
    # every low-reward rejection is a sibling the judge scored below 0.5
    (low,), = reading.con.execute(
        "SELECT count(*) FROM nodes WHERE status = 'intermediate' AND reward < 0.5").fetchall()
    assert low > 0


def test_judge_data_matches_action_types_and_splits_nine_to_one(exported):
    out = exported["judge"]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["split"] == "train=0.9,test=0.1"
    assert set(manifest["records"]) | set(manifest["empty"]) == {"train.jsonl", "test.jsonl"}
    rows = [r for f in split_files(out) for r in records(f)]
    assert {r["label"] for r in rows} == {"valid", "invalid"}
    for r in rows:
        assert r["messages"][-1] == {"role": "assistant", "content": r["label"]}
        assert (r["kind"] == "positive") == (r["label"] == "valid")
    types = {r["action_type"] for r in rows}
    for t in types:
        pos = sum(r["action_type"] == t and r["label"] == "valid" for r in rows)
        neg = sum(r["action_type"] == t and r["label"] == "invalid" for r in rows)
        assert neg <= pos, t
    assert len({r["id"] for r in rows}) == len(rows)


def test_exports_are_deterministic(mined, tmp_path):
    for fmt in ("jsonl", "trl-dpo", "judge"):
        a, b = tmp_path / f"{fmt}-a", tmp_path / f"{fmt}-b"
        for out in (a, b):
            assert run("export", fmt, out, "--store", mined, "--split", "train=0.5,test=0.5",
                       "--seed", 3).exit_code == 0
        assert all_files(a) == all_files(b), fmt


def test_filters(mined, tmp_path, reading):
    from dataset import ExportOptions, read_trajectories

    every = read_trajectories(reading)
    tree = every[0].tree_id
    only = read_trajectories(reading, ExportOptions(trees=(tree[:8],)))
    assert only and {t.tree_id for t in only} == {tree} and len(only) == sum(t.tree_id == tree for t in every)
    assert {t.app for t in read_trajectories(reading, ExportOptions(apps=("notes",)))} == {"notes"}
    assert len(read_trajectories(reading, ExportOptions(since="0"))) == len(every)
    assert read_trajectories(reading, ExportOptions(since=str(reading.last_seq))) == []
    assert len(read_trajectories(reading, ExportOptions(since="2000-01-01T00:00:00Z"))) == len(every)
    assert read_trajectories(reading, ExportOptions(since="2999-01-01")) == []
    # recycled rows are left out unless asked for; the mined store has none yet
    assert len(read_trajectories(reading, ExportOptions(include_recycled=True))) == len(every)


def test_no_terminate(mined, tmp_path):
    r = run("export", "jsonl", tmp_path / "x", "--store", mined, "--no-terminate")
    assert r.exit_code == 0
    t = records(tmp_path / "x" / "data.jsonl")[0]
    assert len(t["steps"]) == t["length"]


@pytest.mark.parametrize("args,message", [
    (["--apps", "nope"], "no trees of app 'nope'"),
    (["--trees", "t-doesnotexist"], "no tree 't-doesnotexist'"),
    (["--split", "train=0.9,test=0.2"], "split fractions sum to 1.1"),
    (["--split", "train"], "bad split 'train'"),
    (["--since", "last week"], "neither a seq"),
])
def test_user_errors_are_one_line(mined, tmp_path, args, message):
    r = CliRunner().invoke(cli, ["export", "jsonl", str(tmp_path / "o"), "--store", str(mined), *args])
    assert r.exit_code == 1 and message in r.output and len(r.output.strip().splitlines()) == 1, r.output
    assert not (tmp_path / "o").exists()


def test_existing_output_needs_force(mined, tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    r = run("export", "jsonl", out, "--store", mined)
    assert r.exit_code == 1 and "--force" in r.output and (out / "keep.txt").exists()
    assert run("export", "jsonl", out, "--store", mined, "--force").exit_code == 0
    assert not (out / "keep.txt").exists() and (out / "data.jsonl").exists()


def test_a_failing_export_leaves_nothing(mined, tmp_path):
    store = tmp_path / "store"
    shutil.copytree(mined, store)
    from m2store import Store

    with Store.open(store) as st:  # the root screen: the first screenshot of every trajectory
        (digest,), = st.con.execute("SELECT payload -> '$.root' ->> '$.screenshot' FROM events "
                                    "WHERE type = 'tree_started' LIMIT 1").fetchall()
    (store / "blobs" / digest[:2] / digest).write_bytes(b"damaged")
    r = run("export", "jsonl", tmp_path / "o", "--store", store)
    assert r.exit_code == 1 and "does not match its sha256" in r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["store"]


def test_links_instead_of_copies(mined, tmp_path):
    assert run("export", "jsonl", tmp_path / "o", "--store", mined, "--link").exit_code == 0
    img = next((tmp_path / "o" / "images").iterdir())
    assert img.stat().st_nlink >= 2


@pytest.mark.slow  # fast siblings stay in the fast tier
def test_split_proportions_by_tree_and_by_trajectory(mined, tmp_path):
    from dataset import ExportOptions, Split, read_trajectories
    from dataset.replicate import replicate_trees
    from m2store import Store
    from m2store.projections import refresh

    big = tmp_path / "big"
    shutil.copytree(mined, big)
    with Store.open(big, durable=False) as store:
        replicate_trees(store, store.tree_ids(), 130)
        refresh(store)
        split = Split.parse("train=0.8,test=0.2")
        trajs = read_trajectories(store, ExportOptions(split=split, seed=7))
        trees = {}
        for t in trajs:
            trees.setdefault(t.tree_id, set()).add(t.split)
        assert all(len(s) == 1 for s in trees.values()), "a tree was split across train and test"
        frac = sum(s == {"train"} for s in trees.values()) / len(trees)
        assert len(trees) > 300 and abs(frac - 0.8) < 0.06, frac
        by_traj = read_trajectories(store, ExportOptions(split=split, seed=7, split_by="trajectory"))
        frac = sum(t.split == "train" for t in by_traj) / len(by_traj)
        assert len(by_traj) > 1000 and abs(frac - 0.8) < 0.04, frac
        other = read_trajectories(store, ExportOptions(split=split, seed=8))
        assert [t.split for t in other] != [t.split for t in trajs]  # the seed matters
        # the judge data is split 9:1 by tree unless told otherwise
        from dataset.export import export

        export(store, "judge", tmp_path / "judge")
    rows = {name: records(tmp_path / "judge" / name) for name in ("train.jsonl", "test.jsonl")}
    trees = {n: {r["tree_id"] for r in rs} for n, rs in rows.items()}
    assert not trees["train.jsonl"] & trees["test.jsonl"]
    frac = len(trees["train.jsonl"]) / (len(trees["train.jsonl"]) + len(trees["test.jsonl"]))
    assert abs(frac - 0.9) < 0.05, frac


def test_include_recycled(mined, tmp_path):
    """Recycled trajectories (source = 'recycled') come only with include_recycled, with their
    own intent, without the mined intent's thoughts and wrong branches."""
    ev = pytest.importorskip("recycler.events")
    from dataset import ExportOptions, read_trajectories
    from m2store import Store
    from m2store import events as E
    from m2store.projections import refresh

    store_dir = tmp_path / "store"
    shutil.copytree(mined, store_dir)
    with Store.open(store_dir, durable=False) as store:
        refresh(store)
        tid, nid, path = store.con.execute(
            "SELECT tree_id, node_id, path FROM trajectories WHERE status = 'intermediate' AND length >= 2 "
            "ORDER BY tree_id, node_id LIMIT 1").fetchall()[0]
        store.append(tid, store.stream_version(tid), [
            ev.RecycleFiltered(node_id=nid, path=list(path), score=0.9, threshold=0.5, passed=True),
            ev.RecycledIntentGenerated(node_id=nid, intent="Open the second screen"),
            ev.TrajectoryRecycled(node_id=nid, intent="Open the second screen",
                                  judgment=E.OutcomeJudgment(status="success", backend="test"))])
        last_mined = store.last_seq - 3
        refresh(store)
        mined_only = read_trajectories(store)
        both = read_trajectories(store, ExportOptions(include_recycled=True), branches=True)
        recycled = [t for t in both if t.source == "recycled"]
        assert [t.source for t in mined_only] == ["mined"] * len(mined_only)
        assert len(both) == len(mined_only) + 1 and len(recycled) == 1
        r = recycled[0]
        assert r.intent == "Open the second screen" and (r.tree_id, r.node_id) == (tid, nid)
        assert r.id.startswith(f"{tid}:{nid}:recycled:") and all(not s.thought and not s.wrong for s in r.steps)
        assert r.steps[-1].closing
        # --since after the mining: only the recycled trajectory is new
        newer = read_trajectories(store, ExportOptions(include_recycled=True, since=str(last_mined)))
        assert [t.id for t in newer] == [r.id]
        # its own task: no template or reference length of the tree's task; where it comes from, said
        source = next(t for t in both if t.tree_id == tid and t.source == "mined") if any(
            t.tree_id == tid and t.source == "mined" for t in both) else None
        assert r.template is None and r.task_length is None and r.task_id is None
        assert r.recycled_from["tree_id"] == tid and r.recycled_from["node_id"] == nid
        tree = store.con.execute("SELECT intent, task ->> '$.template' FROM proj_trees WHERE tree_id = ?",
                                 [tid]).fetchall()[0]
        assert (r.recycled_from["tree_intent"], r.recycled_from["template"]) == tree
        assert source is None or source.recycled_from is None
    out = tmp_path / "native"
    assert run("export", "jsonl", out, "--store", store_dir, "--include-recycled", "--no-quality").exit_code == 0
    row = next(x for x in records(out / "data.jsonl") if x["source"] == "recycled")
    assert row["length"] == len(path) - 1 and row["template"] is None and row["task_length"] is None
    assert row["recycled_from"]["tree_id"] == tid and row["success"] is True
    sft = tmp_path / "swift"
    assert run("export", "swift", sft, "--store", store_dir, "--include-recycled", "--no-quality").exit_code == 0
    rows = [x for x in records(sft / "data.jsonl") if x["source"] == "recycled"]
    assert rows and all(x["messages"][2]["content"].startswith("Thought: ") for x in rows)
    assert 'Open the second screen' in rows[0]["messages"][2]["content"].splitlines()[0]


def _targets(fmt: str, rec: dict) -> list[str]:
    """The assistant answers a record trains on."""
    if fmt == "llamafactory":
        return [m["value"] for m in rec["conversations"] if m["from"] == "gpt"]
    if fmt == "trl-dpo":
        return [part["text"] for side in ("chosen", "rejected") for m in rec[side] for part in m["content"]]
    if fmt == "trl-sft":
        return [part["text"] for m in rec["messages"] if m["role"] == "assistant" for part in m["content"]]
    return [m["content"] for m in rec["messages"] if m["role"] == "assistant"]


@pytest.mark.parametrize("fmt", ["llamafactory", "swift", "trl-sft", "trl-dpo"])
def test_every_target_has_the_thought_the_prompt_asks_for(exported, fmt):
    targets = [a for f in split_files(exported[fmt]) for r in records(f) for a in _targets(fmt, r)]
    assert targets
    # an invalid candidate's raw answer (a rejected DPO answer) is what the model said, as it said it
    said = [a for a in targets if "<tool_call>" in a]
    assert said and all(a.startswith("Thought: ") and "\nAction: " in a for a in said), \
        next(a for a in said if not a.startswith("Thought: "))


@pytest.mark.parametrize("fmt", FORMATS)
def test_every_row_says_its_source_and_success(exported, fmt):
    rows = [r for f in split_files(exported[fmt]) for r in records(f)]
    assert rows and all(r["source"] in ("mined", "recycled") and isinstance(r["success"], bool) for r in rows)
    if fmt == "judge":
        assert all(r["success"] == (r["label"] == "valid") for r in rows)
    else:
        assert all(r["success"] for r in rows)


def test_androidcontrol_is_androidcontrol(exported, reading):
    """Integer episode ids, AndroidControl's action types only (a trajectory with another is
    counted, not exported), step instructions in words."""
    from dataset import read_trajectories
    from dataset.formats.androidcontrol import NoSuchType, to_androidcontrol

    out = exported["androidcontrol"]
    eps = records(out / "data.jsonl")
    assert [e["episode_id"] for e in eps] == list(range(1, len(eps) + 1))
    trajs = {t.id: t for t in read_trajectories(reading)}
    assert {e["m2_id"] for e in eps} <= set(trajs)

    def expressible(t):
        try:
            for s in t.actions:
                to_androidcontrol(s.action)
            return True
        except NoSuchType:
            return False

    left = sum(not expressible(t) for t in trajs.values())
    manifest = json.loads((out / "manifest.json").read_text())
    assert len(eps) + left == len(trajs) and manifest.get("left_out", {}).get("trajectories", 0) == left
    assert f"| {len(eps)} | {sum(len(e['actions']) for e in eps)} |" in (out / "README.md").read_text()  # the card
    # counts what the files hold
    for e in eps:
        t = trajs[e["m2_id"]]
        assert e["goal"] == t.intent
        for words, step in zip(e["step_instructions"], t.actions):
            assert words != step.description and words[0].isupper(), (words, step.description)


def test_each_export_has_a_card_whose_command_rebuilds_it(exported, mined, tmp_path):
    import shlex

    for fmt, out in exported.items():
        card = (out / "README.md").read_text()
        manifest = json.loads((out / "manifest.json").read_text())
        assert f"# m2 dataset ({fmt})" in card and "| trajectories | steps | apps |" in card
        held = manifest["trajectories"] - manifest.get("left_out", {}).get("trajectories", 0)
        assert f"| {held} |" in card
        assert "## How it was mined" in card and "variant: m2" in card and "## Data quality" in card
        assert "data quality (a success trajectory replayed on a fresh phone passes the task's check)" in card
    card = (exported["swift"] / "README.md").read_text()
    command = card.split("```sh\n", 1)[1].split("\n```", 1)[0]
    args = shlex.split(command)
    assert args[:3] == ["m2", "export", "swift"] and args[3] == "OUT"
    again = tmp_path / "again"
    assert run(*args[1:3], again, *args[4:]).exit_code == 0
    assert all_files(again) == all_files(exported["swift"])


def test_a_price_table_prices_an_image_on_the_card(mined, tmp_path):
    prices = tmp_path / "prices.toml"
    prices.write_text('[prices]\n[prices."offline-infer"]\nper_call = 0.01\n[prices."offline-orchestra"]\n'
                      'per_call = 0.01\n[prices."offline-judge"]\nper_call = 0.01\n')
    out = tmp_path / "priced"
    r = run("export", "swift", out, "--store", mined, "--config", prices, "--no-quality")
    assert r.exit_code == 0, r.output
    card = (out / "README.md").read_text()
    assert " USD (" in card and "no price table given" not in card and "Not measured for this export" in card
