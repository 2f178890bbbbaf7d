"""Claims as data: a claim of the paper, its verdict rule, and the rule's text from one object.

A :class:`Claim` is defined once, at module level in its figure's module
(``taifric/paper/figures/figNN.py``): which figure and panel, what the paper says, and a
:class:`Rule` — the condition for "reproduces" and (optionally) the one for "partly", each
built from named measured quantities (:class:`Q`), numbers and comparisons. The same Rule
object decides the verdict (:meth:`Rule.verdict`, from the measured values) and writes the
rule's text for REPORT.md (:meth:`Rule.text`), so a threshold is written once::

    PERIODIC = Claim("1b", "F(t) at h=1.56, v=0.02 is periodic in time", "periodic",
                     Rule(Q("pv", "correlation of F over consecutive wall periods") > 0.99,
                          partly=Q("pv") > 0.9))

    PERIODIC.judge(ours="…", value=pv, err=e, pv=pv)   # → the claim's row (a dict)

Conditions: comparisons of terms (``<``, ``<=``, ``>``, ``>=``, ``==``, :meth:`Term.isin`,
:meth:`Term.true`), joined with ``&`` and ``|``; :func:`every` / :func:`some` hold a
condition over a list of value sets (e.g. every h). Terms: :class:`Q` (a measured value,
named), numbers, ``+ - *``, ``abs()``, :func:`largest` (max of its finite arguments). A
comparison with a non-finite side is false (so a NaN measurement never reproduces).
"""
from __future__ import annotations

import dataclasses
import math
import operator
from typing import Callable

VERDICTS = ("reproduces", "partly", "does not")


def _num(x: float) -> str:
    """A threshold as the text shows it (the same digits the code compares with)."""
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, int):
        return str(x)
    return f"{x:g}"


def _finite(x) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


# ------------------------------------------------------------------ terms
class Term:
    """A number computed from the measured values (``env``: name → value)."""

    def value(self, env: dict):
        raise NotImplementedError

    def text(self) -> str:
        raise NotImplementedError

    def constants(self) -> list:
        """Every literal number in the term (the rule's thresholds)."""
        return []

    # arithmetic
    def __add__(self, o):
        return Op(self, term(o), "+", operator.add)

    def __radd__(self, o):
        return Op(term(o), self, "+", operator.add)

    def __sub__(self, o):
        return Op(self, term(o), "−", operator.sub)

    def __rsub__(self, o):
        return Op(term(o), self, "−", operator.sub)

    def __mul__(self, o):
        return Op(self, term(o), " ", operator.mul)

    def __rmul__(self, o):
        return Op(term(o), self, " ", operator.mul)

    def __abs__(self):
        return Abs(self)

    # comparisons → conditions
    def __lt__(self, o):
        return Compare(self, term(o), "<")

    def __le__(self, o):
        return Compare(self, term(o), "<=")

    def __gt__(self, o):
        return Compare(self, term(o), ">")

    def __ge__(self, o):
        return Compare(self, term(o), ">=")

    def eq(self, o):
        return Compare(self, term(o), "==")

    def isin(self, options):
        """The value (a label) is one of ``options``."""
        return Member(self, tuple(options))

    def true(self):
        """The value is a true flag (its name says what it means)."""
        return Flag(self)

    def finite(self):
        """The value is a finite number (it was measured)."""
        return Finite(self)

    __hash__ = object.__hash__


def term(x) -> Term:
    return x if isinstance(x, Term) else Const(x)


@dataclasses.dataclass(frozen=True, eq=False)
class Const(Term):
    number: float

    def value(self, env):
        return self.number

    def text(self):
        return _num(self.number)

    def constants(self):
        return [self.number]


@dataclasses.dataclass(frozen=True, eq=False)
class Q(Term):
    """A measured quantity: ``name`` is its key in the values passed to :meth:`Claim.judge`,
    ``label`` how the rule's text names it (defaults to the name)."""
    name: str
    label: str = ""

    def value(self, env):
        if self.name not in env:
            raise KeyError(f"claim rule needs the measured value {self.name!r}")
        return env[self.name]

    def text(self):
        return self.label or self.name


@dataclasses.dataclass(frozen=True, eq=False)
class Op(Term):
    a: Term
    b: Term
    symbol: str
    fn: Callable

    def value(self, env):
        return self.fn(self.a.value(env), self.b.value(env))

    def text(self):
        if self.symbol == " ":  # a product: 3 σ, 0.1 ⟨F⟩, 0.1 × 21
            if isinstance(self.a, Const) and isinstance(self.b, Const):
                return f"{self.a.text()} × {self.b.text()}"
            return f"{self.a.text()} {self.b.text()}"
        return f"{self.a.text()} {self.symbol} {self.b.text()}"

    def constants(self):
        return self.a.constants() + self.b.constants()


@dataclasses.dataclass(frozen=True, eq=False)
class Abs(Term):
    a: Term

    def value(self, env):
        return abs(self.a.value(env))

    def text(self):
        return f"|{self.a.text()}|"

    def constants(self):
        return self.a.constants()


