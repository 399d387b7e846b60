"""Datasets out of the log: trajectories read from a store, written in the formats users train on.

Reading (:func:`read_trajectories`) takes the **success** trajectories of the ``trajectories``
view (every root-to-node path whose last node the JudgeAgent judged ``success``; with
``include_recycled`` also the ``source = 'recycled'`` rows the intent recycler adds), joins
each step with what the log knows about it — the candidate's thought (``candidates`` joined
on the child's candidate index), the UI element the action hit (the step's UI blob parsed
with :func:`miner.uitree.parse_uiautomator_xml`, then :func:`miner.environment.element_at`)
— and, for the preference and judge formats, the **wrong branches** beside each step:
siblings that were executed and judged ``failure``, could not be executed, or got a process
reward below :data:`REJECT_BELOW`, and candidates that did not parse.

Writing (:func:`export`) goes to a temporary directory beside ``out`` that is renamed into
place only when everything is written: an error leaves nothing half-written.  Screenshots
and UI dumps are copied (or hard-linked, ``link=True``) from the blob store under their
sha256 names, so paths inside the dataset are relative and two exports of the same store
are byte-identical (records are ordered by tree id and node id; nothing time-dependent is
written).

Splits are by **tree** by default (every trajectory of a tree in the same split: siblings
and shared prefixes show the same screens) or by trajectory, decided by a hash of the seed
and the key, so a tree keeps its split when the store grows.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterable, Sequence

import orjson

import recycler.events  # noqa: F401  (the recycling catalog: recycled trajectories come from its projection)
from m2store import Store

# A sibling whose process reward is below this was judged off track ("invalid").
REJECT_BELOW = 0.5
FORMAT_VERSION = 1
_SPLIT_NAME = re.compile(r"^[A-Za-z0-9_-]+$")


class ExportError(ValueError):
    """A request the user must change (bad filter, bad split, existing output); one line."""


# -- what is read ---------------------------------------------------------------------
@dataclass(frozen=True)
class Screen:
    """One recorded observation: blob names and screen facts (no pixels)."""

    screenshot: str
    ui: str | None
    ui_hash: str | None
    width: int
    height: int
    foreground_app: str
    image_format: str

    @classmethod
    def from_ref(cls, ref: dict[str, Any]) -> "Screen":
        return cls(screenshot=ref["screenshot"], ui=ref.get("ui"), ui_hash=ref.get("ui_hash"),
                   width=int(ref["width"]), height=int(ref["height"]),
                   foreground_app=ref.get("foreground_app") or "", image_format=ref.get("image_format") or "png")


@dataclass(frozen=True)
class Branch:
    """A wrong branch beside a step: an executed sibling judged off track, or an invalid candidate."""

    kind: str  # "failed" (judged failure / could not execute), "low_reward", "invalid_candidate"
    node_id: int | None
    action: dict[str, Any] | None
    description: str
    thought: str
    raw: str
    status: str | None
    reward: float | None
    result: Screen | None  # the screen after the sibling's action (None: not executed / no change)


@dataclass(frozen=True)
class Step:
    index: int
    node_id: int | None  # the node the action led to (None for the closing terminate)
    screen: Screen  # the screen the action was taken on
    action: dict[str, Any]  # mobile_use arguments, device pixels
    description: str
    thought: str
    element: dict[str, Any] | None  # the UI element hit, where known
    closing: bool = False  # the terminate(success) added on the screen the judge found successful
    wrong: tuple[Branch, ...] = ()


@dataclass(frozen=True)
class Trajectory:
    id: str
    tree_id: str
    node_id: int
    source: str
    intent: str
    app: str | None
    task_id: str | None
    template: str | None
    task_length: int | None
    path: tuple[int, ...]
    steps: tuple[Step, ...]
    final: Screen
    split: str

    @property
    def width(self) -> int:
        return self.steps[0].screen.width if self.steps else self.final.width

    @property
    def height(self) -> int:
        return self.steps[0].screen.height if self.steps else self.final.height

    @property
    def actions(self) -> list[Step]:
        """The executed steps (without the closing terminate)."""
        return [s for s in self.steps if not s.closing]


# -- options --------------------------------------------------------------------------
@dataclass(frozen=True)
class Split:
    names: tuple[str, ...]
    fractions: tuple[float, ...]

    @classmethod
    def parse(cls, spec: str | None) -> "Split | None":
        """``"train=0.9,test=0.1"`` (fractions summing to 1)."""
        if spec is None or not spec.strip():
            return None
        names, fracs = [], []
        for part in spec.split(","):
            name, eq, value = part.strip().partition("=")
            name = name.strip()
            if not eq or not _SPLIT_NAME.match(name):
                raise ExportError(f"bad split {part.strip()!r}; write NAME=FRACTION pairs, e.g. train=0.9,test=0.1")
            try:
                f = float(value)
            except ValueError:
                raise ExportError(f"split {name}: {value.strip()!r} is not a number") from None
            if not 0 < f <= 1:
                raise ExportError(f"split {name}: fraction must be in (0, 1], not {value.strip()}")
            if name in names:
                raise ExportError(f"split {name!r} is named twice")
            names.append(name)
            fracs.append(f)
        if abs(sum(fracs) - 1.0) > 1e-6:
            raise ExportError(f"split fractions sum to {sum(fracs):g}, not 1")
        return cls(tuple(names), tuple(fracs))

    def assign(self, key: str, seed: int) -> str:
        u = int(hashlib.sha256(f"{seed}\x00{key}".encode()).hexdigest()[:16], 16) / float(1 << 64)
        acc = 0.0
        for name, f in zip(self.names, self.fractions):
            acc += f
            if u < acc:
                return name
        return self.names[-1]

    def spec(self) -> str:
        return ",".join(f"{n}={f:g}" for n, f in zip(self.names, self.fractions))


DEFAULT_SPLIT_NAME = "data"


@dataclass(frozen=True)
class ExportOptions:
    trees: tuple[str, ...] = ()  # tree ids (or unique prefixes)
    apps: tuple[str, ...] = ()
    since: str | None = None  # a seq (integer) or an ISO timestamp: trajectories completed after it
    include_recycled: bool = False
    include_simulated: bool = False  # trees mined with the simulated backend (agents that read ground truth)
    split: Split | None = None
    split_by: str = "tree"  # tree | trajectory
    seed: int = 0
    link: bool = False  # hard-link screenshots instead of copying them
    terminate: bool = True  # close each success trajectory with terminate(success)
    min_pixels: int | None = None  # the model's image limits (coordinates in SFT targets)
    max_pixels: int | None = None
    force: bool = False  # replace an existing output directory


def parse_since(value: str | None) -> tuple[str, Any] | None:
    """("seq", int) or ("time", aware datetime)."""
    if value is None or not str(value).strip():
        return None
    v = str(value).strip()
    if re.fullmatch(r"\d+", v):
        return ("seq", int(v))
    try:
        t = datetime.fromisoformat(v.replace("Z", "+00:00"))
    except ValueError:
        raise ExportError(f"--since {v!r} is neither a seq (an integer) nor an ISO timestamp such as 2026-01-31T12:00:00Z") from None
    if t.tzinfo is None:
        t = t.replace(tzinfo=timezone.utc)
    return ("time", t)


# -- reading --------------------------------------------------------------------------
def _json(v: Any) -> Any:
    if isinstance(v, str):
        return orjson.loads(v)
    return v


class _UICache:
    """Parsed UI dumps by blob name (many steps share a screen)."""

    def __init__(self, store: Store, limit: int = 4096):
        self.store, self.limit, self.cache = store, limit, {}

    def elements(self, digest: str | None):
        from miner.uitree import UITreeError, parse_uiautomator_xml

        if not digest:
            return None
        hit = self.cache.get(digest)
        if hit is None:
            try:
                hit = parse_uiautomator_xml(self.store.get_blob(digest))
            except UITreeError:
                hit = ()
            if len(self.cache) >= self.limit:
                self.cache.clear()
            self.cache[digest] = hit
        return hit


def element_hit(action: dict[str, Any], elements: Sequence[Any] | None) -> dict[str, Any] | None:
    """The element an action acts on: the smallest clickable (long-clickable, scrollable)
    element under its point, or the focused field for ``type``; None where unknown."""
    from miner.environment import element_at

    if not elements:
        return None
    kind = action.get("action")
    el = None
    if kind in ("click", "long_press", "swipe") and action.get("coordinate"):
        x, y = (int(v) for v in action["coordinate"])
        wants = {"click": ("clickable",), "long_press": ("long_clickable", "clickable"),
                 "swipe": ("scrollable",)}[kind]
        for want in wants:
            el = element_at(elements, x, y, want)
            if el is not None:
                break
    elif kind == "type":
        el = next((e for e in elements if e.focused and e.editable), None) or \
            next((e for e in elements if e.focused), None)
    if el is None:
        return None
    return {"bounds": list(el.bounds), "text": el.text, "content_desc": el.content_desc,
            "resource_id": el.resource_id, "class_name": el.class_name}


def _resolve_trees(store: Store, prefixes: Iterable[str]) -> list[str]:
    from m2store.errors import UnknownTree

    out = []
    for p in prefixes:
        try:
            out.append(store.resolve_tree(p))
        except UnknownTree as err:
            raise ExportError(str(err)) from None
    return out


def read_trajectories(store: Store, opts: ExportOptions = ExportOptions(), *, branches: bool = False) -> list[Trajectory]:
    """The selected success trajectories, ordered by (tree id, node id, source, intent).

    ``branches``: also read each step's wrong branches (preference and judge formats).
    The store's projections must be current (``m2store.projections.refresh``)."""
    where = ["(t.status = 'success'" + (" OR t.source = 'recycled')" if opts.include_recycled else ")")]
    params: list[Any] = []
    if not opts.include_recycled:
        where.append("t.source = 'mined'")
    if not opts.include_simulated:  # see miner.agents.simulated: such trees measure the search, not data
        where.append("NOT coalesce(TRY_CAST(p.agents ->> '$.simulated' AS BOOLEAN), false)")
    if opts.trees:
        ids = _resolve_trees(store, opts.trees)
        where.append("t.tree_id IN (SELECT unnest(?))")
        params.append(ids)
    if opts.apps:
        known = {r[0] for r in store.con.execute("SELECT DISTINCT task ->> '$.app' FROM proj_trees").fetchall()}
        bad = [a for a in opts.apps if a not in known]
        if bad:
            have = ", ".join(sorted(a for a in known if a)) or "none"
            raise ExportError(f"no trees of app {bad[0]!r} in the store; apps present: {have}")
        where.append("(p.task ->> '$.app') IN (SELECT unnest(?))")
        params.append(list(opts.apps))
    since = parse_since(opts.since)
    join_since = ""
    if since is not None:
        # a mined trajectory is complete when its last node was executed; a recycled one when
        # the recycler verified it (an event that comes later, in the same stream)
        done_types = "'node_expanded'" + (", 'trajectory_recycled'" if opts.include_recycled else "")
        join_since = (
            "JOIN (SELECT stream_id AS tree_id, CAST(payload ->> '$.node_id' AS INTEGER) AS node_id, "
            "CASE type WHEN 'node_expanded' THEN 'mined' ELSE 'recycled' END AS source, "
            f"max(seq) AS done_seq, max(recorded_at) AS done_at FROM events WHERE type IN ({done_types}) "
            "GROUP BY ALL) x USING (tree_id, node_id, source)")
        if since[0] == "seq":
            where.append("x.done_seq > ?")
        else:
            where.append("x.done_at > ?")
        params.append(since[1])
    query = f"""
        SELECT t.tree_id, t.node_id, t.source, t.intent, t.path, t.actions, t.descriptions, t.observations,
               p.task ->> '$.app', p.task ->> '$.task_id', p.task ->> '$.template',
               TRY_CAST(p.task ->> '$.length' AS INTEGER)
        FROM trajectories t LEFT JOIN proj_trees p USING (tree_id) {join_since}
        WHERE {' AND '.join(where)}
        ORDER BY t.tree_id, t.node_id, t.source, t.intent"""
    rows = store.con.execute(query, params).fetchall()
    tree_ids = sorted({r[0] for r in rows})
    nodes = _node_facts(store, tree_ids, branches)
    invalid = _invalid_candidates(store, tree_ids) if branches else {}
    ui = _UICache(store)
    recycled_seen: dict[tuple[str, int], int] = {}
    out = []
    for (tree_id, node_id, source, intent, path, actions, descriptions, observations,
         app, task_id, template, task_length) in rows:
        path = [int(p) for p in path]
        acts = [_json(a) for a in actions]
        obs = [Screen.from_ref(_json(o)) for o in observations]
        if source == "mined":
            tid = f"{tree_id}:{node_id}"
        else:
            k = recycled_seen.get((tree_id, node_id), 0)
            recycled_seen[(tree_id, node_id)] = k + 1
            tid = f"{tree_id}:{node_id}:{source}:{hashlib.sha256((intent or '').encode()).hexdigest()[:8]}"
            if k:
                tid += f":{k}"
        steps = []
        for i, a in enumerate(acts):
            child = path[i + 1] if i + 1 < len(path) else None
            facts = nodes.get((tree_id, child), {}) if child is not None else {}
            wrong: tuple[Branch, ...] = ()
            # the candidates' thoughts and the judge's verdicts on siblings were about the
            # mined intent: a recycled trajectory (another intent) keeps neither
            mined = source == "mined"
            if branches and mined:
                wrong = _wrong_branches(nodes, invalid, tree_id, path[i], child, obs[i])
            steps.append(Step(index=i, node_id=child, screen=obs[i], action=a,
                              description=(descriptions[i] if i < len(descriptions) else "") or "",
                              thought=(facts.get("thought") or "") if mined else "",
                              element=element_hit(a, ui.elements(obs[i].ui)), wrong=wrong))
        final = obs[len(acts)] if len(obs) > len(acts) else obs[-1]
        if opts.terminate:
            steps.append(Step(index=len(acts), node_id=None, screen=final,
                              action={"action": "terminate", "status": "success"},
                              description="the task is complete", thought="", element=None, closing=True))
        split_key = tree_id if opts.split_by == "tree" else tid
        split = opts.split.assign(split_key, opts.seed) if opts.split else DEFAULT_SPLIT_NAME
        out.append(Trajectory(id=tid, tree_id=tree_id, node_id=int(node_id), source=source, intent=intent or "",
                              app=app, task_id=task_id, template=template, task_length=task_length,
                              path=tuple(path), steps=tuple(steps), final=final, split=split))
    return out


