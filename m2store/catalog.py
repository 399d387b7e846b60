"""Streams and their catalogs: which event classes a stream holds, and its one reducer.

The store knows streams and events only.  What an event *means* is its stream's reducer, a
``functools.singledispatch`` over the stream's event classes (as pyeventsourcing's
functional aggregates do).  A :class:`Catalog` names a stream kind, its event classes and
its reducer; the package that owns the stream registers it once, at import, with
:func:`register`:

============  ===========================================  ==============================
catalog       its events live in                           registered by
============  ===========================================  ==============================
``tree``      a tree's stream (``t-…``)                    :mod:`m2store.reducer`
``run``       a mining run's stream (``run:<id>``)         :mod:`m2store.runs`
``recycling`` a finished tree's stream, after its end      :mod:`recycler.events`
``loop``      ``loop:<id>`` / ``loop``                     :mod:`trainer.events`
============  ===========================================  ==============================

A reducer dispatches on the event's class: a recorded event is parsed into its class once
(:func:`typed`, after upcasting; for a fold of the log :func:`shallow`, the event object
alone, its nested parts read with :func:`part` as the payload holds them).  A stream's reducer ignores
events of other catalogs that share its stream id (the tree's state never depends on
recycling), so every process folds a stream to the same state whatever it imported.

Every catalog folds with the same three calls, :meth:`Catalog.apply`, :meth:`Catalog.fold`
and :meth:`Catalog.commit`, and every handler has one signature,
``handler(event, state, recorded) -> tuple[int, ...] | None`` (the node ids it changed,
kept as ``state.last_touched``).  A stream's state has ``stream_id``, ``version``,
``last_seq`` and ``last_touched``.
"""

from __future__ import annotations

import gc
import types
import typing
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Iterator

from pydantic import BaseModel

from m2store import events as E
from m2store.errors import InvalidEvent


