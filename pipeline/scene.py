"""The scene interface and the scene registry.

A *scene* is one family of numerical experiments (e.g. ``derivatives``, ``convection``).
It declares its parameters (:class:`Param`), its output variables (:class:`VarMeta`) and
how to compute one case (:meth:`Scene.run`). Everything else -- spec validation, the
cartesian sweep, case files, the summary, tables and checks -- is generic and lives in the
rest of :mod:`pipeline`.

Scenes register themselves with the :func:`register_scene` class decorator into
:data:`SCENES` (filled by :mod:`pipeline.registry`); the same keys drive spec
validation and the CLI.

Example::

    from pipeline.scene import Param, Scene, at_least, param_table, register_scene
    from pipeline.variables import VarMeta

    @register_scene
    class Toy(Scene):
        name = "toy"
        params = param_table(
            Param("a", int, check=at_least(1), doc="resolution"),
            Param("method", str, default="plus", choices=("plus", "times")),
        )
        variables = {"err_u": VarMeta("1", "relative error of u")}

        def run(self, case, cache):
            return xr.Dataset({"err_u": 1.0 / case["a"] ** 2})
"""
from __future__ import annotations

import difflib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, ClassVar, Protocol

from pipeline.variables import VARIABLES, VarMeta

if TYPE_CHECKING:  # pragma: no cover
    import xarray as xr

__all__ = [
    "REQUIRED", "Param", "Registered", "SweepView", "Case", "VarMeta", "Scene", "SCENES", "register_scene", "param_table",
    "at_least", "greater_than", "at_most", "between",
]


class _Required:
    """Sentinel: the parameter has no default and must be given in the spec."""

    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()


class SweepView(Protocol):
    """What a scene sees of a spec when it remarks on it (:meth:`Scene.warnings`): the
    keys the spec gave, each key's values, and its cases (a :class:`pipeline.spec.Spec`
    is one; the spec is handed its scene, the scene never imports the spec)."""

    given: set[str]

    def values(self, key: str) -> tuple: ...

    def cases(self) -> list: ...


class Registered(Sequence):
    """The choices of a parameter read from a registry when asked, not when declared: the
    keys of ``registry`` (e.g. :data:`mmsph_core.methods.METHODS`) whose entries pass
    ``keep``. A method registered after the scene was imported is a choice at once."""

    def __init__(self, registry: Mapping, keep: Callable[[Any], bool] | None = None):
        self._registry, self._keep = registry, keep

    def _names(self) -> tuple:
        return tuple(k for k, v in self._registry.items() if self._keep is None or self._keep(v))

    def __getitem__(self, i):
        return self._names()[i]

    def __len__(self) -> int:
        return len(self._names())

    def __contains__(self, value) -> bool:
        return value in self._names()

    def __eq__(self, other) -> bool:
        return tuple(self) == tuple(other) if isinstance(other, (tuple, list, Registered)) else NotImplemented

    def __hash__(self) -> int:
        return hash(self._names())

    def __repr__(self) -> str:
        return repr(self._names())


@dataclass(frozen=True)
class Param:
    """One declared parameter of a scene.

    Attributes:
        name: key in the spec (``[sweep]`` or ``[params]``) and in the case dict; a swept
            parameter becomes a dimension of this name.
        type: accepted Python type(s) after TOML parsing: ``int``, ``float`` (ints are
            accepted and converted), ``str``, ``bool`` or ``list`` (see ``item_type``).
            ``bool`` is never accepted for ``int``/``float``.
        default: value used when the spec omits the key; :data:`REQUIRED` if it must be given.
        check: ``check(value) -> str | None``, an error text (e.g. ``"must be >= 1"``) or
            None; for list params it gets the whole list. Helpers: :func:`at_least` etc.
            carry an ``allowed`` text used in error messages.
        choices: allowed values (for list params: allowed items), e.g. the method names
            (:class:`Registered`: read from a registry when asked).
        sweepable: whether the key may appear under ``[sweep]`` (list params may not).
        doc: one-line description, shown in errors, ``mmx scenes`` and as the
            ``long_name`` of the coordinate.
        item_type: element type of a ``list`` param.
        units: CF ``units`` of the coordinate when swept ("1" for dimensionless).
    """

    name: str
    type: type | tuple[type, ...]
    default: Any = REQUIRED
    check: Callable[[Any], str | None] | None = None
    choices: tuple | None = None
    sweepable: bool = True
    doc: str = ""
    item_type: type | tuple[type, ...] | None = None
    units: str = ""

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    @property
    def types(self) -> tuple[type, ...]:
        return self.type if isinstance(self.type, tuple) else (self.type,)

    def allowed(self) -> str:
        """Human description of what the parameter accepts, for error messages."""
        if list in self.types:
            items = _type_words(self.item_type) if self.item_type else "values"
            text = f"a list of {items}"
            if self.choices:
                text += " from " + ", ".join(_choice_word(c) for c in self.choices)
        else:
            text = _type_word(self.types)
            if self.choices:
                text = "one of " + ", ".join(_choice_word(c) for c in self.choices)
        extra = getattr(self.check, "allowed", "") if self.check else ""
        if extra:
            text += f" {extra}"
        return text