def _node_facts(store: Store, tree_ids: list[str], branches: bool) -> dict[tuple[str, int], dict[str, Any]]:
    """Per node: the thought of its candidate and (for branches) its judgment and children."""
    if not tree_ids:
        return {}
    rows = store.con.execute("""
        WITH c AS (
            SELECT tree_id, node_id AS parent_id, candidate, arg_max(thought, seq) AS thought, arg_max(raw, seq) AS raw
            FROM candidates WHERE tree_id IN (SELECT unnest(?)) GROUP BY ALL)
        SELECT n.tree_id, n.node_id, n.parent_id, n.action, n.description, n.expanded, n.ok, n.status,
               n.reward, n.observation, c.thought, c.raw
        FROM proj_nodes n LEFT JOIN c ON c.tree_id = n.tree_id AND c.parent_id = n.parent_id AND c.candidate = n.candidate
        WHERE n.tree_id IN (SELECT unnest(?))
        ORDER BY n.tree_id, n.node_id""", [tree_ids, tree_ids]).fetchall()
    out: dict[tuple[str, int], dict[str, Any]] = {}
    for tree_id, node_id, parent_id, action, desc, expanded, ok, status, reward, obs, thought, raw in rows:
        f: dict[str, Any] = {"thought": thought, "parent": parent_id}
        if branches:
            # action and observation stay JSON text: only wrong branches need them parsed
            f.update(action=action, description=desc or "", expanded=expanded, ok=ok, status=status,
                     reward=reward, observation=obs, raw=raw or "", children=[])
        out[(tree_id, node_id)] = f
    if branches:
        for (tree_id, node_id), f in out.items():
            if f["parent"] is not None and (tree_id, f["parent"]) in out:
                out[(tree_id, f["parent"])]["children"].append(node_id)
    return out