@dataclasses.dataclass(frozen=True, eq=False)
class Largest(Term):
    terms: tuple

    def value(self, env):
        vals = [t.value(env) for t in self.terms]
        vals = [v for v in vals if _finite(v)]
        return max(vals) if vals else math.nan

    def text(self):
        return "max(" + ", ".join(t.text() for t in self.terms) + ")"

    def constants(self):
        return [c for t in self.terms for c in t.constants()]


def largest(*terms) -> Term:
    """max of the finite arguments (an unknown σ drops out of max(3σ, 0.1 ⟨F⟩))."""
    return Largest(tuple(term(t) for t in terms))


# ------------------------------------------------------------------ conditions
class Condition:
    def holds(self, env: dict) -> bool:
        raise NotImplementedError

    def text(self) -> str:
        raise NotImplementedError

    def constants(self) -> list:
        return []

    def __and__(self, o):
        return All((self, o))

    def __or__(self, o):
        return AnyOf((self, o))


_COMPARE = {"<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge, "==": operator.eq}
_SHOW = {"<": "<", "<=": "≤", ">": ">", ">=": "≥", "==": "="}


@dataclasses.dataclass(frozen=True, eq=False)
class Compare(Condition):
    a: Term
    b: Term
    op: str

    def holds(self, env):
        x, y = self.a.value(env), self.b.value(env)
        if not (_finite(x) and _finite(y)):
            return False
        return bool(_COMPARE[self.op](x, y))

    def text(self):
        return f"{self.a.text()} {_SHOW[self.op]} {self.b.text()}"

    def constants(self):
        return self.a.constants() + self.b.constants()


@dataclasses.dataclass(frozen=True, eq=False)
class Member(Condition):
    a: Term
    options: tuple

    def holds(self, env):
        return self.a.value(env) in self.options

    def text(self):
        # doubled braces: the rule's text is a format template over the claim's parameters
        return f"{self.a.text()} ∈ {{{{{', '.join(map(str, self.options))}}}}}"


@dataclasses.dataclass(frozen=True, eq=False)
class Flag(Condition):
    a: Term

    def holds(self, env):
        return bool(self.a.value(env))

    def text(self):
        return self.a.text()


@dataclasses.dataclass(frozen=True, eq=False)
class Finite(Condition):
    a: Term

    def holds(self, env):
        return _finite(self.a.value(env))

    def text(self):
        return f"{self.a.text()} measured"


@dataclasses.dataclass(frozen=True, eq=False)
class All(Condition):
    parts: tuple

    def holds(self, env):
        return all(p.holds(env) for p in self.parts)

    def text(self):
        return " and ".join(_paren(p, AnyOf) for p in self.parts)

    def constants(self):
        return [c for p in self.parts for c in p.constants()]

    def __and__(self, o):
        return All(self.parts + (o,))


@dataclasses.dataclass(frozen=True, eq=False)
class AnyOf(Condition):
    parts: tuple

    def holds(self, env):
        return any(p.holds(env) for p in self.parts)

    def text(self):
        return " or ".join(_paren(p, All) for p in self.parts)

    def constants(self):
        return [c for p in self.parts for c in p.constants()]

    def __or__(self, o):
        return AnyOf(self.parts + (o,))


def _paren(c, kind):
    return f"({c.text()})" if isinstance(c, kind) else c.text()


@dataclasses.dataclass(frozen=True, eq=False)
class Quantified(Condition):
    """``condition`` at every (``all``) or some (``any``) value set of the list ``over``."""
    condition: Condition
    over: str
    label: str
    quantifier: str  # "every" or "some"

    def holds(self, env):
        rows = env[self.over]
        test = all if self.quantifier == "every" else any
        return bool(len(rows)) and test(self.condition.holds({**env, **row}) for row in rows)

    def text(self):
        return f"{self.condition.text()} at {self.quantifier} {self.label}"

    def constants(self):
        return self.condition.constants()


def every(condition: Condition, over: str, label: str) -> Condition:
    """``condition`` holds for each dict of values in the list ``env[over]`` (and there is one)."""
    return Quantified(condition, over, label, "every")


def some(condition: Condition, over: str, label: str) -> Condition:
    """``condition`` holds for at least one dict of values in ``env[over]``."""
    return Quantified(condition, over, label, "some")


# ------------------------------------------------------------------ rules and claims
@dataclasses.dataclass(frozen=True, eq=False)
class Rule:
    """Verdict rule: "reproduces" when ``reproduces`` holds, else "partly" when ``partly``
    holds, else "does not". ``note`` (a format template over the claim's parameters) says how
    the quantities are measured. ``fixed`` instead gives a verdict that no measurement
    changes (a diagnostic that is not a claim of the paper), with ``note`` its description."""
    reproduces: Condition | None = None
    partly: Condition | None = None
    note: str = ""
    fixed: str | None = None

    def __post_init__(self):
        assert (self.fixed is None) != (self.reproduces is None), "a rule has conditions or a fixed verdict"
        assert self.fixed is None or self.fixed in VERDICTS

    def verdict(self, env: dict) -> str:
        if self.fixed is not None:
            return self.fixed
        if self.reproduces.holds(env):
            return "reproduces"
        if self.partly is not None and self.partly.holds(env):
            return "partly"
        return "does not"

    def text(self, params: dict | None = None) -> str:
        """The rule in words, from the conditions themselves; ``params`` fill the placeholders
        of labels and the note (e.g. ``{k0}``)."""
        if self.fixed is not None:
            s = self.note
        else:
            s = self.reproduces.text()
            if self.partly is not None:
                s += f" (partly: {_partly_text(self.reproduces, self.partly)})"
            if self.note:
                s += f"; {self.note}"
        return s.format_map(params if params is not None else {})

    def constants(self) -> list:
        out = []
        for c in (self.reproduces, self.partly):
            if c is not None:
                out += c.constants()
        return out


def _partly_text(reproduces: Condition, partly: Condition) -> str:
    """The partly condition; "> 0.9" alone when it compares the same quantity as the first."""
    if isinstance(reproduces, Compare) and isinstance(partly, Compare) and partly.a is reproduces.a:
        return f"{_SHOW[partly.op]} {partly.b.text()}"
    if isinstance(reproduces, Quantified) and isinstance(partly, Quantified) and partly.condition is reproduces.condition:
        return f"at {partly.quantifier} {partly.label}"
    return partly.text()


@dataclasses.dataclass(frozen=True, eq=False)
class Claim:
    """One claim of the paper: ``fig`` (panel), ``text`` and ``paper`` (format templates over
    the judge call's ``params``), its :class:`Rule`, and ``reasons``: per verdict other than
    "reproduces", a template (over params and values) saying why; without one the reason
    names the condition that failed."""
    key: str
    fig: str
    text: str
    paper: str
    rule: Rule
    reasons: dict = dataclasses.field(default_factory=dict)

    def judge(self, ours: str, value, err=math.nan, /, params: dict | None = None, **values) -> dict:
        """The claim's row: measured ``value`` ± ``err``, the text ``ours``, the verdict from
        ``values`` (the named quantities of the rule), the reason and the rule's text."""
        params = dict(params or {})
        verdict = self.rule.verdict(values)
        reason = ""
        if verdict != "reproduces":
            tpl = self.reasons.get(verdict)
            if callable(tpl):
                reason = tpl(values)
            elif tpl is not None:
                reason = tpl.format(**{**values, **params})
            else:
                reason = ("fails: " + self.rule.reproduces.text().format(**params)) if self.rule.reproduces else ""
        return dict(fig=self.fig.format(**params), claim=self.text.format(**params), paper=self.paper.format(**params),
                    ours=ours, value=_float(value), err=_float(err), verdict=verdict, reason=reason,
                    rule=self.rule.text(params), key=self.key)


def _float(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        return float("nan")


def registry(module_globals: dict) -> dict:
    """Every :class:`Claim` defined at module level, by key (a figure module's ``CLAIMS``)."""
    out = {}
    for v in module_globals.values():
        if isinstance(v, Claim):
            assert v.key not in out, f"two claims with key {v.key}"
            out[v.key] = v
    return out


def fmt(x, err=None, digits=3):
    """A value (± its uncertainty) as the report writes it; n/a when unknown."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    try:
        if not math.isfinite(float(x)):
            return "n/a"
    except (TypeError, ValueError):
        pass
    s = f"{x:.{digits}g}"
    if err is not None and _finite(err):
        s += f" ± {err:.2g}"
    return s


# shared rule pieces: "≈ 0" and "clearly > 0" of an intercept against a force scale
F0 = Q("F0", "F_0")
SIGMA = Q("sigma", "σ")


def zero_rule(scale_label: str = "⟨F⟩(v=0.02)", value: Q = F0) -> Condition:
    """≈ 0: |F_0| ≤ max(3σ, 0.1 × scale) (σ unknown: 0.1 × scale)."""
    return abs(value) <= largest(3 * SIGMA, 0.1 * Q("scale", scale_label))


def nonzero_rule(scale_label: str = "⟨F⟩(v=0.02)", value: Q = F0) -> Condition:
    """clearly > 0: F_0 − 3σ > 0.1 × scale (σ unknown: 0)."""
    return value - 3 * Q("sigma0", "σ") > 0.1 * Q("scale", scale_label)


def intercept_values(F0, err, scale) -> dict:
    """The values zero_rule / nonzero_rule read: F0, sigma (NaN if unknown), sigma0 (0 if unknown), |scale|."""
    e = float(err) if _finite(err) else math.nan
    return dict(F0=F0, sigma=e, sigma0=e if _finite(e) else 0.0, scale=abs(float(scale)) if _finite(scale) else scale)
