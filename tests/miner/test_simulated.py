"""The simulated backend: agents of set quality whose measured quality matches their
parameters, read ground truth only through the phone's oracle, and stay out of datasets."""

import math
import random
import re

import pytest
from click.testing import CliRunner

from dataset import ExportOptions, read_trajectories
from environments.phone import VirtualPhone, instantiate, reference_solution
from environments.phone.oracle import Oracle, OracleError
from m2.cli import cli
from m2agents.simulated import Quality, SimulatedInferAgent, SimulatedJudgeAgent, SimulatedOrchestraAgent
from m2core.actions import equivalent
from m2core.agents import Step
from m2store import Store
from m2store.projections import refresh
from miner import config as mconfig
from miner.search import SearchConfig
from miner.session import MiningSession

TASKS = ("maps.route", "calendar.create_event", "settings.dark", "messages.send_message", "contacts.add_contact")


def _within(measured: float, p: float, n: int, sigmas: float = 4.0) -> bool:
    return abs(measured - p) <= sigmas * math.sqrt(p * (1 - p) / n) + 1e-9


def _nodes(phone, oracle, rng, per_task=40):
    """(task, actions) of many nodes: every reference prefix and random detours off it."""
    out = []
    for tid in TASKS:
        task = instantiate(tid, seed=1)
        phone.reset(task)
        ref = reference_solution(task, phone)
        for j in range(len(ref)):
            out.append((task, tuple(ref[:j])))
        for _ in range(per_task):
            path = list(ref[:rng.randrange(len(ref))])
            for _ in range(rng.randrange(1, 3)):
                path.append(rng.choice(oracle.moves(oracle.at(path))))
                try:
                    oracle.at(path)
                except OracleError:
                    path.pop()
            out.append((task, tuple(path)))
    return out


def _history(phone, oracle, actions):
    return [Step(action=a, description=a.describe()) for a in actions]


def _observation(phone, task, actions):
    phone.reset(task)
    for a in actions:
        phone.execute(a)
    return phone.observe()


@pytest.mark.slow
def test_measured_hit_duplicate_and_ranking_rates_match_the_parameters():
    phone = VirtualPhone(render=False)
    oracle = Oracle(phone)
    q = Quality(hit_rate=0.4, duplicate_rate=0.25, ranking_accuracy=0.7)
    rng = random.Random(0)
    fresh = hits = later = dups = asked = right_picks = 0
    for seed in range(3):
        infer = SimulatedInferAgent(oracle, q, seed)
        orchestra = SimulatedOrchestraAgent(oracle, q, seed)
        for task, actions in _nodes(phone, oracle, rng, per_task=25):
            obs = _observation(phone, task, actions)
            hist = _history(phone, oracle, actions)
            known = oracle.correct_step(actions) is not None
            got = []
            for i in range(4):
                offered = any(oracle.is_correct(actions, c.action) for c in got)
                cand = infer.propose(task.intent, obs, hist, got)
                dup = any(equivalent(cand.action, c.action, obs.elements) for c in got)
                if i > 0:
                    later += 1
                    dups += dup
                if not dup and known and not offered:  # a fresh proposal with a correct step to offer
                    fresh += 1
                    hits += oracle.is_correct(actions, cand.action)
                got.append(cand)
            right = [c for c in got if oracle.is_correct(actions, c.action)]
            if right and len(right) < len(got):
                asked += 1
                choice = orchestra.choose(task.intent, obs, hist, got)
                right_picks += oracle.is_correct(actions, got[choice.index].action)
    assert fresh > 400 and later > 1000 and asked > 150
    assert _within(hits / fresh, q.hit_rate, fresh), hits / fresh
    assert _within(dups / later, q.duplicate_rate, later), dups / later
    assert _within(right_picks / asked, q.ranking_accuracy, asked), right_picks / asked