def _invalid_candidates(store: Store, tree_ids: list[str]) -> dict[tuple[str, int], list[dict[str, Any]]]:
    if not tree_ids:
        return {}
    rows = store.con.execute("""
        SELECT tree_id, node_id, candidate, raw, error, thought FROM candidates
        WHERE NOT valid AND tree_id IN (SELECT unnest(?)) ORDER BY tree_id, node_id, seq, candidate""",
                             [tree_ids]).fetchall()
    out: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for tree_id, node_id, cand, raw, error, thought in rows:
        out.setdefault((tree_id, node_id), []).append({"raw": raw or "", "error": error or "", "thought": thought or ""})
    return out


def _wrong_branches(nodes, invalid, tree_id: str, parent: int, chosen: int | None, screen: Screen) -> tuple[Branch, ...]:
    p = nodes.get((tree_id, parent))
    out: list[Branch] = []
    if p is not None:
        for sib in sorted(p["children"]):
            if sib == chosen:
                continue
            s = nodes[(tree_id, sib)]
            if not s["expanded"] or s["action"] is None:
                continue
            if s["ok"] is False or s["status"] == "failure":
                kind = "failed"
            elif s["status"] == "intermediate" and s["reward"] is not None and s["reward"] < REJECT_BELOW:
                kind = "low_reward"
            else:
                continue
            result = Screen.from_ref(_json(s["observation"])) if s["observation"] else None
            out.append(Branch(kind=kind, node_id=sib, action=_json(s["action"]), description=s["description"],
                              thought=s["thought"] or "", raw=s["raw"], status=s["status"] if s["ok"] is not False else "failure",
                              reward=s["reward"], result=result))
    for c in invalid.get((tree_id, parent), []):
        out.append(Branch(kind="invalid_candidate", node_id=None, action=None, description="", thought=c["thought"],
                          raw=c["raw"], status=None, reward=None, result=None))
    return tuple(out)


