"""The search: one MCTS iteration = select → expand → simulate → backpropagate, as events.

:func:`iteration` takes the live tree (the fold of its log), the agents, the environment
and the configuration, and **returns the events** of one iteration; it never writes to the
store, nor to the tree (``miner.session`` commits each batch in one transaction and folds it
back in).  A child created in the iteration is worked on as a value until then.

The paper's M²-Miner and the ablation's vanilla MCTS are compositions of one loop with two
swappable strategies (paper, fig. 4), passed to :func:`iteration` the way mctx passes its
functions to ``search``: an :class:`Expansion` (how a node's proposals become children, in
which order, with which initial values) and a :class:`Simulation` (how a newly executed
node earns its reward).  :data:`VARIANTS` names the four compositions:

=============  =====================================  =========================================
variant        expansion                              simulation
=============  =====================================  =========================================
``m2``         :data:`ORCHESTRATED`: merge and rank   :data:`JUDGED`: outcome + process reward
``orchestra``  :data:`ORCHESTRATED`                   :data:`ROLLOUT` with the InferAgent
``judge``      :data:`RANDOM`: random order, equal    :data:`JUDGED`
               initial values
``vanilla``    :data:`RANDOM`                         :data:`ROLLOUT`
=============  =====================================  =========================================

Vanilla is the paper's (section 4.4): the InferAgent's K proposals kept unranked and in random
order, and rollouts by the InferAgent until it outputs ``terminate`` or the depth limit, the
rollout's end judged once by the outcome model (docs/SEARCH.md counts each variant's calls).
Budgets: ``iterations`` and ``max_calls`` per tree (:func:`stop_reason`).  Progressive
widening (``widen``, beyond the paper) asks for K more candidates at a node whose children
all disappointed.

Selection is UCT over the children of each node (``Q + c·sqrt(ln N_parent / N_child)``);
a child created but not executed yet has N = 0 and scores as if its initial value by rank
were one visit's reward, so siblings are tried in rank order when the first one
disappoints.
"""

from __future__ import annotations

import hashlib
import math
import random
from dataclasses import dataclass, field
from typing import Any, Protocol, Sequence

from m2core.actions import ActionError, format_action
from m2core.agents import Candidate, InferAgent, JudgeAgent, OrchestraAgent, Step, Usage
from m2core.environment import DeviceError, DivergenceError, Environment, Observation, Task
from m2store import events as E
from m2store.reducer import ROOT, Node, TreeState, child_node


@dataclass(frozen=True)
class SearchConfig:
    variant: str = "m2"
    # candidate actions proposed per expansion: the search issue 13 defines as the default (K = 4,
    # 40 iterations, depth 15) and bench_mining measures; within 40 iterations the offline agents
    # mine more at 4 than at 6 (bench_search's sweep chose 6 at 1,500 calls a tree)
    k: int = 4
    c: float = 0.1  # UCT exploration constant (bench_search sweep; 1.0 made the search breadth-first)
    iterations: int = 40  # iteration budget per tree
    max_calls: int | None = None  # model-call budget per tree (None: only the iteration budget)
    max_depth: int = 15  # no node deeper than this (the mining-success step limit)
    stop_on_success: bool = True
    retries: int = 2  # re-tries of an action after an environment error
    # Initial values by rank sit below the reward of a step the judge finds on track, so the
    # search goes deeper along a good first choice and falls back to siblings in rank order
    # when it disappoints.
    prior_top: float = 0.5  # initial value of the first-ranked child
    prior_bottom: float = 0.2  # initial value of the last-ranked child
    random_prior: float = 0.35  # initial value of every child under random expansion
    # Progressive widening (beyond the paper): a node whose children were all executed and
    # all hold Q below ``widen_below`` asks the InferAgent for K more candidates, showing it
    # every earlier one, at most ``max_widenings`` times.
    widen: bool = False
    widen_below: float = 0.5
    max_widenings: int = 2

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"unknown variant {self.variant!r}; choose one of {', '.join(VARIANTS)}")
        if self.k < 1:
            raise ValueError("k must be at least 1")
        if self.iterations < 1 or self.max_depth < 1:
            raise ValueError("iterations and max-depth must be at least 1")
        if self.max_calls is not None and self.max_calls < 1:
            raise ValueError("max-calls must be at least 1")
        if self.c < 0:
            raise ValueError("the exploration constant c must not be negative")
        if self.max_widenings < 0:
            raise ValueError("max_widenings must not be negative")

    @property
    def expansion(self) -> Expansion:
        """The variant's expansion (random or orchestrated)."""
        return VARIANTS[self.variant][0]

    @property
    def simulation(self) -> Simulation:
        """The variant's simulation (a rollout or the judge's process reward)."""
        return VARIANTS[self.variant][1]

    def to_dict(self) -> dict[str, Any]:
        """The configuration's fields as a dict (a copy)."""
        return dict(self.__dict__)


