"""Mining configuration: a TOML file naming the environment, each agent's backend and the
search parameters, and the factories that build them.

    [search]
    variant = "m2"          # m2 | orchestra | judge | vanilla
    k = 4
    c = 0.1
    iterations = 40
    max_calls = 2000        # optional: model-call budget per tree
    max_depth = 15
    stop_on_success = true

    [environment]
    kind = "virtual-phone"  # or "adb" (serial = "emulator-5554")
    width = 1080
    height = 2400

    [[agents.infer]]        # several backends, as in the paper (1 from the 7B, K-1 from the 72B)
    backend = "offline"
    count = 4

    [agents.orchestra]
    backend = "offline"

    [agents.judge]
    backend = "offline"

The ``simulated`` backend (virtual phone only; agents of set quality that read ground
truth through the phone's oracle, to measure the search — see ``m2agents.simulated``)
takes its quality from keys of each role's table::

    [[agents.infer]]
    backend = "simulated"
    hit_rate = 0.5          # chance a fresh proposal is a correct step
    duplicate_rate = 0.2    # chance a proposal repeats an earlier one at another point
    [agents.orchestra]
    backend = "simulated"
    ranking_accuracy = 0.8  # chance a ranking question is answered with a correct option
    [agents.judge]
    backend = "simulated"
    outcome_precision = 0.99   # at equal prevalence of successes and non-successes
    outcome_recall = 0.95
    reward_correct = 0.8       # process reward ~ N(mean, noise), clipped
    reward_wrong = 0.3
    reward_noise = 0.15

``[search] max_calls = N`` stops a tree after N model calls (beside ``iterations``);
``widen = true`` turns on progressive widening (``widen_below``, ``max_widenings``).
``[environment] render = false`` leaves the virtual phone's screenshots unpainted (for
agents that read no pixels, such as the simulated ones).

``m2 mine``'s options (``--seed``, ``--variant``, ``--k``, ``--iterations``, ``--max-calls``,
``--max-depth``, ``--devices``, ``--ray``) arrive as a :class:`MineOptions`; :func:`load` applies
each one given over the file's value, which is over the default.

A pool of devices and the engine::

    [[devices]]             # optional: mine on a pool of devices at once (see environments.devices)
    serial = "emulator-5554"

    engine = "ray"          # optional, at the top: an actor per device on a Ray cluster
    ray = "10.0.0.5:6379"   # its head (default "auto": the cluster running on this machine)

Unknown keys are errors (a misspelt key would otherwise be silently ignored).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from environments.adb import AdbEnvironment
from environments.devices import DeviceSpecError, DeviceUnreachable, device_specs, virtual_phones
from environments.phone import VirtualPhone
from m2agents import backends
from m2core import configfile
from m2core.errors import ConfigError, DeviceError
from miner.search import Agents, SearchConfig


@dataclass
class MiningConfig:
    """What a run mines with: the search parameters, the environment, the agents, the seed, the devices."""

    search: SearchConfig = field(default_factory=SearchConfig)
    environment: dict[str, Any] = field(default_factory=lambda: {"kind": "virtual-phone"})
    agents: dict[str, Any] = field(default_factory=lambda: {
        "infer": [{"backend": "offline"}], "orchestra": {"backend": "offline"}, "judge": {"backend": "offline"}})
    seed: int = 0
    devices: list[dict[str, Any]] = field(default_factory=list)  # a pool (environments.devices); empty: one device
    engine: str = "threads"  # threads (one process) | ray (an actor per device: miner.ray_engine)
    ray: str = "auto"  # the Ray cluster's address, with engine = "ray"

    def to_dict(self) -> dict[str, Any]:
        """The config as plain data (what a run records in its run_started event)."""
        d = {"search": self.search.to_dict(), "environment": dict(self.environment),
             "agents": self.agents, "seed": self.seed}
        if self.devices:
            d["devices"] = [dict(x) for x in self.devices]
        if self.engine != "threads":
            d["engine"], d["ray"] = self.engine, self.ray
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "config") -> "MiningConfig":
        """A config from a TOML file's tables (or a recorded config); ``where`` names it in errors."""
        # [prices] is read by m2 cost / m2 serve (viewer.cost), not by mining
        unknown = set(d) - {"search", "environment", "agents", "seed", "prices", "devices", "engine", "ray"}
        if unknown:
            raise ConfigError(f"{where}: unknown section {sorted(unknown)[0]!r}; expected search, environment, agents, "
                              "seed, prices, devices, engine, ray")
        engine = d.get("engine", "threads")
        if engine not in ("threads", "ray"):
            raise ConfigError(f"{where}: engine must be \"threads\" or \"ray\", not {engine!r}")
        search = d.get("search", {})
        names = {f.name for f in dataclasses.fields(SearchConfig)}
        bad = set(search) - names
        if bad:
            raise ConfigError(f"{where}: unknown key search.{sorted(bad)[0]}; "
                              f"expected one of {', '.join(sorted(names))}")
        try:
            sc = SearchConfig(**search)
        except (TypeError, ValueError) as err:
            raise ConfigError(f"{where}: [search]: {err}") from None
        env = dict(d.get("environment", {"kind": "virtual-phone"}))
        agents = dict(d.get("agents", {}))
        base = cls()
        for role in ("orchestra", "judge"):
            agents.setdefault(role, base.agents[role])
        agents.setdefault("infer", base.agents["infer"])
        if isinstance(agents["infer"], dict):
            agents["infer"] = [agents["infer"]]
        bad_roles = set(agents) - {"infer", "orchestra", "judge"}
        if bad_roles:
            raise ConfigError(f"{where}: unknown agent role {sorted(bad_roles)[0]!r}; expected infer, orchestra, judge")
        devices = d.get("devices", [])
        if not isinstance(devices, list):
            raise ConfigError(f"{where}: devices must be a list of tables: [[devices]] serial = \"emulator-5554\"")
        cfg = cls(search=sc, environment=env, agents=agents, seed=int(d.get("seed", 0)), devices=list(devices),
                  engine=engine, ray=str(d.get("ray", "auto")))
        cfg.validate(where)
        return cfg

    def validate(self, where: str = "config") -> None:
        """Raise ConfigError for an unknown environment, a bad agent spec or device, a misplaced simulated agent."""
        kind = self.environment.get("kind", "virtual-phone")
        if kind not in ENVIRONMENTS:
            raise ConfigError(f"{where}: unknown environment kind {kind!r}; expected one of {', '.join(ENVIRONMENTS)}")
        for spec in self.agents["infer"]:
            backends.check_spec(spec, "infer", where)
        for role in ("orchestra", "judge"):
            backends.check_spec(self.agents[role], role, where)
        try:
            specs = device_specs(self.devices, self.environment)
        except DeviceSpecError as err:
            raise ConfigError(f"{where}: {err}") from None
        for spec in specs:
            if spec.kind not in ENVIRONMENTS:
                raise ConfigError(f"{where}: device {spec.name}: unknown environment kind {spec.kind!r}; "
                                  f"expected one of {', '.join(ENVIRONMENTS)}")
        kinds = {kind, *(spec.kind for spec in specs)}
        if self.uses_simulated and kinds != {"virtual-phone"}:
            other = sorted(kinds - {"virtual-phone"})[0]
            raise ConfigError(f"{where}: the simulated backend reads the virtual phone's ground truth and cannot run "
                              f"on {other!r}; use the offline, openai or transformers backend there")

    @property
    def uses_simulated(self) -> bool:
        """Whether any role's backend is the simulated one (agents that read ground truth)."""
        specs = [*self.agents["infer"], self.agents["orchestra"], self.agents["judge"]]
        return any(isinstance(s, dict) and s.get("backend") == "simulated" for s in specs)