def test_judge_precision_recall_and_reward_separation_match_the_parameters():
    phone = VirtualPhone(render=False)
    oracle = Oracle(phone)
    q = Quality(outcome_precision=0.8, outcome_recall=0.9, reward_correct=0.75, reward_wrong=0.25, reward_noise=0.1)
    task = instantiate("settings.dark", seed=0)
    phone.reset(task)
    ref = tuple(reference_solution(task, phone))
    done_obs = _observation(phone, task, ref)
    mid_obs = _observation(phone, task, ref[:1])
    tp = fp = n = 0
    correct, wrong = [], []
    wrong_step = next(m for m in oracle.moves(oracle.at(ref[:1])) if not oracle.is_correct(ref[:1], m))
    off = ref[:1] + (wrong_step,)
    off_obs = _observation(phone, task, off)
    for seed in range(1500):  # as many successes as not: the precision the parameter names
        judge = SimulatedJudgeAgent(oracle, q, seed)
        tp += judge.outcome(task.intent, done_obs, _history(phone, oracle, ref)).status == "success"
        fp += judge.outcome(task.intent, mid_obs, _history(phone, oracle, ref[:1])).status == "success"
        n += 1
        correct.append(judge.process(task.intent, mid_obs, _history(phone, oracle, ref[:1])).reward)
        wrong.append(judge.process(task.intent, off_obs, _history(phone, oracle, off)).reward)
    assert _within(tp / n, q.outcome_recall, n)
    precision = tp / (tp + fp)
    assert abs(precision - q.outcome_precision) < 4 * math.sqrt(q.outcome_precision * 0.2 / (tp + fp))
    assert abs(sum(correct) / n - 0.75) < 0.02 and abs(sum(wrong) / n - 0.25) < 0.02


def test_the_oracle_calls_the_reference_correct_and_a_detour_wrong_then_back_correct():
    phone = VirtualPhone(render=False)
    oracle = Oracle(phone)
    task = instantiate("maps.route", seed=0)
    phone.reset(task)
    ref = tuple(reference_solution(task, phone))
    for j in range(len(ref)):
        assert oracle.is_correct(ref[:j], ref[j])
        assert oracle.correct_step(ref[:j]) == ref[j]
    assert oracle.at(ref).success and oracle.correct_step(ref).action == "terminate"
    wrong = next(m for m in oracle.moves(oracle.at(ref[:2])) if not oracle.is_correct(ref[:2], m))
    detour = ref[:2] + (wrong,)
    back = oracle.correct_step(detour)
    if back is not None:  # one step undoes the detour: it lands on the reference path again
        assert oracle.at(detour + (back,)).anchor >= 2


def test_the_simulated_backend_is_refused_off_the_virtual_phone(tmp_path):
    with pytest.raises(OracleError):
        Oracle(object())
    cfg = tmp_path / "sim.toml"
    cfg.write_text('[environment]\nkind = "adb"\nserial = "emulator-5554"\n'
                   '[[agents.infer]]\nbackend = "simulated"\n')
    r = CliRunner().invoke(cli, ["mine", "--store", str(tmp_path / "s"), "--config", str(cfg)])
    assert r.exit_code == 1 and "simulated backend" in r.stderr and "adb" in r.stderr
    cfg.write_text('[[agents.infer]]\nbackend = "simulated"\nhit_rat = 0.5\n')
    r = CliRunner().invoke(cli, ["mine", "--store", str(tmp_path / "s"), "--config", str(cfg)])
    assert r.exit_code == 1 and "unknown key 'hit_rat'" in r.stderr


SIM = ('[search]\nk = 3\niterations = 60\nmax_calls = 400\nc = 0.1\n[environment]\nrender = false\n'
       '[[agents.infer]]\nbackend = "simulated"\nhit_rate = 0.9\nduplicate_rate = 0.0\n'
       '[agents.orchestra]\nbackend = "simulated"\nranking_accuracy = 1.0\n'
       '[agents.judge]\nbackend = "simulated"\noutcome_precision = 1.0\n')


@pytest.fixture(scope="module")
def simulated_store(tmp_path_factory):
    d = tmp_path_factory.mktemp("sim")
    cfg = d / "sim.toml"
    cfg.write_text(SIM)
    r = CliRunner().invoke(cli, ["mine", "--store", str(d / "s"), "--config", str(cfg),
                                 "--task", "settings.dark", "--task", "settings.wifi"])
    assert r.exit_code == 0, r.output + r.stderr
    return d / "s"


def test_runs_record_the_simulated_backend_and_its_quality(simulated_store):
    with Store.open(simulated_store) as store:
        for tid in store.tree_ids():
            state = store.fold(tid)
            assert state.agents["simulated"] is True
            assert state.agents["quality"]["infer"]["hit_rate"] == 0.9
            assert state.successes  # easy tasks, a near-perfect agent
        run = store.sql("SELECT payload ->> '$.config' FROM events WHERE type = 'run_started'")[1][0][0]
        assert '"simulated"' in run