@dataclass
class Agents:
    """The agents of one search.  ``infer`` lists (agent, how many of the K it proposes);
    the paper uses one proposal of its trained 7B model, then K-1 of the 72B model."""

    infer: list[tuple[InferAgent, int]]
    judge: JudgeAgent
    orchestra: OrchestraAgent | None = None

    def proposers(self, k: int) -> list[InferAgent]:
        """The agent of each of ``k`` proposals, in ``infer``'s order; the last one fills what the counts leave."""
        out: list[InferAgent] = []
        for agent, count in self.infer:
            out.extend([agent] * count)
        while len(out) < k:  # the last backend fills up to K
            out.append(self.infer[-1][0])
        return out[:k]

    def all(self) -> list[Any]:
        """Every agent of the search: the InferAgents, the judge, then the orchestra if there is one."""
        return [a for a, _ in self.infer] + [self.judge] + ([self.orchestra] if self.orchestra else [])

    def describe(self) -> dict[str, Any]:
        """What ``tree_started`` records of the agents; ``simulated`` marks a tree whose agents
        read ground truth (the simulated backend), which datasets leave out by default."""
        out: dict[str, Any] = {
            "infer": [{"backend": a.name, "count": n} for a, n in self.infer],
            "orchestra": self.orchestra.name if self.orchestra else None,
            "judge": self.judge.name,
        }
        if any(getattr(a, "simulated", False) for a in self.all()):
            out["simulated"] = True
            out["quality"] = {role: getattr(a, "describe")()["quality"] for role, a in
                              (("infer", self.infer[0][0]), ("orchestra", self.orchestra), ("judge", self.judge))
                              if a is not None and getattr(a, "simulated", False)}
        return out


class Blobs(Protocol):
    def put(self, data: bytes) -> str:
        """Keep bytes; returns their name (a sha256 hex digest)."""
        ...

    def get(self, digest: str) -> bytes:
        """The bytes kept under a name."""
        ...


class ObservationCodec(Protocol):
    """How observations become blobs and back (UI tree as uiautomator XML)."""

    def encode_ui(self, obs: Observation) -> bytes:
        """The observation's UI tree as the bytes of its blob."""
        ...

    def decode(self, ref: dict[str, Any], screenshot: bytes, ui: bytes) -> Observation:
        """The observation an ObservationRef and its two blobs record."""
        ...