@dataclass(frozen=True)
class Catalog:
    """A stream kind: its event classes and the reducer that gives them their meaning.

    ``reducer`` is a ``functools.singledispatch`` over ``events``, each handler
    ``handler(event, state, recorded) -> tuple[int, ...] | None``; ``state(stream_id)`` makes
    a stream's empty state.  :meth:`apply` is the one fold step of every catalog."""

    name: str
    events: tuple[type[E.Event], ...]
    reducer: Callable[..., Any]  # the singledispatch function over ``events``
    doc: str = ""
    # a projection of its own, beside the trees' (m2store.projections.refresh calls it):
    # ``projection(store)`` catches its tables up with the log, in its own checkpoint
    projection: Callable[[Any], Any] | None = None
    # its part of ``m2 db verify``: ``verify(store, stream_id, events, problems)``
    verify: Callable[[Any, str, list, list[str]], None] | None = None
    state: Callable[[str], Any] | None = None  # a stream's empty state, from its id
    # how a recorded event becomes its class for the handlers (typed, or shallow for a fold of the log)
    read: Callable[[Any], E.Event] | None = None
    # ``envelope(state, recorded, own)``, before every event of the stream (``own``: one of this
    # catalog's): checks that it can follow (raises InvalidStream) and folds what the state
    # holds below its own (the recycling state's tree); returns the node ids an event of
    # another catalog changed.  None: every event of the stream must be one of the catalog's.
    envelope: Callable[[Any, Any, bool], tuple[int, ...]] | None = None
    # ``after(event, state)``, after each of its own events' handler (the tree's counters of usage)
    after: Callable[[E.Event, Any], None] | None = None
    # whether apply records ``version`` and ``last_seq`` (False: the envelope's fold below does)
    positions: bool = True
    _handlers: dict = field(default_factory=dict, compare=False, repr=False)
    _own: frozenset = field(default=frozenset(), init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_own", frozenset(cls.TYPE for cls in self.events))

    @property
    def types(self) -> frozenset[str]:
        """The type names of the catalog's own events."""
        return self._own

    def handler(self, cls: type) -> Callable[..., Any]:
        """The reducer's handler of an event class (looked up in its registry once: a call
        through the singledispatch wrapper cost a frame per event)."""
        h = self._handlers.get(cls)
        if h is None:
            h = self._handlers[cls] = self.reducer.dispatch(cls)
        return h

    def apply(self, state: Any, recorded: Any, event: E.Event | None = None) -> Any:
        """Fold one recorded event (anything with ``type``, ``version``, ``seq`` and a payload
        or a typed ``event``) into ``state``, in place, and return it; ``event``: the event
        already parsed (:func:`typed` or :func:`shallow`), for a caller that reads it too."""
        own = recorded.type in self._own
        envelope = self.envelope
        touched = envelope(state, recorded, own) if envelope is not None else ()
        if own or envelope is None:
            if event is None:
                event = (self.read or typed)(recorded)
            cls = event.__class__
            touched = (self._handlers.get(cls) or self.handler(cls))(event, state, recorded)
            if self.after is not None:
                self.after(event, state)
        state.last_touched = touched or ()
        if self.positions:
            state.version = recorded.version
            state.last_seq = recorded.seq
        return state

    def fold(self, events: Iterable[Any], stream_id: str | None = None, state: Any | None = None) -> Any:
        """Fold a stream (in version order) into its state, continuing ``state`` if given."""
        it = iter(events)
        with without_gc():
            if state is None:
                first = next(it, None)
                state = self.state(stream_id or (first.stream_id if first is not None else ""))
                if first is None:
                    return state
                self.apply(state, first)
            for ev in it:
                self.apply(state, ev)
        return state

    def commit(self, state: Any, first_seq: int, batch: Iterable[E.Event], run_id: str | None = None) -> Any:
        """Fold a batch just appended at ``first_seq`` (its typed events, no round trip)."""
        for i, ev in enumerate(batch):
            self.apply(state, E.RecordedEvent.committed(first_seq + i, state.stream_id, state.version + 1, ev, run_id),
                       ev)
        return state


@contextmanager
def without_gc() -> Iterator[None]:
    """A fold builds many small objects and no reference cycles: the cyclic garbage
    collector would only rescan the growing state again and again (it halved a fold's speed)."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


_CATALOGS: dict[str, Catalog] = {}
_BY_TYPE: dict[str, Catalog] = {}


def register(catalog: Catalog) -> Catalog:
    """Register a stream's catalog (its classes go into :data:`m2store.events.CATALOG`).

    Registering the same catalog again is a no-op; another catalog claiming a registered
    name or event type is an error."""
    known = _CATALOGS.get(catalog.name)
    if known is not None:
        if known.events != catalog.events:
            raise ValueError(f"catalog {catalog.name!r} is already registered with other events")
        return known
    for cls in catalog.events:
        other = _BY_TYPE.get(cls.TYPE)
        if other is not None:
            raise ValueError(f"event type {cls.TYPE!r} already belongs to catalog {other.name!r}")
    for cls in catalog.events:
        E.register(cls)
        _BY_TYPE[cls.TYPE] = catalog
    _CATALOGS[catalog.name] = catalog
    return catalog


def catalogs() -> dict[str, Catalog]:
    """Every registered catalog by name (a copy of the registry)."""
    return dict(_CATALOGS)


def catalog_of(event_type: str) -> Catalog | None:
    """The catalog an event type belongs to (None: no registered catalog has it)."""
    return _BY_TYPE.get(event_type)


def typed(event: Any) -> E.Event:
    """A recorded event (or a typed one) as its event class: parsed once, after upcasting.

    Payloads were validated when they were appended, so a complete payload is only built
    into its objects, not validated again (a fold would spend most of its time there); one
    that lacks fields (written before a field with a default was added) is validated.  The
    objects built share the payload's plain values, and carry no ``event_id`` (the recorded
    envelope has it; :meth:`RecordedEvent.typed` gives a validated event with it)."""
    return _built(event, _BUILDERS, _builder)


_Recorded = E.RecordedEvent


def _built(event: Any, builders: dict, make: Any) -> E.Event:
    """``event`` as its class, by the builder ``builders`` holds for it (made by ``make``)."""
    if event.__class__ is _Recorded:  # its fields by index: no property call per field
        done, kind, payload = event[8], event[4], event[5]
    elif isinstance(event, E.Event):
        return event
    else:
        done, kind, payload = event.event, event.type, None
    if done is not None:
        return done
    cls = E.CATALOG.get(kind)
    if cls is None:
        raise InvalidEvent(f"unknown event type {kind!r}: no registered catalog holds it")
    build = builders.get(cls)
    if build is None:
        build = make(cls)
    return build(event.payload if payload is None else payload)


def shallow(event: Any) -> E.Event:
    """A recorded event as its class for a fold: the event object itself, its nested parts
    (a candidate, a usage, an observation) as the payload holds them — plain dicts, read
    with :func:`part` — or as built, for an event folded as committed.

    The tree's reducer, replay and the projection's rows read events this way: building
    each nested model was most of the cost of folding the log (~3.5 objects an event)."""
    return _built(event, _SHALLOW, _shallow_builder)


def part(value: Any, name: str) -> Any:
    """A field of an event's nested part, whether built (a model) or as the payload holds it."""
    return value[name] if value.__class__ is dict else getattr(value, name)