# -- writing --------------------------------------------------------------------------
class DatasetWriter:
    """Files of one export, in a temporary directory until :meth:`commit`."""

    def __init__(self, store: Store, out: Path, *, link: bool = False, force: bool = False):
        self.store, self.out, self.link, self.force = store, Path(out), link, force
        if self.out.exists() and not self.out.is_dir():
            raise ExportError(f"{self.out} is a file; give a directory to export into")
        if self.out.exists() and any(self.out.iterdir()) and not force:
            raise ExportError(f"{self.out} already exists and is not empty; choose a new directory or pass --force to replace it")
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.tmp-", dir=self.out.parent))
        self._written: dict[str, str] = {}
        self.files: list[str] = []
        self.empty: list[str] = []  # files of empty splits, not written

    # blobs under their sha256 names: identical across exports, shared by steps
    def blob(self, digest: str, folder: str, ext: str) -> str:
        rel = f"{folder}/{digest}.{ext}"
        if rel in self._written:
            return rel
        target = self.tmp / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        data = self.store.get_blob(digest)  # verified against its sha256
        if self.link:
            try:
                os.link(self.store.blobs.path(digest), target)
            except OSError:
                target.write_bytes(data)
        else:
            target.write_bytes(data)
        self._written[rel] = rel
        return rel

    def screenshot(self, screen: Screen) -> str:
        ext = "jpg" if screen.image_format in ("jpeg", "jpg") else screen.image_format
        return self.blob(screen.screenshot, "images", ext)

    def ui(self, screen: Screen) -> str | None:
        return self.blob(screen.ui, "ui", "xml") if screen.ui else None

    def abspath(self, rel: str) -> Path:
        """Where a file written so far lies now (before commit: inside the temporary directory)."""
        return self.tmp / rel

    def jsonl(self, name: str, records: Iterable[dict[str, Any]]) -> int:
        n = 0
        path = self.tmp / name
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "w", encoding="utf-8", newline="\n") as f:
            for r in records:
                f.write(dumps(r) + "\n")
                n += 1
        if n == 0:  # an empty JSON-lines file breaks datasets.load_dataset: leave it out
            path.unlink()
            self.empty.append(name)
            return 0
        self.files.append(name)
        return n

    def json(self, name: str, obj: Any) -> None:
        path = self.tmp / name
        path.write_text(json.dumps(obj, ensure_ascii=False, indent=2, sort_keys=False) + "\n", encoding="utf-8")
        self.files.append(name)

    def commit(self) -> None:
        for f in self.tmp.rglob("*"):
            if f.is_file():
                with open(f, "rb") as fh:
                    os.fsync(fh.fileno())
        old = None
        if self.out.exists():
            old = self.out.with_name(f".{self.out.name}.old-{os.getpid()}")
            os.replace(self.out, old)
        os.replace(self.tmp, self.out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)

    def abort(self) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True)