@dataclass
class SearchContext:
    """Everything one tree's search needs besides the tree itself."""

    task: Task
    env: Environment
    agents: Agents
    config: SearchConfig
    blobs: Blobs
    codec: ObservationCodec
    seed: int = 0
    observations: dict[int, Observation] = field(default_factory=dict)
    snapshots: dict[str, bytes] = field(default_factory=dict)
    at_node: int | None = None  # the node the environment is known to be at

    # -- observations as blobs ---------------------------------------------
    def record(self, obs: Observation) -> E.ObservationRef:
        """Store the observation's screenshot and UI tree as blobs; the reference an event carries."""
        shot = self.blobs.put(obs.screenshot)
        ui = self.blobs.put(self.codec.encode_ui(obs))
        return E.ObservationRef(screenshot=shot, ui=ui, ui_hash=obs.ui_hash(), width=obs.width,
                                height=obs.height, foreground_app=obs.foreground_app,
                                image_format=obs.image_format)

    def observation(self, tree: TreeState, node_id: int) -> Observation:
        """What ``node_id`` showed: from memory, else decoded from its blobs (and kept)."""
        obs = self.observations.get(node_id)
        if obs is None:
            ref = tree.nodes[node_id].observation
            assert ref is not None, f"node {node_id} has no observation"
            obs = self.codec.decode(ref, self.blobs.get(ref["screenshot"]), self.blobs.get(ref["ui"]))
            self.observations[node_id] = obs
        return obs

    def save_snapshot(self) -> str | None:
        """Store the environment's exact state as a blob; its digest (None: the environment has no snapshots)."""
        if not self.env.supports_snapshot:
            return None
        data = self.env.snapshot()
        digest = self.blobs.put(data)
        self.snapshots[digest] = data
        return digest

    # -- putting the environment at a node ------------------------------------
    def restore(self, tree: TreeState, node_id: int, cost: dict[str, float]) -> None:
        """Bring the environment exactly to ``node_id``'s state.

        With snapshots the restore always happens (it is cheap, and a resumed search then
        records exactly the costs of an uninterrupted one); a reset-and-replay is skipped
        when the environment is known to be there already."""
        node = tree.nodes[node_id]
        if self.env.supports_snapshot and node.snapshot:
            data = self.snapshots.get(node.snapshot)
            if data is None:
                data = self.blobs.get(node.snapshot)
                self.snapshots[node.snapshot] = data
            self.env.restore(data)
            cost["restores"] += 1
        elif self.at_node != node_id:
            self._replay(tree, node_id, cost)
        self.at_node = node_id

    def _replay(self, tree: TreeState, node_id: int, cost: dict[str, float]) -> None:
        """Reset and replay the node's path, checking each screen against the log."""
        self.at_node = None
        obs = self.env.reset(self.task)
        cost["restores"] += 1
        root_ref = tree.nodes[ROOT].observation or {}
        if obs.ui_hash() != root_ref.get("ui_hash"):
            raise DivergenceError("after reset the start screen differs from the one the log recorded")
        for nid in tree.path_to(node_id)[1:]:
            n = tree.nodes[nid]
            step = self.env.execute(n.action)
            cost["steps"] += 1
            cost["replayed_steps"] += 1
            cost["device_s"] += step.cost_s
            if not step.ok:
                raise DivergenceError(f"replaying node {nid}: {step.error}")
            now = self.env.observe()
            if now.ui_hash() != (n.observation or {}).get("ui_hash"):
                raise DivergenceError(f"replaying the path to node {node_id}: the screen after node {nid} "
                                      "differs from the one the log recorded")

    def forget_position(self) -> None:
        """Mark the environment's node unknown, so the next restore replays (or restores) it."""
        self.at_node = None


# -- derived facts about the tree (never stored) --------------------------------
def history(ctx: SearchContext, tree: TreeState, node_id: int) -> list[Step]:
    """The executed steps from the root to ``node_id``, each with the screen it was taken on."""
    path = tree.path_to(node_id)
    steps = []
    for parent, nid in zip(path, path[1:]):
        n = tree.nodes[nid]
        steps.append(Step(action=n.action, description=n.description,
                          observation=ctx.observation(tree, parent)))
    return steps


def dead_nodes(tree: TreeState, config: SearchConfig) -> set[int]:
    """Nodes selection must not enter: terminal, at the depth limit, all proposals invalid,
    or every child dead (unless progressive widening may still ask for more)."""
    dead: set[int] = set()
    order = sorted(tree.nodes.values(), key=lambda n: -n.depth)  # children before parents
    for n in order:
        if n.expanded and (n.terminal or (n.status == "success")):
            dead.add(n.node_id)
        elif n.expanded and not n.children:
            if n.depth >= config.max_depth or (n.proposed > 0 and n.valid_proposed == 0):
                dead.add(n.node_id)
        elif n.children and all(c in dead for c in n.children) and not may_widen(tree, n, config):
            dead.add(n.node_id)
    return dead


def may_widen(tree: TreeState, node: Node, config: SearchConfig) -> bool:
    """Progressive widening: every child of ``node`` was executed and none holds Q of at
    least ``widen_below``, and the node has rounds of proposals left."""
    if not config.widen or not node.children or node.rounds > config.max_widenings:
        return False
    if node.depth >= config.max_depth or (node.status not in (None, "intermediate")):
        return False
    kids = [tree.nodes[c] for c in node.children]
    return all(k.expanded for k in kids) and max(k.q for k in kids) < config.widen_below