def _choice_word(choice: Any) -> str:
    """A choice as a spec writes it: booleans as TOML's ``true``/``false``."""
    if isinstance(choice, bool):
        return "true" if choice else "false"
    return repr(choice)


def _type_word(types: tuple[type, ...]) -> str:
    words = {int: "an integer", float: "a number", str: "a string", bool: "true or false",
             list: "a list"}
    return " or ".join(words.get(t, t.__name__) for t in types)


def _type_words(t: type | tuple[type, ...]) -> str:
    words = {int: "integers", float: "numbers", str: "strings", bool: "booleans"}
    ts = t if isinstance(t, tuple) else (t,)
    return " or ".join(words.get(x, x.__name__) for x in ts)


def param_table(*params: Param) -> dict[str, Param]:
    """``{p.name: p}`` in the given order (the order shown in help and errors)."""
    out: dict[str, Param] = {}
    for p in params:
        if p.name in out:
            raise ValueError(f"parameter {p.name!r} declared twice")
        out[p.name] = p
    return out


# ----------------------------------------------------------------------------- checks
def _make_check(test: Callable[[float], bool], allowed: str) -> Callable[[Any], str | None]:
    def check(value: Any) -> str | None:
        return None if test(value) else f"must be {allowed}"

    check.allowed = allowed  # type: ignore[attr-defined]
    return check


def at_least(lo: float) -> Callable[[Any], str | None]:
    """Check ``value >= lo``."""
    return _make_check(lambda v: v >= lo, f">= {lo}")


def greater_than(lo: float) -> Callable[[Any], str | None]:
    """Check ``value > lo``."""
    return _make_check(lambda v: v > lo, f"> {lo}")


def at_most(hi: float) -> Callable[[Any], str | None]:
    """Check ``value <= hi``."""
    return _make_check(lambda v: v <= hi, f"<= {hi}")


def between(lo: float, hi: float, *, open_lo: bool = False,
            open_hi: bool = False) -> Callable[[Any], str | None]:
    """Check ``lo <= value <= hi`` (each end optionally open)."""
    def test(v: float) -> bool:
        ok_lo = v > lo if open_lo else v >= lo
        ok_hi = v < hi if open_hi else v <= hi
        return ok_lo and ok_hi

    text = f"in {'(' if open_lo else '['}{lo}, {hi}{')' if open_hi else ']'}"
    return _make_check(test, text)