@dataclass(frozen=True)
class MineOptions:
    """The options of ``m2 mine`` that set the mining config, each as its click option gives it;
    None: not given (the config file's value, else the default, stands)."""

    seed: int | None = None  # --seed: MiningConfig.seed
    variant: str | None = None  # --variant: SearchConfig.variant
    k: int | None = None  # --k: SearchConfig.k
    iterations: int | None = None  # --iterations: SearchConfig.iterations
    max_calls: int | None = None  # --max-calls: SearchConfig.max_calls
    max_depth: int | None = None  # --max-depth: SearchConfig.max_depth
    devices: int | None = None  # --devices N: MiningConfig.devices, N virtual phones
    ray: str | None = None  # --ray ADDRESS: MiningConfig.engine = "ray", MiningConfig.ray = ADDRESS


def load(path: str | Path | None = None, options: MineOptions = MineOptions()) -> MiningConfig:
    """The mining config: the defaults, then the TOML file at ``path`` (if any), then ``options``."""
    cfg = MiningConfig.from_dict(configfile.read_toml(path), where=str(path)) if path else MiningConfig()
    return with_options(cfg, options)


def with_options(cfg: MiningConfig, options: MineOptions) -> MiningConfig:
    """``cfg`` with every option that was given in place of its value."""
    search = dataclasses.replace(
        cfg.search,
        variant=_given(options.variant, cfg.search.variant),
        k=_given(options.k, cfg.search.k),
        iterations=_given(options.iterations, cfg.search.iterations),
        max_calls=_given(options.max_calls, cfg.search.max_calls),
        max_depth=_given(options.max_depth, cfg.search.max_depth))
    devices = cfg.devices if options.devices is None else virtual_phones(options.devices, cfg.environment)
    engine, ray = (cfg.engine, cfg.ray) if options.ray is None else ("ray", options.ray)
    return dataclasses.replace(cfg, search=search, seed=_given(options.seed, cfg.seed), devices=devices,
                               engine=engine, ray=ray)