def uct(child: Node, parent_n: int, c: float) -> float:
    """UCT; an unvisited child counts its initial value as one visit's worth of Q."""
    return child.q + c * math.sqrt(math.log(max(parent_n, 1)) / max(child.n, 1))


def select(tree: TreeState, config: SearchConfig) -> tuple[list[int], list[float]] | None:
    """Descend from the root by UCT to a node to work on: an executed leaf (to expand), a
    created-but-unexecuted child (to execute) or a node to widen.  None when every node is
    dead."""
    dead = dead_nodes(tree, config)
    if ROOT in dead:
        return None
    path, scores = [ROOT], [0.0]
    node = tree.nodes[ROOT]
    while node.expanded and node.children:
        if may_widen(tree, node, config):
            break
        live = [tree.nodes[c] for c in node.children if c not in dead]
        if not live:
            return None  # cannot happen: node would be dead
        best = max(live, key=lambda ch: (uct(ch, node.n, config.c), -ch.node_id))
        path.append(best.node_id)
        scores.append(uct(best, node.n, config.c))
        node = best
    return path, scores


def stop_reason(tree: TreeState, config: SearchConfig) -> str | None:
    """Why the search of ``tree`` stops before another iteration (None: it goes on).  The
    budgets are checked between iterations, so the last one may pass ``max_calls`` by the
    calls of one iteration."""
    if tree.successes and config.stop_on_success:
        return "success"
    spent = tree.iterations >= config.iterations or (
        config.max_calls is not None and tree.model_calls >= config.max_calls)
    if spent:
        return "success" if tree.successes else "budget"
    return None


# -- one iteration ----------------------------------------------------------------
def node_seed(seed: int, tree_key: str, node_id: int, purpose: str) -> int:
    """A seed for one decision at one node: the same on a resumed run as on the first."""
    h = hashlib.sha256(f"{seed}:{tree_key}:{node_id}:{purpose}".encode()).digest()
    return int.from_bytes(h[:8], "big")


def propose(ctx: SearchContext, tree: TreeState, node_id: int, earlier: Sequence[Candidate] = (),
            ) -> tuple[list[Candidate], E.CandidatesProposed]:
    """K proposals at ``node_id``; the InferAgent is shown ``earlier`` (the candidates of
    previous rounds, when widening) and the ones of this round so far."""
    obs = ctx.observation(tree, node_id)
    hist = history(ctx, tree, node_id)
    offset = tree.nodes[node_id].proposed
    got: list[Candidate] = []
    for agent in ctx.agents.proposers(ctx.config.k):
        try:
            cand = agent.propose(ctx.task.intent, obs, hist, [*earlier, *got])
        except ActionError as err:  # a backend that let a parse error through
            cand = Candidate(raw="", action=None, backend=agent.name, error=str(err))
        if cand.action is not None:
            try:
                cand.action.check_on_screen(obs.width, obs.height)
            except ActionError as err:
                cand = Candidate(raw=cand.raw, action=None, backend=cand.backend, error=str(err),
                                 thought=cand.thought, usage=cand.usage)
        got.append(cand)
    event = E.CandidatesProposed(node_id=node_id, candidates=[
        E.ProposedCandidate(index=offset + i, backend=c.backend, raw=c.raw,
                            action=c.action.to_args() if c.action else None, error=c.error,
                            description=c.description, thought=c.thought, usage=E.Usage.of(c.usage))
        for i, c in enumerate(got)])
    return got, event


def earlier_candidates(tree: TreeState, node_id: int) -> list[tuple[int, Candidate]]:
    """(candidate index, candidate) of the children ``node_id`` already has."""
    out = []
    for cid in tree.nodes[node_id].children:
        ch = tree.nodes[cid]
        out.append((ch.candidate if ch.candidate is not None else -1,
                    Candidate(raw=format_action(ch.action), action=ch.action, backend="earlier",
                              description=ch.description)))
    return out


