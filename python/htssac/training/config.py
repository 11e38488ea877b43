"""Training configuration: one dataclass, loaded from TOML, overridden from the CLI.

The vocabulary is the paper's (SpinningUp-like): ``hidden_sizes``, ``gamma``, ``epochs``,
``steps_per_epoch``, ``replay_size``, ``batch_size``, ``lr``, ``start_steps``,
``update_after``, ``update_every``, ``polyak``, ``alpha`` / ``auto_entropy``.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from htssac import ENV_ID
from htssac.checks import is_integer
from htssac.choices import ALGOS, CRITICS, ENCODERS, PRECISIONS, SAC_FAMILY
from htssac.fileio import atomic_write_json, read_json_file, read_toml


def overrides_from_table(table: Any, where: str) -> dict[str, Any]:
    """Config overrides from a TOML table whose ``env_options`` table merges key by key
    (``env_options.<key>`` overrides) instead of replacing the options as a whole."""
    if not isinstance(table, dict):
        raise ValueError(f"{where}: expected a table of config keys, got {table!r}")
    out = {k: v for k, v in table.items() if k != "env_options"}
    options = table.get("env_options", {})
    if not isinstance(options, dict):
        raise ValueError(f"{where}: env_options must be a table")
    out.update({f"env_options.{k}": v for k, v in options.items()})
    return out


RECIPES = Path(__file__).resolve().parent.parent / "recipes"
"""The packaged recipes (``htssac/recipes/<name>.toml``): ``--config paper`` is
``htssac/recipes/paper.toml`` wherever the package is installed."""


def recipe_names() -> list[str]:
    """The names of the packaged recipes."""
    return sorted(p.stem for p in RECIPES.glob("*.toml"))


def recipe_path(name_or_path: str | os.PathLike[str], beside: Path | None = None) -> Path:
    """A config file: ``name_or_path`` itself when it is a file (relative to the folder
    ``beside`` first, when given), else the packaged recipe of that name (``paper`` or
    ``paper.toml``); FileNotFoundError, naming the recipes, when it is neither."""
    path = Path(name_or_path)
    if beside is not None and (beside / path).is_file():
        return beside / path
    if path.is_file():
        return path
    if path.parent == Path(".") and path.suffix in ("", ".toml"):
        packaged = RECIPES / f"{path.stem}.toml"
        if packaged.is_file():
            return packaged
    raise FileNotFoundError(
        f"config {str(name_or_path)!r}: no such file and no recipe of that name "
        f"(recipes: {', '.join(recipe_names())})"
    )


COLLECTORS = ("inline", "process")
"""Where a replay run's transitions are collected (:mod:`htssac.training.collector`)."""


def is_laikago_env(env_id: str) -> bool:
    """Whether ``env_id`` is one of this package's environments (the Laikago), which take
    ``terrain`` and ``episode_steps`` and report speed, falls and energy."""
    return env_id.startswith("htssac/")


