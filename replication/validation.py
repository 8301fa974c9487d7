"""One way to refuse a bad value: the error classes, the message, and the bounds.

Every check in the package raises a subclass of :class:`ReplicationError` with one message
format, naming what was wrong and what is allowed::

    scenario field 'pitch_limit' is -1.0; allowed: a number in (0, 90]
    agent field 'alpha' is 1.5; allowed: a number in (0, 1]
    parameter 'seeds' is []; allowed: a non-empty list of distinct values, each an integer in [0, 4294967295]

A bound is a small frozen object (:class:`Integer`, :class:`Number`, :class:`Boolean`,
:class:`Choice`, :class:`InstanceOf`, :class:`OrNone`, :class:`ListOf`) that knows what it accepts and how
to say so; modules keep their fields' bounds in a table (``name -> bound``) and check them
with :func:`check_fields`, so adding or tightening a bound is a one-line change. Booleans
are refused wherever a number is meant (``True`` is not the integer 1 here).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, NoReturn

import numpy as np


class ReplicationError(ValueError):
    """A name or value the package does not accept, found before anything runs."""

    what: ClassVar[str] = "value"
    """The noun of the message: ``<what> 'name' is <value>; allowed: <allowed>``."""


class ScenarioError(ReplicationError):
    """A scenario name, field or value that is not allowed."""

    what = "scenario field"


class ConfigError(ReplicationError):
    """An agent hyperparameter outside its allowed values."""

    what = "agent field"


class SweepError(ReplicationError):
    """A bad run specification, or a run that failed."""

    what = "run field"


class ParameterError(ReplicationError):
    """A notebook (or pipeline) parameter outside its allowed values."""

    what = "parameter"


class ActionError(ReplicationError):
    """An action that is not one of the environment's (a vector, a string, a bool...)."""

    what = "action"


class SettingError(ReplicationError):
    """An environment variable the package reads (``REPLICATION_WORKERS``,
    ``DASK_SCHEDULER``) with a value it cannot use."""

    what = "environment variable"


class StorageError(ReplicationError):
    """A results or runs directory that cannot be written, found before any compute."""

    what = "directory"


class BusyError(ReplicationError):
    """A results directory or a run that another process holds: another pipeline's
    settings or code version, or a holder that stopped (suspended) while holding it."""

    what = "lock"


def message(what: str, name: str, value: Any, allowed: str) -> str:
    """The one message format: ``<what> 'name' is <value!r>; allowed: <allowed>``."""
    return f"{what} {name!r} is {value!r}; allowed: {allowed}"


def fail(
    error: type[ReplicationError],
    name: str,
    value: Any,
    allowed: str,
    what: str | None = None,
    where: str = "",
) -> NoReturn:
    """Raises ``error`` with :func:`message` (``what`` defaults to the error's noun)."""
    raise error(where + message(what or error.what, name, value, allowed))


def unknown(
    error: type[ReplicationError], noun: str, names: Iterable[str], allowed: Iterable[str]
) -> NoReturn:
    """Raises ``error``: ``unknown <noun> 'a', 'b'; allowed: x, y``."""
    raise error(f"unknown {noun} {', '.join(map(repr, names))}; allowed: {', '.join(allowed)}")