# -- the two strategies -------------------------------------------------------------
class Expansion(Protocol):
    """How an expanded node's proposals become its children."""

    name: str

    def order_candidates(self, ctx: SearchContext, tree: TreeState, node_id: int, cands: list[Candidate],
                         earlier: Sequence[tuple[int, Candidate]], offset: int) -> tuple[list[int], list[E.Event]]:
        """Indices into ``cands`` (at least one valid) in the order children are created, with
        the events that decided it (their candidate indices are ``offset`` + the index into
        ``cands``).  When widening, ``earlier`` holds (candidate index, candidate) of the
        node's children so far."""
        ...

    def priors(self, config: SearchConfig, n: int) -> list[float]:
        """The initial values of ``n`` children, by rank."""
        ...


class Simulation(Protocol):
    """How a newly executed node that did not terminate the episode earns its reward."""

    name: str

    def simulate(self, ctx: SearchContext, tree: TreeState, node: Node, obs: Observation,
                 ) -> tuple[list[E.Event], float]:
        """The events recording the judgment (and rollout, if any) of ``node``, which shows
        ``obs``, and the reward to backpropagate.  ``node`` may be a value not yet in ``tree``
        (a child created in this iteration); its parent is in ``tree``."""
        ...


class RandomExpansion:
    """Vanilla's expansion: every valid proposal, duplicates kept, in a random order seeded by
    the node; equal initial values (``random_prior``)."""

    name = "random"

    def order_candidates(self, ctx: SearchContext, tree: TreeState, node_id: int, cands: list[Candidate],
                         earlier: Sequence[tuple[int, Candidate]], offset: int) -> tuple[list[int], list[E.Event]]:
        """The valid candidates' indices shuffled by the node's seed, and no events."""
        rng = random.Random(node_seed(ctx.seed, ctx.task.task_id, node_id, f"expansion{offset or ''}"))
        order = [i for i, c in enumerate(cands) if c.valid]
        rng.shuffle(order)
        return order, []

    def priors(self, config: SearchConfig, n: int) -> list[float]:
        """``config.random_prior`` for each of the ``n`` children."""
        return [config.random_prior] * n


class OrchestratedExpansion:
    """M²'s expansion (paper, section 3.2): the OrchestraAgent merges equivalent proposals
    and ranks the rest by K'-1 multiple-choice questions; initial values decrease by rank
    from ``prior_top`` to ``prior_bottom``.  Without an OrchestraAgent the order is random
    (the initial values still decrease)."""

    name = "orchestrated"

    def order_candidates(self, ctx: SearchContext, tree: TreeState, node_id: int, cands: list[Candidate],
                         earlier: Sequence[tuple[int, Candidate]], offset: int) -> tuple[list[int], list[E.Event]]:
        """The kept candidates in the orchestra's rank order, and the merge and rank events that record it."""
        orchestra = ctx.agents.orchestra
        if orchestra is None:
            return RANDOM.order_candidates(ctx, tree, node_id, cands, earlier, offset)
        obs = ctx.observation(tree, node_id)
        valid = [i for i, c in enumerate(cands) if c.valid]
        shown = [c for _, c in earlier] + [cands[i] for i in valid]
        index_of = [ci for ci, _ in earlier] + [offset + i for i in valid]  # position in ``shown`` -> index
        merged = orchestra.merge(ctx.task.intent, obs, shown)
        groups = [[index_of[j] for j in g] for g in merged.groups]
        # a group holding an earlier child is that child again; of the others, the first is kept
        kept = [valid[g[0] - len(earlier)] for g in merged.groups if all(j >= len(earlier) for j in g)]
        events: list[E.Event] = [E.CandidatesMerged(node_id=node_id, groups=groups, raw=merged.raw,
                                                    usage=E.Usage.of(merged.usage))]
        hist = history(ctx, tree, node_id)
        remaining, order, queries = kept[:], [], []
        while len(remaining) > 1:  # K-1 multiple-choice questions
            choice = orchestra.choose(ctx.task.intent, obs, hist, [cands[i] for i in remaining])
            pick = remaining[choice.index if 0 <= choice.index < len(remaining) else 0]
            queries.append(E.RankQuery(options=[offset + i for i in remaining], choice=offset + pick, raw=choice.raw,
                                       usage=E.Usage.of(choice.usage)))
            order.append(pick)
            remaining.remove(pick)
        order.extend(remaining)
        events.append(E.CandidatesRanked(node_id=node_id, order=[offset + i for i in order], queries=queries))
        return order, events

    def priors(self, config: SearchConfig, n: int) -> list[float]:
        """``n`` values falling evenly from ``prior_top`` to ``prior_bottom`` (rounded to 9 places)."""
        if n == 1:
            return [config.prior_top]
        step = (config.prior_top - config.prior_bottom) / (n - 1)
        return [round(config.prior_top - r * step, 9) for r in range(n)]