# ----------------------------------------------------------------------------- scene
class Case(Mapping):
    """The frozen, typed parameters of one case, built from a scene's :class:`Param` table.

    Read as ``case["n"]`` or ``case.n``; every declared parameter is present (defaults
    filled), nothing else is: an unknown name raises ``KeyError`` with the scene's
    parameters and a did-you-mean, so a misspelt key in a scene fails at once instead of
    reading a default. Values have their declared types (ints given for floats become
    floats; lists become tuples). It cannot be changed: a scene that needs a variant builds
    a dict (``{**case, "n": 8}``).
    """

    __slots__ = ("_scene", "_values")

    def __init__(self, scene: "Scene", params: Mapping[str, Any]):
        table = scene.params
        unknown = sorted(set(params) - set(table))
        if unknown:
            raise KeyError(f"scene {scene.name!r} has no parameter(s) {unknown}; "
                           f"its parameters: {', '.join(table)}")
        values = {}
        for name, p in table.items():
            if name in params:
                v = params[name]
            elif p.required:
                raise KeyError(f"scene {scene.name!r}: parameter {name!r} is required")
            else:
                v = p.default
            if float in p.types and isinstance(v, int) and not isinstance(v, bool):
                v = float(v)
            if isinstance(v, list):
                v = tuple(v)
            values[name] = v
        object.__setattr__(self, "_scene", scene.name)
        object.__setattr__(self, "_values", values)

    def __getitem__(self, name: str) -> Any:
        try:
            return self._values[name]
        except KeyError:
            near = difflib.get_close_matches(str(name), list(self._values), n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise KeyError(f"case of scene {self._scene!r} has no parameter {name!r}{hint}") from None

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        try:
            return self[name]
        except KeyError as e:
            raise AttributeError(str(e)) from None

    def __setattr__(self, name, value):
        raise AttributeError(f"a case is frozen; build a new one (e.g. {{**case, {name!r}: ...}})")

    def __setitem__(self, name, value):
        raise TypeError(f"a case is frozen; build a new one (e.g. {{**case, {name!r}: ...}})")

    def __iter__(self):
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def __hash__(self) -> int:
        return hash((self._scene, tuple(self._values.items())))

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}={v!r}" for k, v in self._values.items())
        return f"Case[{self._scene}]({inner})"


class Scene:
    """Base class of a scene; subclass, set the class attributes, decorate with
    :func:`register_scene`.

    Attributes:
        name: registry key, the ``scene = "..."`` of a spec.
        version: bump when the numerics change, so stored case files are recomputed
            (it is stored in each case file and compared on reuse).
        params: declared parameters, ``{name: Param}`` (see :func:`param_table`).
        variables: metadata of the scene's output variables and coordinates; names not
            found here are looked up in :data:`pipeline.variables.VARIABLES`.
        summary_dims: extra (non-swept) dims allowed in ``summary.nc``; a variable goes
            into the summary iff its dims are a subset of these (scalars always do).
        share_keys: params whose equal values let cases share ``cache`` content; cases
            are ordered so that equal share-key values run consecutively.
        conventions: text stored as the ``conventions`` attribute of the summary.
        rtol, atol: tolerance of ``mmx check`` for non-integer variables.
        headline: shell-style patterns of the columns ``mmx table`` shows by default
            (those the summary has; the errors ``err_*`` unless a scene names more).
    """

    name: ClassVar[str] = ""
    version: ClassVar[str] = "1"
    params: ClassVar[dict[str, Param]] = {}
    variables: ClassVar[dict[str, VarMeta]] = {}
    summary_dims: ClassVar[tuple[str, ...]] = ()
    share_keys: ClassVar[tuple[str, ...]] = ()
    conventions: ClassVar[str] = ""
    rtol: ClassVar[float] = 1e-6
    atol: ClassVar[float] = 0.0
    headline: ClassVar[tuple[str, ...]] = ("err_*",)

    def check_case(self, case: dict[str, Any]) -> str | None:
        """Error text if this combination of (individually valid) values is impossible."""
        return None

    def unavailable_value(self, key: str, value: Any) -> str | None:
        """Why ``key = value`` cannot run on this machine (an optional package missing), or
        None; swept values with a reason are skipped (:func:`pipeline.spec.drop_unavailable`)."""
        return None

    def choice_hint(self, key: str, value: Any) -> str | None:
        """What to tell a spec whose ``key = value`` is not a choice (another name for one), or
        None: the error then adds a general hint (:func:`pipeline.spec.choice_hint`)."""
        return None

    def warnings(self, spec: SweepView) -> list[str]:
        """Non-fatal remarks on a valid spec, e.g. ``"sph cannot give fxx: err_fxx will be NaN"``."""
        return []

    def case(self, params: Mapping[str, Any]) -> Case:
        """The frozen, typed :class:`Case` of these parameters (defaults filled)."""
        return Case(self, params)

    def run(self, case: Case, cache: dict) -> xr.Dataset:
        """Compute one case.

        Parameters
        ----------
        case
            The full resolved parameter set, a frozen :class:`Case` (read ``case["n"]``
            or ``case.n``; defaults filled).
        cache
            Per-process dict the scene may use to reuse point clouds or neighbourhoods
            between consecutive cases (see ``share_keys``); the scene bounds its size.

        Returns
        -------
        xarray.Dataset
            Scalar variables, optionally variables along extra dims (``summary_dims``,
            e.g. ``time``) and per-particle arrays (e.g. dim ``particle``). Dims must
            not be named like a parameter. Every data variable must have metadata in
            ``variables`` or the central table.
        """
        raise NotImplementedError

    def is_fast(self, case: dict[str, Any]) -> bool:
        """Whether ``mmx check`` recomputes this case by default (the CI subset)."""
        return True

    def cost(self, case: dict[str, Any]) -> float:
        """A rough run time (any unit, compared within a table): ``mmx check`` recomputes
        the cheapest case of a table without a fast one, so every table is guarded."""
        return 1.0

    def equivalent(self, case: dict[str, Any]) -> dict[str, Any]:
        """``case`` with every parameter its result ignores set to one value (default: none
        ignored). A sweep computes one of equal equivalents and copies it (``mmx_same_as``)."""
        return dict(case)

    def tolerance(self, row: dict[str, str], column: str) -> tuple[float, float]:
        """``(rtol, atol)`` with which ``mmx check`` compares the stored value of ``column``
        in ``row`` (``{column: stored text}``): :attr:`rtol` and :attr:`atol`, widened where the
        row's own diagnostics (a rounding floor) bound how far rounding can move it."""
        return self.rtol, self.atol

    def expected_order(self, case: dict[str, Any], variable: str) -> float | None:
        """Theoretical convergence order of ``variable`` in the spacing (for reference
        slopes in plots), or None if unknown."""
        return None

    def meta(self, var: str) -> VarMeta | None:
        """Metadata of ``var``: the scene table first, then the central table."""
        return self.variables.get(var) or VARIABLES.get(var)

    def __repr__(self) -> str:
        return f"<scene {self.name!r}>"