_SHALLOW: dict[type, Callable[[dict[str, Any]], Any]] = {}


def _shallow_builder(cls: type[BaseModel]) -> Callable[[dict[str, Any]], Any]:
    names = frozenset(name for name, f in cls.model_fields.items() if not f.exclude)
    size, validate, new = len(names), cls.model_validate, object.__new__
    set_dict, set_fields, set_extra, set_private = (_SETTERS[k] for k in ("_dict", "_fields_set", "_extra", "_private"))

    def build(d: dict[str, Any]) -> Any:
        if len(d) != size:  # an older payload, without a field added since: defaults by validation
            return validate(d)
        obj = new(cls)
        set_dict(obj, d)
        set_fields(obj, names)
        set_extra(obj, None)
        set_private(obj, None)
        return obj

    _SHALLOW[cls] = build
    return build


_BUILDERS: dict[type, Callable[[dict[str, Any]], Any]] = {}


# what pydantic's own construction sets on a model, written through the slots' descriptors
# (no lookup by name: a third less than object.__setattr__)
_SETTERS = {alias: BaseModel.__dict__[slot].__set__ for alias, slot in (
    ("_dict", "__dict__"), ("_fields_set", "__pydantic_fields_set__"), ("_extra", "__pydantic_extra__"),
    ("_private", "__pydantic_private__"))}


def _builder(cls: type[BaseModel]) -> Callable[[dict[str, Any]], Any]:
    """``payload dict -> cls instance`` without validation, nested models built the same way.

    The function is generated per class (its fields known when it is written), so that
    building an event costs the objects it makes and little else: no loop over the fields,
    no closure per nested value (this is most of what a fold of the log costs)."""
    names = frozenset(name for name, f in cls.model_fields.items() if not f.exclude)
    env: dict[str, Any] = {"_cls": cls, "_new": object.__new__, "_names": names, "_validate": cls.model_validate,
                           **_SETTERS}
    lines = []
    for i, (name, f) in enumerate(cls.model_fields.items()):
        kind, inner = _nested(f.annotation)
        if kind is None:
            if _holds_model(f.annotation):  # a shape not written out here: validation builds it
                _BUILDERS[cls] = cls.model_validate
                return cls.model_validate
            continue
        b = f"_b{i}"
        env[b] = _BUILDERS.get(inner) or _builder(inner)
        if kind == "model":
            lines.append(f"    d[{name!r}] = {b}(d[{name!r}])")
        elif kind == "optional":
            lines.append(f"    v = d[{name!r}]\n    if v is not None: d[{name!r}] = {b}(v)")
        else:
            lines.append(f"    d[{name!r}] = [{b}(x) for x in d[{name!r}]]")
    src = (f"def build(d):\n"
           f"    if len(d) != {len(names)}: return _validate(d)  # older payload: defaults by validation\n"
           + ("    d = d.copy()\n" + "\n".join(lines) + "\n" if lines else "")
           + "    obj = _new(_cls)\n    _dict(obj, d)\n    _fields_set(obj, _names)\n    _extra(obj, None)\n"
             "    _private(obj, None)\n    return obj\n")
    exec(compile(src, f"<builder of {cls.__name__}>", "exec"), env)
    build = env["build"]
    _BUILDERS[cls] = build
    return build


def _holds_model(annotation: Any) -> bool:
    if isinstance(annotation, type):
        return issubclass(annotation, BaseModel)
    return any(_holds_model(a) for a in typing.get_args(annotation))


def _nested(annotation: Any) -> tuple[str | None, Any]:
    """Whether a field holds models: ``("model", M)``, ``("optional", M)`` for ``M | None``,
    ``("list", M)`` for ``list[M]``, else ``(None, None)``."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return "model", annotation
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        if len(args) == 1 and _nested(args[0])[0] == "model":
            return "optional", args[0]
    elif origin is list:
        (arg,) = typing.get_args(annotation)
        if _nested(arg)[0] == "model":
            return "list", arg
    return None, None


__all__ = ["Catalog", "catalog_of", "catalogs", "part", "register", "shallow", "typed", "without_gc"]