class JudgedSimulation:
    """M²'s simulation (paper, section 3.3): the JudgeAgent's outcome model, then, for an
    intermediate node, its process reward."""

    name = "judge"

    def simulate(self, ctx: SearchContext, tree: TreeState, node: Node, obs: Observation,
                 ) -> tuple[list[E.Event], float]:
        """The judgment of ``node`` with its process reward, and that reward."""
        judged = judge(ctx, tree, node, obs, process=True)
        return [judged], judged.reward


class RolloutSimulation:
    """Vanilla's simulation: the outcome model judges the node; an intermediate one is
    scored by a rollout (:func:`rollout`), whose reward the judgment then carries."""

    name = "rollout"

    def simulate(self, ctx: SearchContext, tree: TreeState, node: Node, obs: Observation,
                 ) -> tuple[list[E.Event], float]:
        """The outcome judgment (and, for an intermediate node, the rollout whose reward it takes), and the reward."""
        judged = judge(ctx, tree, node, obs, process=False)
        if judged.status != "intermediate":
            return [judged], judged.reward
        ro = rollout(ctx, tree, node, obs)
        return [ro, judged.model_copy(update={"reward": ro.reward})], ro.reward


RANDOM = RandomExpansion()
ORCHESTRATED = OrchestratedExpansion()
JUDGED = JudgedSimulation()
ROLLOUT = RolloutSimulation()

VARIANTS: dict[str, tuple[Expansion, Simulation]] = {
    "m2": (ORCHESTRATED, JUDGED),
    "orchestra": (ORCHESTRATED, ROLLOUT),
    "judge": (RANDOM, JUDGED),
    "vanilla": (RANDOM, ROLLOUT),
}


def priors(config: SearchConfig, n: int) -> list[float]:
    """The initial values of ``n`` children under ``config``'s variant."""
    return config.expansion.priors(config, n)


# -- the steps the strategies share ---------------------------------------------------
def step_into(ctx: SearchContext, tree: TreeState, node: Node) -> list[Step]:
    """The history an agent is shown at ``node``: the executed steps from the root to it, the
    last one into ``node`` itself (which need not be in ``tree`` yet)."""
    return history(ctx, tree, node.parent_id) + [
        Step(action=node.action, description=node.description, observation=ctx.observation(tree, node.parent_id))]


def execute(ctx: SearchContext, tree: TreeState, node: Node) -> tuple[list[E.Event], Observation | None]:
    """Put the environment at the node's parent, carry out the node's action, observe.
    Environment errors become events and retries; after the last retry the node fails
    (ok=False)."""
    node_id = node.node_id
    action = node.action
    args = action.to_args()  # the JSON form the events hold
    events: list[E.Event] = []
    cost = {"steps": 0, "restores": 0, "replayed_steps": 0, "device_s": 0.0}
    for attempt in range(1, ctx.config.retries + 2):
        try:
            ctx.restore(tree, node.parent_id, cost)
            step = ctx.env.execute(action)
            ctx.forget_position()
            cost["steps"] += 1
            cost["device_s"] += step.cost_s
            if not step.ok:
                events.append(E.NodeExpanded(node_id=node_id, action=args, ok=False, error=step.error,
                                             cost=_cost(cost)))
                return events, None
            obs = ctx.env.observe()
            ref = ctx.record(obs)
            snap = ctx.save_snapshot()
            ctx.at_node = node_id
            ctx.observations[node_id] = obs
            events.append(E.NodeExpanded(node_id=node_id, action=args, observation=ref, snapshot=snap,
                                         cost=_cost(cost)))
            return events, obs
        except DeviceError as err:
            ctx.forget_position()
            retry = attempt <= ctx.config.retries
            events.append(E.EnvironmentFailed(node_id=node_id, error=str(err), attempt=attempt, will_retry=retry))
            if not retry:
                events.append(E.NodeExpanded(node_id=node_id, action=args, ok=False,
                                             error=f"environment error: {err}", cost=_cost(cost)))
                return events, None
    raise AssertionError("unreachable")