def _given(option: Any, configured: Any) -> Any:
    """An option's value where it was given, else the configured one."""
    return configured if option is None else option


# -- factories ---------------------------------------------------------------------
def _virtual_phone(spec: dict[str, Any], seed: int):
    extra = set(spec) - {"kind", "width", "height", "render"}
    if extra:
        raise ConfigError(f"environment: unknown key {sorted(extra)[0]!r} for the virtual phone")
    return VirtualPhone(width=int(spec.get("width", 1080)), height=int(spec.get("height", 2400)), seed=seed,
                        render=bool(spec.get("render", True)))


def _adb(spec: dict[str, Any], seed: int):
    """An Android device or emulator through the adb server (see docs/ADB.md)."""
    keys = {"kind", "serial", "host", "port", "packages", "emulator_snapshots", "wait_scale", "settle_s",
            "clear_data", "retries", "timeout_s"}
    extra = set(spec) - keys
    if extra:
        raise ConfigError(f"environment: unknown key {sorted(extra)[0]!r} for adb; expected one of "
                          f"{', '.join(sorted(keys - {'kind'}))}")
    packages = spec.get("packages", {})
    if not isinstance(packages, dict) or not all(isinstance(v, str) for v in packages.values()):
        raise ConfigError('environment: packages must be a table of app name = "package", '
                          'e.g. packages = { Clock = "com.google.android.deskclock" }')
    try:
        return AdbEnvironment(spec.get("serial"), host=str(spec.get("host", "127.0.0.1")), port=spec.get("port"),
                              packages=packages, emulator_snapshots=bool(spec.get("emulator_snapshots", False)),
                              **{k: spec[k] for k in ("wait_scale", "settle_s", "clear_data", "retries", "timeout_s")
                                 if k in spec})
    except DeviceError as err:
        raise DeviceUnreachable(f"environment (adb): {err}") from None
    except (ValueError, TypeError) as err:
        raise ConfigError(f"environment (adb): {err}") from None


ENVIRONMENTS = {"virtual-phone": _virtual_phone, "adb": _adb}

def build_environment(cfg: MiningConfig):
    """The environment of ``[environment]``."""
    spec = cfg.environment
    return ENVIRONMENTS[spec.get("kind", "virtual-phone")](spec, cfg.seed)


def build_agents(cfg: MiningConfig, env=None) -> Agents:
    """The agents of ``[agents]`` (``env``: the environment the simulated backend reads)."""
    infer_specs = cfg.agents["infer"]
    pairs = []
    for spec in infer_specs:
        count = spec.get("count", cfg.search.k if len(infer_specs) == 1 else 1)
        pairs.append((backends.make_agent("infer", spec, cfg.seed, env), int(count)))
    return Agents(infer=pairs, judge=backends.make_agent("judge", cfg.agents["judge"], cfg.seed, env),
                  orchestra=backends.make_agent("orchestra", cfg.agents["orchestra"], cfg.seed, env))


def describe_environment(cfg: MiningConfig) -> dict[str, Any]:
    """The environment's spec with its kind spelt out (what a tree records)."""
    return dict(cfg.environment, kind=cfg.environment.get("kind", "virtual-phone"))