@dataclass
class TrainConfig:
    """Everything a training run needs; ``to_dict()`` is what ``config.json`` holds."""

    # what to train
    algo: str = "sac"
    env_id: str = ENV_ID
    terrain: str = "flat"
    env_options: dict[str, Any] = field(default_factory=dict)
    layout: str | None = None  # layout JSON path (required by hts-sac)
    history: int = 10  # uniform history length of td-sac
    encoder: str = "flat"  # HTS input network: "flat" | "grouped"
    # budget
    epochs: int = 100
    steps_per_epoch: int = 4000
    total_steps: int | None = None  # default: epochs * steps_per_epoch
    # off-policy vocabulary
    hidden_sizes: tuple[int, ...] = (256, 256)
    gamma: float = 0.99
    replay_size: int = 1_000_000
    batch_size: int = 256
    lr: float = 3e-4
    start_steps: int = 10_000
    update_after: int = 1000
    update_every: int = 50
    utd: float = 1.0  # gradient updates per environment step (update-to-data ratio)
    # replay agents: "inline" steps the environment in the loop's process, between the
    # updates; "process" steps it in a collector process a block of update_every steps
    # ahead, overlapping the updates, acting with the actor one block older
    # (htssac.training.collector)
    collector: str = "inline"
    polyak: float = 0.995
    alpha: float = 0.2
    auto_entropy: bool = True
    target_entropy: float | None = None
    critic_layer_norm: bool = False  # SAC family: LayerNorm after each hidden critic layer
    # SAC family: "standard" (as above), "droq" (dropout + layer norm in each hidden critic
    # layer, target networks; meant with a high utd, e.g. 20) or "crossq" (BatchRenorm in
    # the critic, no target networks; polyak unused): htssac.agents.sac
    critic: str = "standard"
    critic_dropout: float = 0.01  # droq: the dropout rate, in [0, 1)
    # crossq: critic updates during which BatchRenorm is plain batch norm (then r_max = 3,
    # d_max = 5)
    critic_renorm_warmup: int = 100_000
    # SAC family on the Laikago: the critic also reads the training environment's
    # privileged terrain vector (info["privileged"], htssac.envs.laikago.PRIVILEGED_NAMES);
    # the actor, evaluation and saved policies stay blind
    privileged_critic: bool = False
    # replay agents: evaluate and save an average of the actor's weights, updated
    # θ̄ ← ρ θ̄ + (1 − ρ) θ after every update (ρ = policy_average; 0: the actor itself)
    policy_average: float = 0.0
    # TD3 / DDPG
    act_noise: float = 0.1
    target_noise: float = 0.2
    noise_clip: float = 0.5
    policy_delay: int = 2
    # PPO
    n_envs: int = 4
    n_steps: int = 512  # rollout length per env
    gae_lambda: float = 0.95
    clip_ratio: float = 0.2
    ppo_epochs: int = 10
    minibatch_size: int = 64
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    # evaluation, checkpoints, machine
    eval_episodes: int = 1
    eval_steps: int = 1000
    # keep checkpoints/best.pt: the policy of the epoch whose evaluation walked most often
    # (then fastest); one evaluation per checkpoint says little, so use eval_episodes > 1
    keep_best: bool = True
    # keep every evaluated epoch's policy (checkpoints/epochs/, policy only, ~1 MB each),
    # for htssac confirm to score the best few again on runs of their own
    keep_epochs: bool = False
    checkpoint_every: int | None = None  # steps; default: steps_per_epoch
    save_replay: bool = True
    seed: int = 0
    device: str = "auto"
    precision: str = "fp32"  # "bf16": bf16 autocast of the update matmuls (AMX / GPUs)
    torch_threads: int = 0  # 0: one intra-op thread, the safe choice on a shared machine
    progress: bool = True

    def __post_init__(self) -> None:
        # lists from TOML/JSON and tuples from Python compare equal after this
        self.hidden_sizes = tuple(int(h) for h in self.hidden_sizes)
        self.env_options = dict(self.env_options)

    # ----- construction ---------------------------------------------------------------
    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "config") -> TrainConfig:
        """Build from a mapping of typed values (TOML, JSON, Python); unknown keys and
        values of the wrong type raise ValueError naming ``source``."""
        if not isinstance(data, dict):
            raise ValueError(f"{source}: expected a mapping of settings, got {type(data).__name__}")
        return cls().with_overrides(data, source=source, from_text=False)

    @classmethod
    def from_toml(cls, path: str | os.PathLike[str], _chain: tuple[Path, ...] = ()) -> TrainConfig:
        """Read a TOML file or a packaged recipe by name (:func:`recipe_path`): top-level
        keys are fields, ``[env_options]`` a table.  ``base = "<recipe or file>"`` starts
        from that config and applies this file's keys on top (``env_options`` key by
        key), so a recipe lists only what it changes."""
        file = recipe_path(path).resolve()
        if file in _chain:
            raise ValueError(f"{file}: base recipes form a cycle")
        data = read_toml(file, "config")
        # a [train] table is accepted as well as top-level keys
        if "train" in data and isinstance(data["train"], dict):
            data = {**{k: v for k, v in data.items() if k != "train"}, **data["train"]}
        base = data.pop("base", None)
        if base is None:
            return cls.from_dict(data, source=str(file))
        if not isinstance(base, str):
            raise ValueError(f"{file}: base must be a recipe name or a file, got {base!r}")
        parent = cls.from_toml(recipe_path(base, beside=file.parent), (*_chain, file))
        overrides = overrides_from_table(data, str(file))
        return parent.with_overrides(overrides, source=str(file), from_text=False)

    @classmethod
    def from_json(cls, path: str | os.PathLike[str]) -> TrainConfig:
        """Read a ``config.json`` (as a run folder holds it)."""
        return cls.from_dict(read_json_file(path, dict), source=str(path))

    def with_overrides(
        self, overrides: dict[str, Any], source: str = "override", from_text: bool = True
    ) -> TrainConfig:
        """A copy with ``overrides`` applied.

        With ``from_text`` (``--set`` values) a string is read as a TOML value first, so
        ``"64"`` is the integer 64; without it (TOML and JSON files, Python dicts) every
        value must already have its field's type.
        """
        names = self.field_names()
        data = self.to_dict()
        for key, value in overrides.items():
            key = normalize_key(key)
            if key.startswith("env_options."):
                data["env_options"] = {
                    **data["env_options"],
                    key.split(".", 1)[1]: _parse(value) if from_text else value,
                }
                continue
            if key not in names:
                raise ValueError(f"{source}: unknown config key {key!r}")
            try:
                data[key] = _coerce(key, value, from_text)
            except ValueError as exc:
                raise ValueError(f"{source}: {exc}") from None
        return TrainConfig(**data)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["hidden_sizes"] = list(self.hidden_sizes)
        return d

    def to_json(self, path: str | os.PathLike[str]) -> None:
        """Write ``config.json`` atomically."""
        atomic_write_json(path, self.to_dict())

    # ----- derived --------------------------------------------------------------------
    @property
    def steps(self) -> int:
        """The total number of environment steps of the run."""
        return int(self.total_steps or self.epochs * self.steps_per_epoch)

    @property
    def updates_per_block(self) -> int:
        """Gradient updates after every ``update_every`` environment steps."""
        return int(round(self.update_every * self.utd))

    @property
    def is_laikago(self) -> bool:
        return is_laikago_env(self.env_id)

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``gymnasium.make(env_id, ...)``."""
        if self.is_laikago:
            return {"terrain": self.terrain, **self.env_options}
        return dict(self.env_options)

    def validate(self) -> TrainConfig:
        """Raise one clear ValueError for a configuration that cannot run."""
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not _has_type(f.name, value):
                raise ValueError(f"config key {f.name!r}: bad value {value!r} (expected {f.type})")
        for name, kind in _TYPES.items():
            value = getattr(self, name)
            if "float" in str(kind) and value is not None and not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")
        if not self.is_laikago and self.terrain != "flat":
            raise ValueError(
                f"terrain {self.terrain!r}: {self.env_id} has no terrains "
                f"(the Laikago, {ENV_ID}, has them)"
            )
        if self.is_laikago:  # the environment's own checks, before any run starts
            from htssac.envs.curriculum import check_laikago_options  # imports PyBullet

            check_laikago_options(**self.env_kwargs)
        if self.algo not in ALGOS:
            raise ValueError(f"unknown algorithm {self.algo!r}; expected one of {ALGOS}")
        if self.encoder not in ENCODERS:
            raise ValueError(f"unknown encoder {self.encoder!r}; expected one of {ENCODERS}")
        positive = ["epochs", "steps_per_epoch", "replay_size", "batch_size", "update_every"]
        positive += ["history", "n_envs", "n_steps", "ppo_epochs", "minibatch_size"]
        positive += ["policy_delay"]
        for name in positive:
            if int(getattr(self, name)) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.total_steps is not None and self.total_steps <= 0:
            raise ValueError(f"total_steps must be positive, got {self.total_steps}")
        if self.checkpoint_every is not None and self.checkpoint_every <= 0:
            raise ValueError(f"checkpoint_every must be positive, got {self.checkpoint_every}")
        for name in ["start_steps", "update_after", "eval_episodes", "eval_steps"]:
            if int(getattr(self, name)) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not self.hidden_sizes or any(h <= 0 for h in self.hidden_sizes):
            raise ValueError(f"hidden_sizes must be positive sizes, got {self.hidden_sizes}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma}")
        if not 0.0 <= self.polyak < 1.0:
            raise ValueError(f"polyak must be in [0, 1), got {self.polyak}")
        if self.lr <= 0 or self.alpha <= 0:
            raise ValueError("lr and alpha must be positive")
        if not self.utd > 0 or self.updates_per_block < 1:
            raise ValueError(
                f"utd must be positive and give at least one update per block of "
                f"update_every={self.update_every} steps, got utd={self.utd}"
            )
        if not 0.0 <= self.policy_average < 1.0:
            raise ValueError(f"policy_average must be in [0, 1), got {self.policy_average}")
        if self.policy_average and self.algo == "ppo":
            raise ValueError("policy_average is an option of the replay agents; algo is 'ppo'")
        if self.collector not in COLLECTORS:
            raise ValueError(f"unknown collector {self.collector!r}; expected one of {COLLECTORS}")
        if self.collector != "inline" and self.algo == "ppo":
            raise ValueError(
                f"collector {self.collector!r} is an option of the replay agents' loop; ppo "
                "steps its environments in its own loop (use collector = 'inline')"
            )
        if self.critic_layer_norm and self.algo not in SAC_FAMILY:
            raise ValueError(f"critic_layer_norm is a SAC option; algo is {self.algo!r}")
        self._validate_critic()
        self._validate_privileged_critic()
        if self.algo == "hts-sac" and not self.layout:
            raise ValueError("hts-sac needs a layout: pass --layout layout.json")
        if self.layout and not Path(self.layout).is_file():
            raise ValueError(f"layout file not found: {self.layout}")
        if self.device not in ("auto", "cpu", "cuda") and not self.device.startswith("cuda:"):
            raise ValueError(f"device must be auto, cpu or cuda[:N], got {self.device!r}")
        if self.precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {self.precision!r}")
        if self.torch_threads < 0:
            raise ValueError("torch_threads must be >= 0")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        for name in ["act_noise", "target_noise", "noise_clip", "ent_coef", "vf_coef"]:
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ["clip_ratio", "max_grad_norm"]:
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if not 0.0 <= self.gae_lambda <= 1.0:
            raise ValueError(f"gae_lambda must be in [0, 1], got {self.gae_lambda}")
        if self.algo == "ppo":
            if self.steps % self.n_envs:
                raise ValueError(
                    f"ppo steps its {self.n_envs} environments together: total_steps "
                    f"({self.steps}) must be a multiple of n_envs"
                )
        elif self.replay_size < self.batch_size:
            raise ValueError(
                f"replay_size ({self.replay_size}) must be at least batch_size ({self.batch_size})"
            )
        return self

    def _validate_privileged_critic(self) -> None:
        """A privileged critic needs SAC's critic and the Laikago's privileged vector."""
        if not self.privileged_critic:
            return
        if self.algo not in SAC_FAMILY:
            raise ValueError(
                f"privileged_critic is an option of the SAC family {list(SAC_FAMILY)}; "
                f"algo is {self.algo!r}"
            )
        if not self.is_laikago:
            raise ValueError(
                f"privileged_critic needs the Laikago ({ENV_ID}), whose steps carry the "
                f"privileged terrain vector; env_id is {self.env_id!r}"
            )

    def _validate_critic(self) -> None:
        """The SAC critic options: one ValueError naming the bad value."""
        if self.critic not in CRITICS:
            raise ValueError(f"unknown critic {self.critic!r}; expected one of {CRITICS}")
        if self.critic != "standard" and self.algo not in SAC_FAMILY:
            raise ValueError(
                f"critic {self.critic!r} is a SAC option; algo is {self.algo!r} "
                f"(use critic = 'standard', or an algo of {SAC_FAMILY})"
            )
        if self.critic != "standard" and self.critic_layer_norm:
            raise ValueError(
                f"critic_layer_norm is an option of the standard critic, not of "
                f"{self.critic!r} (droq has its layer norm already, crossq normalises "
                "with BatchRenorm)"
            )
        if not 0.0 <= self.critic_dropout < 1.0:
            raise ValueError(f"critic_dropout must be in [0, 1), got {self.critic_dropout}")
        if self.critic_renorm_warmup < 0:
            raise ValueError(f"critic_renorm_warmup must be >= 0, got {self.critic_renorm_warmup}")


def _parse(value: Any) -> Any:
    """A ``--set`` value: TOML syntax when it parses (numbers, bools, arrays), else text."""
    if not isinstance(value, str):
        return value
    try:
        return tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        return value


_TYPES = {f.name: f.type for f in dataclasses.fields(TrainConfig)}


def normalize_key(key: str) -> str:
    """A config key as the dataclass spells it (``--set env-id=...`` is ``env_id``)."""
    return key.strip().replace("-", "_")


def _has_type(name: str, value: Any) -> bool:
    """Whether ``value`` has the declared type of field ``name`` (as validate needs it)."""
    kind = str(_TYPES[name])
    if value is None:
        return "None" in kind
    if name == "hidden_sizes":
        return isinstance(value, tuple) and all(is_integer(h) for h in value)
    if kind.startswith("int"):
        return is_integer(value)
    if kind.startswith("float"):
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind == "bool":
        return isinstance(value, bool)
    if kind.startswith("str"):
        return isinstance(value, str)
    if kind.startswith("dict"):
        return isinstance(value, dict)
    return True


def _coerce(key: str, value: Any, from_text: bool = True) -> Any:
    if from_text:
        value = _parse(value)
    kind = str(_TYPES[key])
    try:
        if isinstance(value, str) and not kind.startswith("str") and not from_text:
            raise TypeError  # a quoted number in a TOML or JSON file
        if key == "hidden_sizes":
            if is_integer(value):
                value = [value]
            if isinstance(value, str) or not all(
                is_integer(v) or (isinstance(v, float) and v.is_integer()) for v in value
            ):
                raise TypeError
            return tuple(int(v) for v in value)
        if key == "env_options":
            if not isinstance(value, dict):
                raise TypeError
            return dict(value)
        if value is None or (isinstance(value, str) and value.lower() in ("none", "null")):
            if "None" in kind:
                return None
            raise TypeError
        if kind.startswith("int"):
            if isinstance(value, float) and not value.is_integer():
                raise TypeError
            if isinstance(value, bool):
                raise TypeError
            return int(value)
        if kind.startswith("float"):
            if isinstance(value, bool):
                raise TypeError
            return float(value)
        if kind == "bool":
            if not isinstance(value, bool):
                raise TypeError
            return value
        if kind.startswith("str"):
            if not isinstance(value, str) and not from_text:
                raise TypeError
            return str(value)
    except (TypeError, ValueError):
        raise ValueError(f"config key {key!r}: bad value {value!r} (expected {kind})") from None
    return value