def _cost(cost: dict[str, float]) -> E.EnvironmentCost:
    return E.EnvironmentCost(steps=int(cost["steps"]), restores=int(cost["restores"]),
                             replayed_steps=int(cost["replayed_steps"]), device_s=cost["device_s"])


def judge(ctx: SearchContext, tree: TreeState, node: Node, obs: Observation, *,
          process: bool, forced_terminal: bool = False) -> E.NodeJudged:
    """The JudgeAgent's outcome model, then (for an intermediate node) its process model."""
    node_id = node.node_id
    j = ctx.agents.judge
    hist = step_into(ctx, tree, node)
    out = j.outcome(ctx.task.intent, obs, hist)
    status = out.status
    if forced_terminal and status == "intermediate":
        status = "failure"  # a terminate action ends the episode; not a success means failure
    outcome = E.OutcomeJudgment(status=out.status, rationale=out.rationale, raw=out.raw, backend=j.name,
                                usage=E.Usage.of(out.usage))
    if status != "intermediate":
        return E.NodeJudged(node_id=node_id, status=status, reward=1.0 if status == "success" else 0.0,
                            outcome=outcome)
    if not process:
        return E.NodeJudged(node_id=node_id, status=status, reward=0.0, outcome=outcome)
    pj = j.process(ctx.task.intent, obs, hist)
    reward = min(1.0, max(0.0, pj.reward))
    return E.NodeJudged(node_id=node_id, status=status, reward=reward, outcome=outcome,
                        process=E.ProcessJudgmentRecord(logit_valid=pj.logit_valid, logit_invalid=pj.logit_invalid,
                                                        reward=reward, rationale=pj.rationale, raw=pj.raw,
                                                        backend=j.name, usage=E.Usage.of(pj.usage)))


def rollout(ctx: SearchContext, tree: TreeState, node: Node, obs: Observation) -> E.RolloutFinished:
    """Vanilla simulation (paper, section 4.4 and appendix A.1): the (first) InferAgent acts
    from the node, one proposal a step, until it outputs ``terminate`` or the depth limit is
    reached; then the JudgeAgent's outcome model scores the state the rollout ended in, once
    (success: reward 1, anything else: 0).  An output that does not parse or a step the
    device refuses ends the rollout with reward 0 and no judgment.

    Model calls: one per rollout step (the terminating output included) plus one judgment."""
    node_id = node.node_id
    infer = ctx.agents.proposers(1)[0]
    hist = step_into(ctx, tree, node)
    depth = node.depth
    steps: list[E.RolloutStep] = []
    calls = Usage(calls=0)
    cost = {"steps": 0, "restores": 0, "replayed_steps": 0, "device_s": 0.0}
    status, current, ended = "intermediate", obs, True
    while depth < ctx.config.max_depth:
        cand = infer.propose(ctx.task.intent, current, hist, [])
        calls = _add(calls, cand.usage)
        if cand.action is None:
            steps.append(E.RolloutStep(action=None, raw=cand.raw, description=cand.error or ""))
            status, ended = "failure", False
            break
        if cand.action.action == "terminate":
            steps.append(E.RolloutStep(action=cand.action.to_args(), raw=cand.raw, description=cand.description))
            break
        step = ctx.env.execute(cand.action)
        ctx.forget_position()
        cost["steps"] += 1
        cost["device_s"] += step.cost_s
        if not step.ok:
            steps.append(E.RolloutStep(action=cand.action.to_args(), raw=cand.raw, description=step.error or ""))
            status, ended = "failure", False
            break
        nxt = ctx.env.observe()
        steps.append(E.RolloutStep(action=cand.action.to_args(), raw=cand.raw, description=cand.description,
                                   observation=ctx.record(nxt)))
        hist = hist + [Step(action=cand.action, description=cand.description, observation=current)]
        current = nxt
        depth += 1
    if ended and steps:
        out = ctx.agents.judge.outcome(ctx.task.intent, current, hist)
        calls = _add(calls, out.usage)
        status = "success" if out.status == "success" else "failure"
    reward = 1.0 if status == "success" else 0.0
    return E.RolloutFinished(node_id=node_id, steps=steps, status=status, reward=reward, usage=E.Usage.of(calls),
                             cost=_cost(cost))


