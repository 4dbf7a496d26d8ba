"""The procedure registry: one declaration per procedure, parameters declared once.

A procedure is declared by one :class:`ProcedureSpec` (its CLI name, config type, run and
re-analysis functions, the instruments it needs and the result keys it reports), registered
with :func:`register_procedure`. Its settings are the fields of its config dataclass, each
carrying its command-line metadata through :func:`param` (PyMeasure-style)::

    @dataclass(frozen=True)
    class SweepConfig:
        device: str = field(metadata=param("--device", "", "catalog device id"))
        drive_vpp: float = field(
            default=0.02, metadata=param("--drive-vpp", "V", "AC drive at the die, pk-pk")
        )

The default is written only there: ``labgyro run NAME`` and its ``--help``, ``labgyro
analyze``, ``characterize`` and the report's recognition of a run file are built from the
registry (:func:`registered_procedures`, :func:`get_procedure`, :func:`config_params`).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from labgyro.run import results_json

__all__ = [
    "ConfigParam",
    "Param",
    "ProcedureSpec",
    "config_params",
    "declare_procedure",
    "get_procedure",
    "param",
    "register_procedure",
    "registered_procedures",
    "unregister_procedure",
]

#: Key of a dataclass field's metadata that holds its :class:`Param`.
PARAM_KEY = "labgyro.param"


@dataclass(frozen=True)
class Param:
    """Command-line metadata of one config field.

    Attributes
    ----------
    flag : str
        The option, e.g. ``"--drive-vpp"`` (its argparse ``dest`` follows from it).
    units : str
        Units of the option's value (``""`` for none).
    help : str
        What it sets (the default and the units are appended by the CLI).
    choices : tuple or None
        Allowed values.
    metavar : str or None
        Name of the value in the usage line.
    scale : float
        Field value = option value × ``scale`` (``--dwell-min`` of ``dwell_s``: 60).
    negate : bool
        A bool field that the (value-less) option turns off (``--no-agc`` of ``agc``).
    append : bool
        The option is given once per element of a tuple field (``--device`` of ``devices``).
    zero_means_none : bool
        An option value of 0 sets the field to None (``--watchdog-s 0``: no watchdog).
    optional : bool
        A field without default whose option may be omitted on the command line (the command
        finds the value elsewhere, e.g. a resumed run's file).
    """

    flag: str
    units: str = ""
    help: str = ""
    choices: tuple[Any, ...] | None = None
    metavar: str | None = None
    scale: float = 1.0
    negate: bool = False
    append: bool = False
    zero_means_none: bool = False
    optional: bool = False

    @property
    def dest(self) -> str:
        """The argparse destination of :attr:`flag` (``--drive-vpp`` → ``drive_vpp``)."""
        return self.flag.lstrip("-").replace("-", "_")


def param(
    flag: str,
    units: str = "",
    help: str = "",
    *,
    choices: tuple[Any, ...] | None = None,
    metavar: str | None = None,
    scale: float = 1.0,
    negate: bool = False,
    append: bool = False,
    zero_means_none: bool = False,
    optional: bool = False,
) -> dict[str, Param]:
    """The ``metadata`` of a config field that is set by the option ``flag``.

    See :class:`Param` for the arguments.
    """
    return {
        PARAM_KEY: Param(
            flag,
            units,
            help,
            choices=choices,
            metavar=metavar,
            scale=scale,
            negate=negate,
            append=append,
            zero_means_none=zero_means_none,
            optional=optional,
        )
    }


@dataclass(frozen=True)
class ConfigParam:
    """A config field with its :class:`Param` and its resolved value type.

    Attributes
    ----------
    name : str
        Field name.
    param : Param
        Its command-line metadata.
    kind : type
        Type of the value (of each element for a tuple field): float, int, str or bool.
    multiple : bool
        A ``tuple[X, ...]`` field.
    nullable : bool
        The field accepts None.
    default : Any
        The field's default (:data:`dataclasses.MISSING` when it has none).
    """

    name: str
    param: Param
    kind: type
    multiple: bool
    nullable: bool
    default: Any

    @property
    def required(self) -> bool:
        """The field has no default (the option must be given unless ``param.optional``)."""
        return self.default is dataclasses.MISSING


def _resolve(tp: Any) -> tuple[type, bool, bool]:
    """(value type, is a tuple, accepts None) of a field annotation."""
    nullable = False
    args = typing.get_args(tp)
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        nullable = type(None) in args
        rest = [a for a in args if a is not type(None)]
        tp = rest[0]
        args = typing.get_args(tp)
    if typing.get_origin(tp) is tuple:
        return args[0], True, nullable
    return tp, False, nullable


def config_params(config_type: type) -> list[ConfigParam]:
    """The fields of ``config_type`` that carry a :class:`Param`, in declaration order."""
    hints = typing.get_type_hints(config_type)
    out: list[ConfigParam] = []
    for f in dataclasses.fields(config_type):
        p = f.metadata.get(PARAM_KEY)
        if p is None:
            continue
        kind, multiple, nullable = _resolve(hints[f.name])
        default = f.default
        if f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        out.append(ConfigParam(f.name, p, kind, multiple, nullable, default))
    return out


@dataclass(frozen=True)
class ProcedureSpec:
    """One procedure, declared once.

    Attributes
    ----------
    name : str
        The CLI name and the run file's ``procedure`` (``"rate-table"``).
    config : type
        The config dataclass; its fields carry their :func:`param` metadata.
    run : callable
        ``run(station, cfg, out_path, *, progress=None, overwrite=False, ...) -> outcome``.
    analyze : callable or None
        Re-analysis of a run file: ``analyze(run_file) -> dict`` (None: the procedure has
        none).
    instruments : frozenset of str
        Station instruments it needs (``"hf2"``, ``"table"``, ``"plate"``, ``"spectrum"``).
    summary : mapping
        The main result keys and their units (``{"f0_hz": "Hz", "q": ""}``; dotted for nested
        results, ``"drive.f0_hz"``).
    help : str
        One line: what it measures.
    description : str
        A paragraph for ``labgyro run NAME --help`` (default: ``help``).
    result_groups : tuple of str
        Result name prefixes nested in the JSON form (three-omega's modes: ``drive_f0_hz``
        -> ``drive: {f0_hz}``; see :func:`labgyro.run.results_json`).
    results_of : callable or None
        ``results_of(outcome, device) -> dict``: the JSON form of one device's results of a
        completed run, for a procedure whose JSON holds more than its results (None: the
        :func:`labgyro.run.results_json` of ``outcome.results``). ``outcome.results`` is
        always ``dict[str, Result]``, as :func:`labgyro.run.read_run` gives the file's.
    """

    name: str
    config: type
    run: Callable[..., Any]
    analyze: Callable[[Any], dict[str, Any]] | None = None
    instruments: frozenset[str] = frozenset({"hf2"})
    summary: Mapping[str, str] = dataclasses.field(default_factory=dict)
    help: str = ""
    description: str = ""
    result_groups: tuple[str, ...] = ()
    results_of: Callable[[Any, str], dict[str, Any]] | None = None

    def plain_results(self, outcome: Any, device: str) -> dict[str, Any]:
        """The JSON form of ``outcome``'s results for ``device`` (what ``labgyro run
        --json`` prints and ``characterize`` records): :attr:`results_of`, else the one
        conversion :func:`labgyro.run.results_json` of ``outcome.results``."""
        if self.results_of is not None:
            return self.results_of(outcome, device)
        return results_json(outcome.results, groups=self.result_groups)

    def params(self) -> list[ConfigParam]:
        """The configurable fields of :attr:`config` (see :func:`config_params`)."""
        return config_params(self.config)

    def config_for(self, device: str, **settings: Any) -> Any:
        """The config of a run on one ``device`` (``devices=(device,)`` for a multi-die
        procedure), the other fields ``settings`` or their defaults."""
        names = {f.name for f in dataclasses.fields(self.config)}
        key = "device" if "device" in names else "devices"
        return self.config(**{key: device if key == "device" else (device,)}, **settings)


#: The resolved specs, by name.
_REGISTRY: dict[str, ProcedureSpec] = {}
#: Declared but not yet built specs: a function that imports the procedure's module and
#: builds its spec (:func:`declare_procedure`).
_PENDING: dict[str, Callable[[], ProcedureSpec]] = {}
#: Every known name, in declaration (or registration) order.
_ORDER: dict[str, None] = {}


def _declare_builtin() -> None:
    """Declare the built-in procedures (``procedures._specs``; imports no protocol)."""
    import procedures._specs  # noqa: F401  (declares on import, once)


def declare_procedure(name: str, build: Callable[[], ProcedureSpec]) -> None:
    """Declare procedure ``name``, whose spec ``build()`` makes on first use.

    ``build`` imports the procedure's protocol module, so that :func:`get_procedure` of one
    procedure (a report of its run file) imports that module only; :func:`registered_procedures`
    builds them all.
    """
    if name not in _REGISTRY:
        _PENDING[name] = build
    _ORDER.setdefault(name)


def _resolve_pending(name: str) -> None:
    """Build and register the declared spec ``name``, if it is pending."""
    build = _PENDING.pop(name, None)
    if build is None:
        return
    spec = build()
    if spec.name != name:
        raise ValueError(f"procedure declared as {name!r} built a spec named {spec.name!r}")
    register_procedure(spec)


def register_procedure(spec: ProcedureSpec) -> ProcedureSpec:
    """Register ``spec`` under ``spec.name`` (once: a second, different one raises)."""
    _declare_builtin()
    _resolve_pending(spec.name)
    known = _REGISTRY.get(spec.name)
    if known is not None and known != spec:
        raise ValueError(f"procedure {spec.name!r} is already registered")
    if not dataclasses.is_dataclass(spec.config):
        raise TypeError(f"{spec.name}: config {spec.config!r} is not a dataclass")
    _REGISTRY[spec.name] = spec
    _ORDER.setdefault(spec.name)
    return spec


def get_procedure(name: str) -> ProcedureSpec:
    """The registered procedure ``name`` (importing its protocol module on first use).

    Raises
    ------
    KeyError
        No procedure of that name (the message lists the known ones).
    """
    _declare_builtin()
    _resolve_pending(name)
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"no procedure {name!r}; known: {', '.join(_ORDER)}") from None


def unregister_procedure(name: str) -> None:
    """Forget a registered procedure (tests that register a toy one)."""
    _declare_builtin()
    if name not in _ORDER:
        raise KeyError(name)
    _PENDING.pop(name, None)
    _REGISTRY.pop(name, None)
    del _ORDER[name]


def registered_procedures() -> tuple[ProcedureSpec, ...]:
    """Every registered procedure, in registration order (builds every declared one)."""
    _declare_builtin()
    for name in list(_ORDER):
        _resolve_pending(name)
    return tuple(_REGISTRY[name] for name in _ORDER)