def is_integer(value: Any) -> bool:
    """An int or numpy integer, not a bool."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def is_number(value: Any) -> bool:
    """A finite int or float (numpy included), not a bool."""
    return (
        isinstance(value, (int, float, np.integer, np.floating))
        and not isinstance(value, (bool, np.bool_))
        and math.isfinite(value)
    )


def _g(x: float) -> str:
    return f"{x:g}"


class Bound:
    """What a value may be; subclasses say how to test it and how to describe it."""

    def accepts(self, value: Any) -> bool:  # pragma: no cover - abstract
        """True if ``value`` is allowed."""
        raise NotImplementedError

    def allowed(self) -> str:  # pragma: no cover - abstract
        """What is allowed, in words (the end of the message)."""
        raise NotImplementedError

    def refusal(self, value: Any) -> str | None:
        """None if ``value`` is allowed, else why not ("" when :meth:`allowed` says it)."""
        return None if self.accepts(value) else ""

    def check(
        self,
        name: str,
        value: Any,
        error: type[ReplicationError] = ReplicationError,
        what: str | None = None,
        where: str = "",
    ) -> Any:
        """Returns ``value`` if allowed, else raises ``error`` naming ``name``."""
        why = self.refusal(value)
        if why is not None:
            fail(error, name, value, self.allowed() + (f" ({why})" if why else ""), what, where)
        return value


@dataclass(frozen=True)
class Integer(Bound):
    """An integer ``lo <= x <= hi`` (either end may be open-ended: None)."""

    lo: int | None = None
    hi: int | None = None

    def accepts(self, value: Any) -> bool:
        """True for an integer within the bounds."""
        return (
            is_integer(value)
            and (self.lo is None or value >= self.lo)
            and (self.hi is None or value <= self.hi)
        )

    def allowed(self) -> str:
        """``an integer >= 1``, ``an integer in [0, 4294967295]``."""
        if self.lo is not None and self.hi is not None:
            return f"an integer in [{self.lo}, {self.hi}]"
        if self.lo is not None:
            return f"an integer >= {self.lo}"
        if self.hi is not None:
            return f"an integer <= {self.hi}"
        return "an integer"


@dataclass(frozen=True)
class Number(Bound):
    """A finite number in ``[lo, hi]``, either end open if ``lo_open`` / ``hi_open``."""

    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False

    def accepts(self, value: Any) -> bool:
        """True for a finite number within the bounds."""
        if not is_number(value):
            return False
        above = value > self.lo if self.lo_open else value >= self.lo
        below = value < self.hi if self.hi_open else value <= self.hi
        return above and below

    def allowed(self) -> str:
        """``a number in (0, 1]``, ``a number > 0``, ``a finite number``."""
        lo, hi = math.isfinite(self.lo), math.isfinite(self.hi)
        if lo and hi:
            left, right = "(" if self.lo_open else "[", ")" if self.hi_open else "]"
            return f"a number in {left}{_g(self.lo)}, {_g(self.hi)}{right}"
        if lo:
            return f"a number {'>' if self.lo_open else '>='} {_g(self.lo)}"
        if hi:
            return f"a number {'<' if self.hi_open else '<='} {_g(self.hi)}"
        return "a finite number"


@dataclass(frozen=True)
class Boolean(Bound):
    """``True`` or ``False`` (not 0 or 1)."""

    def accepts(self, value: Any) -> bool:
        """True for a bool."""
        return isinstance(value, (bool, np.bool_))

    def allowed(self) -> str:
        """``True or False``."""
        return "True or False"


@dataclass(frozen=True)
class Choice(Bound):
    """One of a fixed set of values."""

    options: tuple

    def accepts(self, value: Any) -> bool:
        """True for one of the options (a bool never matches a non-bool option)."""
        return any(
            value == o and isinstance(value, bool) == isinstance(o, bool) for o in self.options
        )

    def allowed(self) -> str:
        """``one of a, b, c``."""
        shown = (str(o) if isinstance(o, str) and o else repr(o) for o in self.options)
        return "one of " + ", ".join(shown)


@dataclass(frozen=True)
class InstanceOf(Bound):
    """An instance of a class (e.g. a nested config object)."""

    cls: type
    description: str = ""
    """What is allowed, in words (default: ``a <class name>``)."""

    def accepts(self, value: Any) -> bool:
        """True for an instance of :attr:`cls`."""
        return isinstance(value, self.cls)

    def allowed(self) -> str:
        """``an Exploration``, or :attr:`description`."""
        return self.description or f"a {self.cls.__name__}"


@dataclass(frozen=True)
class OrNone(Bound):
    """``None`` or a value the inner bound accepts."""

    inner: Bound

    def accepts(self, value: Any) -> bool:
        """True for None or an accepted value."""
        return value is None or self.inner.accepts(value)

    def allowed(self) -> str:
        """``None or <inner>``."""
        return f"None or {self.inner.allowed()}"


@dataclass(frozen=True)
class ListOf(Bound):
    """A list or tuple of at least ``min_len`` items, each accepted by ``item``."""

    item: Bound
    min_len: int = 1
    distinct: bool = False
    increasing: bool = False
    """Strictly increasing (implies distinct)."""

    def accepts(self, value: Any) -> bool:
        """True for a list or tuple meeting every condition."""
        return self.refusal(value) is None

    def refusal(self, value: Any) -> str | None:
        """None if accepted, else why not (a bad item, a repeat...)."""
        if not isinstance(value, (list, tuple)):
            return "not a list"
        if len(value) < self.min_len:
            return "too short"
        for v in value:
            if not self.item.accepts(v):
                return f"bad: {v!r}"
        if self.distinct and len(set(value)) != len(value):
            return "repeated values"
        if self.increasing and any(b <= a for a, b in zip(value, value[1:], strict=False)):
            return "not strictly increasing"
        return None

    def allowed(self) -> str:
        """``a non-empty list of distinct values, each an integer >= 0``."""
        size = {0: "a list", 1: "a non-empty list"}.get(
            self.min_len, f"a list of {self.min_len} or more"
        )
        order = (
            " of strictly increasing values"
            if self.increasing
            else (" of distinct values" if self.distinct else "")
        )
        return f"{size}{order}, each {self.item.allowed()}"


@dataclass(frozen=True)
class Histogram(Bound):
    """Empty, or shares of 0, 1, 2, ... (up to ``max_len`` entries): finite numbers >= 0
    summing to 1 (within 1e-9), with some weight beyond the first entry."""

    max_len: int = 16

    def accepts(self, value: Any) -> bool:
        """True for an empty sequence or a histogram meeting every condition."""
        return self.refusal(value) is None

    def refusal(self, value: Any) -> str | None:
        """None if accepted, else why not (a negative share, a sum other than 1...)."""
        if not isinstance(value, (list, tuple)):
            return "not a list"
        if not value:
            return None
        if len(value) > self.max_len:
            return "too long"
        if not all(is_number(v) and v >= 0.0 for v in value):
            return "a share that is negative or not a finite number"
        if abs(math.fsum(value) - 1.0) > 1e-9:
            return f"shares sum to {math.fsum(value):g}, not 1"
        if value[0] >= 1.0:
            return "all the weight on the first entry"
        return None

    def allowed(self) -> str:
        """``empty, or up to 16 shares >= 0 summing to 1 ...``."""
        return (
            f"empty, or up to {self.max_len} shares >= 0 of 0, 1, 2, ... summing to 1, "
            "not all on the first"
        )


#: A run's seed: what numpy's ``RandomState`` accepts (and what a parquet ``uint32``
#: column holds); every seed of the package (runs, ``env.load``, notebooks) follows it.
SEED = Integer(0, 2**32 - 1)
#: A list of seeds: one run each, so a repeated seed would duplicate rows.
SEEDS = ListOf(SEED, distinct=True)
#: The largest count of anything (iterations, episodes, steps, updates, widths): 2**31 - 1.
#: The compiled loops count in int64, but a count must also fit the int32 of a parquet
#: column or a torch index, and 2**31 iterations of 1 ms are 25 days of simulated time
#: per episode; the paper's runs count to 2000. (2**63 wrapped the old C loop's cap.)
COUNT_MAX = 2**31 - 1
#: A count of episodes, iterations, steps... that must be positive.
POSITIVE = Integer(1, COUNT_MAX)
#: A count where 0 means none or off (pre-fill steps, updates, target-network period).
COUNT = Integer(0, COUNT_MAX)
#: Replay capacity, transitions: preallocated at 33 bytes each, so 10**7 is 330 MB (the
#: notebook's is 1000).
MEMORY = Integer(1, 10**7)
#: A hidden layer's width: a 2 x 4096 network has 17 M weights, 10**5 times the paper's
#: 2 x 40; beyond it torch allocates gigabytes per layer.
WIDTH = Integer(1, 4096)
#: Pitch bins of the Q table: 10**5 bins of 10 actions are 8 MB per rate bin (paper: 20).
PITCH_BINS = Integer(2, 10**5)
#: Physics steps per agent iteration. 10 000 steps of the default 1 ms are 10 s of
#: simulated time per iteration, far past any reading of the paper (1 or 100); 10**8 would
#: hang on the first step and 10**12 overflows inside ``mj_step``.
CONTROL_PERIOD = Integer(1, 10_000)
#: MuJoCo's offscreen framebuffer, (width, height) in pixels: the MJCF's
#: ``<global offwidth offheight>`` (``replication.world.model``; a test keeps them equal).
#: Nothing renders larger.
FRAMEBUFFER = (640, 480)
#: A rendered image's width and height, pixels (at most the framebuffer's).
RENDER_WIDTH = Integer(1, FRAMEBUFFER[0])
RENDER_HEIGHT = Integer(1, FRAMEBUFFER[1])
#: A learning rate alpha.
ALPHA = Number(0.0, 1.0, lo_open=True)
#: A discount gamma.
GAMMA = Number(0.0, 1.0)


def check_fields(
    obj: Any,
    bounds: Mapping[str, Bound],
    error: type[ReplicationError],
    prefix: str = "",
) -> None:
    """Checks ``getattr(obj, name)`` against each bound of the table (a frozen config)."""
    for name, bound in bounds.items():
        bound.check(prefix + name, getattr(obj, name), error)


def check_names(
    given: Iterable[str], known: Sequence[str], error: type[ReplicationError], noun: str
) -> None:
    """Raises ``unknown <noun> ...`` for names not in ``known``."""
    bad = sorted(set(given) - set(known))
    if bad:
        unknown(error, noun, bad, known)