def test_simulated_trees_reach_no_dataset_unless_asked(simulated_store, tmp_path):
    with Store.open(simulated_store) as store:
        refresh(store)
        assert read_trajectories(store) == []
        assert len(read_trajectories(store, ExportOptions(include_simulated=True))) == 2
    r = CliRunner().invoke(cli, ["export", "jsonl", str(tmp_path / "out"), "--store", str(simulated_store)])
    assert r.exit_code == 0 and "exported 0 trajectories" in r.output
    r = CliRunner().invoke(cli, ["export", "jsonl", str(tmp_path / "out2"), "--store", str(simulated_store),
                                 "--include-simulated"])
    assert r.exit_code == 0 and "exported 2 trajectories" in r.output
    r = CliRunner().invoke(cli, ["recycle", "--all", "--store", str(simulated_store)])
    assert r.exit_code == 1 and "--include-simulated" in r.stderr
    from trainer.train import export_for

    with Store.open(simulated_store) as store:
        out = export_for("sft", store, tmp_path / "train-data")
        assert not (out / "data.jsonl").exists() or (out / "data.jsonl").read_text() == ""


def test_max_calls_stops_a_tree(tmp_path):
    cfg = mconfig.MiningConfig.from_dict({
        "search": {"iterations": 10_000, "max_calls": 60, "k": 4},
        "environment": {"kind": "virtual-phone", "render": False},
        "agents": {"infer": [{"backend": "simulated", "hit_rate": 0.0}], "orchestra": {"backend": "simulated"},
                   "judge": {"backend": "simulated", "outcome_precision": 1.0}}})
    env = mconfig.build_environment(cfg)
    agents = mconfig.build_agents(cfg, env)
    with Store.open(tmp_path / "s") as store:
        session = MiningSession(store, env, agents, cfg.search)
        result = session.mine(instantiate("maps.route", seed=0))
        state = store.fold(result.tree_id)
    assert state.outcome == "budget" and not state.successes
    assert state.model_calls >= 60
    per_iteration = state.model_calls / state.iterations
    assert state.model_calls - 60 < 2 * per_iteration + 10  # stopped at the first check past the budget
    assert state.iterations < 10_000


def test_max_calls_is_a_config_key_and_an_option():
    assert SearchConfig(max_calls=5).max_calls == 5
    with pytest.raises(ValueError):
        SearchConfig(max_calls=0)
    with pytest.raises(mconfig.ConfigError):
        mconfig.MiningConfig.from_dict({"search": {"max_calls": 0}})


def test_max_calls_on_the_command_line(tmp_path):
    cfg = tmp_path / "sim.toml"
    cfg.write_text(SIM.replace("hit_rate = 0.9", "hit_rate = 0.0"))
    r = CliRunner().invoke(cli, ["mine", "--store", str(tmp_path / "s"), "--config", str(cfg), "--task", "maps.route",
                                 "--max-calls", "25"])
    assert r.exit_code == 0, r.output + r.stderr
    with Store.open(tmp_path / "s") as store:
        state = store.fold(store.tree_ids()[0])
    assert state.outcome == "budget" and 25 <= state.model_calls < 25 + 20
    assert state.config["max_calls"] == 25


def test_only_the_simulated_backend_reads_the_oracle():
    """Ground truth reaches an agent through one named interface, and one backend uses it."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    users = {str(p.relative_to(root))
             for pkg in ("m2core", "m2store", "m2agents", "miner", "m2", "recycler", "dataset", "evaluation", "trainer",
                         "viewer")
             for p in (root / pkg).rglob("*.py") if "phone.oracle" in p.read_text(encoding="utf-8")}
    assert users == {"m2agents/simulated.py"}
    for agent in (root / "m2agents").glob("*.py"):
        text = agent.read_text(encoding="utf-8")
        if agent.name == "loopback.py":
            # the loopback model server is the simulated backend behind the OpenAI protocol: it
            # reaches the oracle only through simulated's own names
            bare = re.sub(r"simulated\.Oracle(Error)?\b", "", text)
            assert "ground_truth" not in text and "Oracle" not in bare, agent.name
        elif agent.name != "simulated.py":
            assert "ground_truth" not in text and "oracle" not in text.lower(), agent.name