SCENES: dict[str, Scene] = {}
"""Registry ``{name: scene instance}``; import :mod:`pipeline.registry` to have it filled."""


def register_scene(cls: type[Scene]) -> type[Scene]:
    """Class decorator: check the declaration, instantiate and store it in :data:`SCENES`.

    Registering the same name again replaces the entry only if it is the same class
    (same qualified name), e.g. on module re-import; otherwise ``ValueError``.
    """
    if not (isinstance(cls, type) and issubclass(cls, Scene)):
        raise TypeError("register_scene decorates subclasses of pipeline.scene.Scene")
    name = cls.name
    if not name or not isinstance(name, str):
        raise ValueError(f"{cls.__qualname__}: a scene needs a non-empty str `name`")
    old = SCENES.get(name)
    if old is not None and type(old).__qualname__ != cls.__qualname__:
        raise ValueError(f"scene {name!r} already registered by {type(old).__qualname__}")
    problems = _declaration_problems(cls)
    if problems:
        raise ValueError(f"scene {name!r}: " + "; ".join(problems))
    SCENES[name] = cls()
    return cls


_TOP_LEVEL = {"name", "scene", "description", "sweep", "params"}


def _declaration_problems(cls: type[Scene]) -> list[str]:
    out = []
    for key, p in cls.params.items():
        if not isinstance(p, Param) or p.name != key:
            out.append(f"params[{key!r}] must be a Param named {key!r}")
            continue
        if key in _TOP_LEVEL:
            out.append(f"param name {key!r} is reserved")
        if list in p.types and p.sweepable:
            out.append(f"list param {key!r} must have sweepable=False")
        if key in cls.variables:
            out.append(f"{key!r} is both a param and a variable")
    for k in cls.share_keys:
        if k not in cls.params:
            out.append(f"share key {k!r} is not a param")
    for d in cls.summary_dims:
        if d in cls.params:
            out.append(f"summary dim {d!r} clashes with a param")
    return out
