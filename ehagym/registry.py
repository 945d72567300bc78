"""Controllers and CLI subcommands by name, found through entry points: ``ehagym`` never imports them.

A controller spec is one of

* ``NAME``: a name of the entry-point group ``ehagym.controllers`` (``pi``, ``qlf_dob``,
  ``blf_dsc``, ...; the package ``agents`` declares its own in ``pyproject.toml``);
* ``SCHEME:PATH``: a scheme of the group ``ehagym.controller_schemes`` and what it loads
  (``residual:models/residual_pi_sac``, ``sb3:SAC:runs/x/model.zip``, ``sb3:runs/x/model.zip``).

Each name points to a :class:`ControllerFactory`, each scheme to a :class:`ControllerScheme`. Both
know which files decide the controller they build, so a result can be keyed on the *content* of
the controller (:func:`fingerprint`): a model overwritten in place is a new controller.

A third party adds a controller the same way ``agents`` does::

    # mypkg/bang.py
    import numpy as np
    from ehagym.registry import ControllerFactory

    class BangBang:
        def __init__(self, env, config=None):
            self.n = env.unwrapped.n_actuators
        def reset(self): pass
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return -np.sign(obs[..., 10 :: 12]).astype(np.float32), state  # field 10 of 12: e

    bang = ControllerFactory(BangBang)

    # mypkg's pyproject.toml
    [project.entry-points."ehagym.controllers"]
    bang = "mypkg.bang:bang"

after which ``ehagym evaluate --controllers pi,bang ...`` evaluates it beside the others.

A subcommand of ``ehagym`` from another package is a :class:`Command` under the group
``ehagym.commands`` (``agents`` provides ``train`` so, :mod:`agents.commands`); its module is
imported only when the command is used (:meth:`Command.deferred`).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points
from importlib.resources.abc import Traversable
from pathlib import Path
from types import ModuleType
from typing import Any, Protocol, runtime_checkable

from numpy.typing import NDArray

from ehagym.physics.params import SpecError

__all__ = [
    "COMMAND_GROUP",
    "CONTROLLER_GROUP",
    "SCHEME_GROUP",
    "Command",
    "Controller",
    "ControllerFactory",
    "ControllerScheme",
    "Reproduction",
    "UnknownControllerError",
    "command",
    "command_names",
    "config_files",
    "controller_names",
    "factories",
    "factory",
    "file_digest",
    "fingerprint",
    "laws",
    "make_controller",
    "parse_spec",
    "scheme_names",
]

#: Entry-point group of named controllers (values: :class:`ControllerFactory` objects).
CONTROLLER_GROUP = "ehagym.controllers"
#: Entry-point group of ``SCHEME:PATH`` loaders (values: :class:`ControllerScheme` objects).
SCHEME_GROUP = "ehagym.controller_schemes"
#: Entry-point group of ``ehagym`` subcommands (values: :class:`Command` objects).
COMMAND_GROUP = "ehagym.commands"

ConfigLike = Mapping[str, Any] | str | os.PathLike[str] | None


@runtime_checkable
class Controller(Protocol):
    """The SB3 ``PolicyPredictor`` shape every controller has (no SB3 or torch import)."""

    def predict(
        self,
        observation: NDArray,
        state: Any = None,
        episode_start: NDArray | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray, Any]:
        """Return ``(action, state)`` for ``observation`` (one env or a batch)."""
        ...

    def reset(self) -> None:
        """Forget all internal state (start of an episode)."""
        ...


class UnknownControllerError(SpecError):
    """A controller spec names no registered controller or scheme (the registered ones are listed).

    A :class:`ehagym.physics.params.SpecError`, the package's one settings error.
    """


def file_digest(paths: Iterable[str | os.PathLike[str] | Traversable]) -> str:
    """SHA-256 of the names and contents of ``paths``, in the given order (hex)."""
    h = hashlib.sha256()
    for p in paths:
        res = Path(p) if isinstance(p, str | os.PathLike) else p
        data = res.read_bytes()
        h.update(res.name.encode())
        h.update(len(data).to_bytes(8, "little"))
        h.update(data)
    return h.hexdigest()


def _config_blob(config: ConfigLike) -> str:
    """Canonical text of a config: a mapping as sorted JSON, a YAML path by its content."""
    if config is None:
        return "null"
    if isinstance(config, str | os.PathLike):
        return "file:" + file_digest([config])
    return json.dumps(config, sort_keys=True, default=repr)


@dataclass(frozen=True)
class Reproduction:
    """Where a named controller stands in the paper's experiment (``ehagym reproduce``).

    Parameters
    ----------
    column : str
        The column of the paper's Table II it is compared with (``PI``, ``QLFDOB``, ``Proposed``);
        the reproduction lists its controllers in the table's column order, then by name.
    settings : tuple of str or None
        The sensor settings whose default run includes it (``None``: every setting).
    study : str or None
        The tuning study whose committed config it runs with in each setting
        (``configs/controllers/tuned/<setting>/<study>.yaml``, where there is one).
    """

    column: str
    settings: tuple[str, ...] | None = None
    study: str | None = None


@dataclass(frozen=True)
class ControllerFactory:
    """What a name of the ``ehagym.controllers`` group points to.

    Parameters
    ----------
    build : callable
        ``build(env, config=None) -> Controller``; ``config`` is ``None``, a mapping of overrides
        or a YAML path, as the controller defines.
    files : tuple of paths
        Files whose content decides the controller besides ``config`` (its default config): their
        content enters :meth:`fingerprint`.
    doc : str
        One-line description (listed by ``ehagym evaluate --help``).
    box : path or None
        The law's search box for ``ehagym tune`` (YAML, the layout of ``configs/tuning/*.yaml``);
        ``None``: not a law of its own (a variant of one), tuned only with ``--box``.
    knobs : callable or None
        ``knobs(params) -> config``: the config of one point of the box (``None``: the box's
        names are config keys). A ``knobs`` with a method ``defaults(controller, box_params)``
        also maps the law's built default controller back to its point of the box (the warm
        start of a study); without it the warm start reads the controller's ``config``.
    reproduce : Reproduction or None
        Its place in ``ehagym reproduce`` (``None``: run there only when named by
        ``--controllers``).
    """

    build: Callable[..., Controller]
    files: tuple[str | os.PathLike[str] | Traversable, ...] = ()
    doc: str = ""
    box: str | os.PathLike[str] | Traversable | None = None
    knobs: Callable[[Mapping[str, Any]], dict[str, Any]] | None = None
    reproduce: Reproduction | None = None

    def __call__(self, env: Any, config: ConfigLike = None) -> Controller:
        """Build the controller for ``env``."""
        if config is None:
            return self.build(env)
        return self.build(env, config)

    def fingerprint(self, config: ConfigLike = None) -> str:
        """Content hash of what decides the controller: its files and ``config``."""
        return hashlib.sha256((file_digest(self.files) + _config_blob(config)).encode()).hexdigest()


@dataclass(frozen=True)
class ControllerScheme:
    """What a scheme of the ``ehagym.controller_schemes`` group points to.

    Parameters
    ----------
    load : callable
        ``load(path, env) -> Controller`` for the spec ``SCHEME:path``.
    files : callable
        ``files(path) -> list of paths``: every file the controller of ``path`` is loaded from
        (model weights, normalization statistics, configs); their content enters
        :meth:`fingerprint`. Raises :class:`FileNotFoundError` when ``path`` is not loadable.
    doc : str
        One-line description.
    """

    load: Callable[[str, Any], Controller]
    files: Callable[[str], list[Path]]
    doc: str = ""

    def __call__(self, path: str, env: Any) -> Controller:
        """Load the controller of ``path`` for ``env``."""
        return self.load(path, env)

    def fingerprint(self, path: str) -> str:
        """Content hash of every file the controller of ``path`` is loaded from."""
        return file_digest(self.files(path))


@dataclass(frozen=True)
class Command:
    """A subcommand of ``ehagym``: what a name of the ``ehagym.commands`` group points to.

    Parameters
    ----------
    help : str
        One-line description (listed by ``ehagym --help``).
    add_arguments : callable
        ``add_arguments(parser)``: declares the command's arguments on its ``argparse`` parser.
    run : callable
        ``run(args) -> int``: runs the command on the parsed arguments (the exit status).
    """

    help: str
    add_arguments: Callable[[Any], None]
    run: Callable[[Any], int]

    @classmethod
    def deferred(cls, load: Callable[[], ModuleType], help: str) -> Command:
        """A command whose module (``load()``, with ``add_arguments`` and ``run``) is imported when used.

        ``ehagym --help`` lists the command without importing it (so it pulls no torch or SB3).
        """
        return cls(help, lambda parser: load().add_arguments(parser), lambda args: load().run(args))


_GROUPS: dict[tuple[str, tuple[str, ...]], dict[str, EntryPoint]] = {}


def _group(group: str) -> dict[str, EntryPoint]:
    """The entry points of ``group``, read once per ``sys.path`` (a read scans every installed package)."""
    key = (group, tuple(sys.path))
    eps = _GROUPS.get(key)
    if eps is None:
        eps = _GROUPS[key] = {ep.name: ep for ep in entry_points(group=group)}
    return eps


def controller_names() -> list[str]:
    """Registered controller names (entry-point group ``ehagym.controllers``), sorted."""
    return sorted(_group(CONTROLLER_GROUP))


def scheme_names() -> list[str]:
    """Registered ``SCHEME:PATH`` schemes (entry-point group ``ehagym.controller_schemes``), sorted."""
    return sorted(_group(SCHEME_GROUP))


def command_names() -> list[str]:
    """Subcommands other packages register (entry-point group ``ehagym.commands``), sorted."""
    return sorted(_group(COMMAND_GROUP))


def command(name: str) -> Command:
    """The :class:`Command` registered as ``name`` (its entry point is imported only now).

    Raises
    ------
    KeyError
        On a name no package registers.
    """
    return _load(COMMAND_GROUP, name, Command)


def _unknown(spec: str) -> UnknownControllerError:
    return UnknownControllerError(
        f"unknown controller {spec!r}; registered controllers are {controller_names()}, or "
        f"SCHEME:PATH with a scheme in {scheme_names()} (e.g. residual:models/residual_pi_sac, "
        "sb3:SAC:path/model.zip)"
    )


def parse_spec(spec: str) -> tuple[str, str | None]:
    """Split a controller spec into ``(name_or_scheme, path)`` (``path`` is None for a name).

    Raises
    ------
    UnknownControllerError
        If ``spec`` is neither a registered name nor ``SCHEME:PATH`` of a registered scheme.
    """
    if spec in _group(CONTROLLER_GROUP):
        return spec, None
    scheme, sep, path = spec.partition(":")
    if sep and path and scheme in _group(SCHEME_GROUP):
        return scheme, path
    raise _unknown(spec)


def _load(group: str, name: str, kind: type) -> Any:
    obj = _group(group)[name].load()
    if not isinstance(obj, kind):
        raise TypeError(f"entry point {name!r} of group {group!r} is a {type(obj).__name__}, "
                        f"not a {kind.__module__}.{kind.__name__}")
    return obj


def make_controller(spec: str, env: Any, config: ConfigLike = None) -> Controller:
    """Build the controller of ``spec`` for ``env`` (its entry point is imported only now).

    Parameters
    ----------
    spec : str
        ``NAME`` or ``SCHEME:PATH`` (see the module docstring).
    env : gymnasium.Env
        The env the controller will run on (it reads the nominal parameters, never the plant).
    config : mapping, path or None
        Config overrides of a named controller (a scheme takes none).

    Raises
    ------
    UnknownControllerError
        On an unregistered name or scheme (the registered ones are listed).
    ValueError
        On a config given to a ``SCHEME:PATH`` controller.
    """
    name, path = parse_spec(spec)
    if path is None:
        return _load(CONTROLLER_GROUP, name, ControllerFactory)(env, config)
    if config:
        raise ValueError(f"controller {spec!r} is loaded from files and takes no config; got {config!r}")
    return _load(SCHEME_GROUP, name, ControllerScheme)(path, env)


def config_files(name: str) -> tuple[Path, ...]:
    """The files a named controller's default config comes from (its :class:`ControllerFactory` ``files``).

    Raises
    ------
    UnknownControllerError
        On an unregistered name.
    """
    return tuple(Path(str(f)) for f in factory(name).files)


def factory(name: str) -> ControllerFactory:
    """The :class:`ControllerFactory` of a registered name (its declaration: build, files, box, knobs).

    Raises
    ------
    UnknownControllerError
        On an unregistered name.
    """
    if name not in _group(CONTROLLER_GROUP):
        raise _unknown(name)
    return _load(CONTROLLER_GROUP, name, ControllerFactory)


def factories() -> dict[str, ControllerFactory]:
    """Every registered name and its :class:`ControllerFactory`, sorted by name (imports each entry point).

    An entry point of another type is left out here (:func:`make_controller` names it).
    """
    out = {}
    for name in controller_names():
        obj = _group(CONTROLLER_GROUP)[name].load()
        if isinstance(obj, ControllerFactory):
            out[name] = obj
    return out


def laws() -> list[str]:
    """The registered names that declare a search box, sorted: one per control law.

    The variants of a law (other default configs of the same law) declare none; the laws are
    what ``ehagym tune`` searches, what the speed suite times and the bases a residual policy is
    usually trained on.
    """
    return [name for name, f in factories().items() if f.box is not None]


def fingerprint(spec: str, config: ConfigLike = None) -> str:
    """Content hash of the controller ``spec`` would build: config and every file it comes from.

    Raises
    ------
    UnknownControllerError
        On an unregistered name or scheme.
    FileNotFoundError
        If a ``SCHEME:PATH`` controller's files do not exist.
    """
    name, path = parse_spec(spec)
    if path is None:
        return _load(CONTROLLER_GROUP, name, ControllerFactory).fingerprint(config)
    return _load(SCHEME_GROUP, name, ControllerScheme).fingerprint(path)
