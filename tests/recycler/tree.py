"""A constructed tree: a stream appended by hand, with real observations of the virtual
phone (screenshots and UI trees as blobs), so the recycler reads exactly what it reads
after mining."""

from __future__ import annotations

from environments.phone import VirtualPhone, instantiate
from m2core.actions import Action
from m2store import Store
from m2store import events as E
from miner.session import UIXmlCodec

TASK = ("settings.wifi", 3)

# (node, parent, how to act: ("tap", label) | ("back",), status for the original intent)
PLAN = [
    (1, 0, ("tap", "Settings"), "intermediate"),
    (2, 0, ("tap", "Music"), "intermediate"),
    (3, 1, ("tap", "Bluetooth"), "intermediate"),
    (4, 1, ("tap", "Wi-Fi"), "success"),
    (5, 1, ("tap", "Settings"), "intermediate"),  # the title: nothing changes
    (6, 3, ("back",), "intermediate"),
    (7, 2, ("tap", "Golden Hour"), "intermediate"),
    (8, 7, ("tap", "Like"), "intermediate"),
    (9, 0, ("tap", "Mail"), "intermediate"),
    (10, 9, ("tap", "Compose"), "intermediate"),
    (11, 0, ("tap", "Music"), "intermediate"),  # a second way to the same screen
    (12, 0, ("tap", "Calendar"), "intermediate"),  # an opening no longer path goes through
    (13, 10, ("tap", "To"), "intermediate"),  # a field tapped: still the same page
    (14, 1, ("tap", "Display"), "intermediate"),  # a page of the app
    (15, 14, ("tap", "Font size"), "intermediate"),  # a dialog that waits for a choice
    (16, 11, ("tap", "Golden Hour"), "intermediate"),  # what node 7 did, by the second way
]


def _ref(store: Store, codec: UIXmlCodec, obs) -> E.ObservationRef:
    return E.ObservationRef(screenshot=store.put_blob(obs.screenshot), ui=store.put_blob(codec.encode_ui(obs)),
                            ui_hash=obs.ui_hash(), width=obs.width, height=obs.height,
                            foreground_app=obs.foreground_app, image_format=obs.image_format)


def _action(obs, how) -> tuple[Action, str]:
    if how[0] == "back":
        return Action(action="system_button", button="Back"), "press Back"
    label = how[1]
    found = [e for e in obs.elements if e.label == label]
    el = next((e for e in found if e.clickable), found[0])  # a title is not clickable: a tap that does nothing
    return Action(action="click", coordinate=el.center), f"click '{label}'"


def build(store: Store, tree_id: str = "t-constructed", plan=PLAN, finish: bool = True) -> str:
    """Append the constructed tree to ``store``; returns its id."""
    task = instantiate(*TASK[:1], seed=TASK[1])
    phone = VirtualPhone(seed=0)
    codec = UIXmlCodec()
    root = phone.reset(task)
    snaps = {0: phone.snapshot()}
    obs_of = {0: root}
    paths = {0: [0]}
    v = store.append(tree_id, 0, [E.TreeStarted(intent=task.intent, task=task.to_dict(), seed=0,
                                                environment={"kind": "virtual-phone"},
                                                root=_ref(store, codec, root), snapshot=None)]).version
    successes = []
    for nid, parent, how, status in plan:
        phone.restore(snaps[parent])
        action, desc = _action(obs_of[parent], how)
        phone.execute(action)
        obs = phone.observe()
        snaps[nid], obs_of[nid] = phone.snapshot(), obs
        paths[nid] = paths[parent] + [nid]
        reward = 1.0 if status == "success" else 0.5
        if status == "success":
            successes.append(nid)
        batch = [
            E.NodeSelected(node_id=parent, path=paths[parent]),
            E.ChildrenCreated(parent_id=parent, children=[E.NewChild(
                node_id=nid, candidate=0, action=action.to_args(), description=desc, rank=0, prior=0.5)]),
            E.NodeExpanded(node_id=nid, action=action.to_args(), observation=_ref(store, codec, obs)),
            E.NodeJudged(node_id=nid, status=status, reward=reward),
            E.Backpropagated(node_id=nid, reward=reward, path=paths[nid]),
        ]
        v = store.append(tree_id, v, batch).version
    if finish:
        store.append(tree_id, v, [E.TreeFinished(outcome="success" if successes else "budget",
                                                 success_nodes=successes,
                                                 best_path=paths[successes[0]] if successes else [0])])
    return tree_id
