"""m2's errors: one hierarchy, in a leaf module every layer may import (it imports nothing).

Every error a user can cause is an :class:`M2Error` whose message is one line that says what
is wrong and what to do; the CLI catches ``M2Error`` once, prints ``m2: <message>`` and exits
1.  Anything else is a bug in m2 and keeps its stack trace.

    M2Error
    ├── ConfigError      a configuration file or a configuration option is wrong   (ValueError)
    ├── UsageError       an input the user gave is wrong: a value, a file, an id    (ValueError)
    │     ExportError, EvalError, TrainError, LoopError, ScorerError, RecycleError, IntentError,
    │     PriceError, ActionError, FaultError, DeviceSpecError
    ├── NotFound         what the user asked for is not there                      (LookupError)
    │     NoRun, UnknownTemplate, PromptError
    ├── StoreError       the event log: m2store.errors draws its kinds
    ├── DeviceError      a device or environment failed                             (RuntimeError)
    │     DivergenceError
    ├── PoolError        the pool of devices or the Ray cluster cannot mine         (RuntimeError)
    │     PoolExhausted, RayUnreachable
    └── BackendError     a model backend (a server, a model file) failed            (RuntimeError)
          EmbedderUnavailable

The built-in base beside each kind (ValueError, LookupError, RuntimeError) is what the error
was before the hierarchy existed, so code that catches those still does.
"""

from __future__ import annotations


class M2Error(Exception):
    """A failure the user can fix; ``user_message()`` is the one line the CLI prints."""

    def user_message(self) -> str:
        """The one line the CLI shows for this error (by default its message)."""
        return str(self)


class _KindInMessage:
    """The kind leads the message: 'DeviceError: ...' says which side failed."""

    def user_message(self) -> str:
        return f"{type(self).__name__}: {self}"


class ConfigError(M2Error, ValueError):
    """A configuration file (TOML) or a configuration value is wrong."""


class UsageError(M2Error, ValueError):
    """An input the user gave (a value, a file, an id) is wrong."""


class NotFound(M2Error, LookupError):
    """What the user asked for is not there (KeyError would quote the message; this doesn't)."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class StoreError(M2Error):
    """The event log's user-facing errors (kinds in :mod:`m2store.errors`)."""


class DeviceError(_KindInMessage, M2Error, RuntimeError):
    """The device or environment failed: it cannot reach, restore or observe the phone."""


class PoolError(M2Error, RuntimeError):
    """The pool of devices, or the cluster it runs on, cannot go on mining."""


class BackendError(_KindInMessage, M2Error, RuntimeError):
    """A model backend failed: a server that does not answer, a missing model, a bad key."""


__all__ = ["BackendError", "ConfigError", "DeviceError", "M2Error", "NotFound", "PoolError", "StoreError",
           "UsageError"]