def dumps(obj: Any) -> str:
    """One JSON line (UTF-8 text as is, keys in insertion order: deterministic)."""
    return orjson.dumps(obj).decode("utf-8")


@dataclass
class ExportReport:
    format: str
    out: str
    trajectories: int
    records: dict[str, int] = field(default_factory=dict)  # file -> records
    files: list[str] = field(default_factory=list)
    last_seq: int = 0
    empty: list[str] = field(default_factory=list)  # files of empty splits (not written)

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def export(store: Store, fmt: str, out: str | os.PathLike[str], opts: ExportOptions = ExportOptions()) -> ExportReport:
    """Write the selected trajectories of ``store`` as ``fmt`` into the directory ``out``."""
    from trainer import formats

    if fmt not in formats.FORMATS:
        raise ExportError(f"unknown format {fmt!r}; choose one of {', '.join(formats.FORMATS)}")
    spec = formats.FORMATS[fmt]
    if opts.split_by not in ("tree", "trajectory"):
        raise ExportError(f"--split-by must be tree or trajectory, not {opts.split_by!r}")
    if opts.split is None and spec.default_split:
        opts = _replace(opts, split=Split.parse(spec.default_split))
    trajs = read_trajectories(store, opts, branches=spec.branches)
    writer = DatasetWriter(store, Path(out), link=opts.link, force=opts.force)
    try:
        records = {name: n for name, n in spec.write(trajs, writer, opts).items() if n}
        report = ExportReport(format=fmt, out=str(out), trajectories=len(trajs), records=records,
                              files=sorted(writer.files + ["manifest.json"]), last_seq=store.last_seq,
                              empty=sorted(writer.empty))
        writer.json("manifest.json", {
            "m2_export": FORMAT_VERSION, "format": fmt, "trajectories": len(trajs), "records": records,
            "empty": sorted(writer.empty),
            "store_last_seq": store.last_seq, "split": opts.split.spec() if opts.split else None,
            "split_by": opts.split_by, "seed": opts.seed, "include_recycled": opts.include_recycled,
            "trees": list(opts.trees), "apps": list(opts.apps), "since": opts.since, "terminate": opts.terminate,
            "min_pixels": opts.min_pixels, "max_pixels": opts.max_pixels,
        })
        writer.commit()
    except BaseException:
        writer.abort()
        raise
    return report


def _replace(opts: ExportOptions, **kw: Any) -> ExportOptions:
    import dataclasses

    return dataclasses.replace(opts, **kw)


def by_split(trajs: Sequence[Trajectory], opts: ExportOptions) -> dict[str, list[Trajectory]]:
    """Trajectories by split, every named split present (an empty split still gets its file)."""
    names = opts.split.names if opts.split else (DEFAULT_SPLIT_NAME,)
    out: dict[str, list[Trajectory]] = {n: [] for n in names}
    for t in trajs:
        out[t.split].append(t)
    return out


__all__ = [
    "Branch", "DatasetWriter", "ExportError", "ExportOptions", "ExportReport", "REJECT_BELOW", "Screen",
    "Split", "Step", "Trajectory", "by_split", "element_hit", "export", "parse_since", "read_trajectories",
]