def _add(a: Usage, b: Usage) -> Usage:
    return Usage(calls=a.calls + b.calls, prompt_tokens=a.prompt_tokens + b.prompt_tokens,
                 completion_tokens=a.completion_tokens + b.completion_tokens, latency_s=a.latency_s + b.latency_s)


# -- the loop -------------------------------------------------------------------------
def iteration(ctx: SearchContext, tree: TreeState, *, expansion: Expansion | None = None,
              simulation: Simulation | None = None) -> list[E.Event]:
    """The events of one MCTS iteration (empty when no node is left to work on), with the
    variant's strategies unless others are given.  ``tree`` is read, never changed."""
    expansion = expansion or ctx.config.expansion
    simulation = simulation or ctx.config.simulation
    chosen = select(tree, ctx.config)
    if chosen is None:
        return []
    path, scores = chosen
    target = path[-1]
    events: list[E.Event] = [E.NodeSelected(node_id=target, path=path, uct=[round(s, 9) for s in scores])]
    node = tree.nodes[target]
    if node.expanded:  # an executed leaf: expansion proper (or, with children, widening)
        expanded, created = expand(ctx, tree, target, expansion)
        events.extend(expanded)
        if created is None:
            return events  # every proposal was invalid (or, widening, nothing new): nothing to try
        first = created.children[0]  # worked on as a value: the session folds the batch into the tree
        node = child_node(node, first)
        path = path + [node.node_id]
    return events + evaluate(ctx, tree, node, path, simulation)


def expand(ctx: SearchContext, tree: TreeState, node_id: int, expansion: Expansion,
           ) -> tuple[list[E.Event], E.ChildrenCreated | None]:
    """Propose K candidates at ``node_id`` and let ``expansion`` order them: the events, the
    last one creating the children (None when no candidate is left to try)."""
    node = tree.nodes[node_id]
    earlier = earlier_candidates(tree, node_id) if node.children else []
    offset = node.proposed
    cands, proposed = propose(ctx, tree, node_id, [c for _, c in earlier])
    events: list[E.Event] = [proposed]
    if not any(c.valid for c in cands):
        return events, None
    order, decided = expansion.order_candidates(ctx, tree, node_id, cands, earlier, offset)
    events.extend(decided)
    if not order:
        return events, None
    values = expansion.priors(ctx.config, len(order))
    first_id = max(tree.nodes) + 1
    created = E.ChildrenCreated(parent_id=node_id, children=[
        E.NewChild(node_id=first_id + r, candidate=offset + ci, action=cands[ci].action.to_args(),
                   description=cands[ci].description or cands[ci].action.describe(), rank=r, prior=values[r])
        for r, ci in enumerate(order)])
    return events + [created], created


def evaluate(ctx: SearchContext, tree: TreeState, node: Node, path: list[int], simulation: Simulation,
             ) -> list[E.Event]:
    """Execute ``node`` (the end of ``path``), let ``simulation`` score it, backpropagate.  A
    ``terminate`` action ends the episode: its outcome is judged, nothing simulated."""
    target = node.node_id
    events, obs = execute(ctx, tree, node)
    if obs is None:  # the device could not do it: a failed node, reward 0
        return events + [E.Backpropagated(node_id=target, reward=0.0, path=path)]
    if node.action.action == "terminate":
        judged = judge(ctx, tree, node, obs, process=False, forced_terminal=True)
        scored, reward = [judged], judged.reward
    else:
        scored, reward = simulation.simulate(ctx, tree, node, obs)
    return events + scored + [E.Backpropagated(node_id=target, reward=reward, path=path)]


__all__ = [
    "Agents",
    "Expansion",
    "JUDGED",
    "ORCHESTRATED",
    "RANDOM",
    "ROLLOUT",
    "Simulation",
    "may_widen",
    "stop_reason",
    "SearchConfig",
    "SearchContext",
    "VARIANTS",
    "dead_nodes",
    "iteration",
    "priors",
    "select",
    "uct",
]
