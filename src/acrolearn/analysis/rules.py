"""The claims file: its schema, the safe expression language, and each check's region R.

``claims.toml`` lists claims; a claim has an id, a section, the paper's statement, a study
and checks.  A check is ONE comparison of the expression language below, the sentence of
the paper it tests (``sentence``), its smallest meaningful difference ``delta`` (reward units,
episodes, ...) and the reason for its threshold (``reason``).  From the comparison the check
derives the quantity Q whose interval is computed and the claimed region R:

- ``A < B`` (or ``<=``, ``>``, ``>=``) with metrics on both sides: Q = A - B, R = Q < 0 (...).
  When A - B holds no constant term the check is an ORDERING of configurations, and the
  verdict "within the noise" applies to it (see :mod:`acrolearn.analysis.claims`).
- ``A >= c`` (or another inequality with a constant side): Q = A, R = [c, inf) (...).
- ``c1 <= A <= c2``: Q = A, R = [c1, c2].
- ``abs(A) <= c``: Q = A, R = [-c, c] ("about the same").

Expressions are parsed with :mod:`ast` and checked against a whitelist: numeric and string
constants, unary and binary ``+ - * /``, ``abs``, ``min``, ``max`` and the metric functions
(:data:`METRICS`, defined in :mod:`acrolearn.analysis.metrics`) with positional arguments whose
first is a configuration label.  Anything else raises :class:`ValueError` naming the claim.
"""

from __future__ import annotations

import ast
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from acrolearn.analysis.metrics import METRICS

__all__ = ["BUILTINS", "EXPERIMENT_FIELDS", "Check", "Claim", "claims_digest", "experiment_labels", "load_claims",
           "parse_check", "shipped_claims_text"]

BUILTINS = {"abs": (1, 1), "min": (1, 64), "max": (1, 64)}
_BIN = (ast.Add, ast.Sub, ast.Mult, ast.Div)
_INEQ = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">="}


@dataclass(frozen=True)
class Check:
    """One comparison of a claim: the quantity Q (an expression), its region R = [low, high], delta."""

    expr: str
    sentence: str
    delta: float
    reason: str = ""
    quantity: Any = None  # ast expression of Q
    low: float = -math.inf
    high: float = math.inf
    ordering: bool = False
    open_low: bool = False  # R excludes its low end (from a strict '>')
    open_high: bool = False  # R excludes its high end (from a strict '<')

    @property
    def labels(self) -> set[str]:
        """Configuration labels the check uses."""
        return {n.args[0].value for n in ast.walk(self.quantity)
                if isinstance(n, ast.Call) and n.func.id in METRICS and n.func.id != "cmp"}

    @property
    def region(self) -> str:
        """R in words, e.g. 'Q < 0' or '-2 <= Q <= -1'."""
        lo, hi = ("<" if self.open_low else "<="), ("<" if self.open_high else "<=")
        if math.isinf(self.low):
            return f"Q {hi} {self.high:g}"
        if math.isinf(self.high):
            return f"Q {'>' if self.open_low else '>='} {self.low:g}"
        return f"{self.low:g} {lo} Q {hi} {self.high:g}"

    def reversed(self) -> Check:
        """The same check with its inequality reversed (R replaced by its complement; a one-sided R only)."""
        if not (math.isinf(self.low) or math.isinf(self.high)):
            raise ValueError(f"check {self.expr!r}: only a one-sided region can be reversed")
        if math.isinf(self.low):
            return Check(f"not ({self.expr})", self.sentence, self.delta, self.reason, self.quantity, self.high,
                         math.inf, self.ordering, open_low=not self.open_high)
        return Check(f"not ({self.expr})", self.sentence, self.delta, self.reason, self.quantity, -math.inf,
                     self.low, self.ordering, open_high=not self.open_low)


@dataclass(frozen=True)
class Claim:
    id: str
    section: str
    statement: str
    study: str
    checks: tuple[Check, ...]


def _validate(node: ast.AST, bad) -> None:
    if isinstance(node, ast.Constant):
        if isinstance(node.value, bool) or not isinstance(node.value, (int, float, str)):
            bad(f"constant {node.value!r}")
        return
    if isinstance(node, ast.UnaryOp):
        if not isinstance(node.op, (ast.USub, ast.UAdd)):
            bad(f"operator {type(node.op).__name__}")
        return _validate(node.operand, bad)
    if isinstance(node, ast.BinOp):
        if not isinstance(node.op, _BIN):
            bad(f"operator {type(node.op).__name__}")
        _validate(node.left, bad)
        return _validate(node.right, bad)
    if isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name):
            bad("calling anything but a metric, abs, min or max")
        name = node.func.id
        if name not in METRICS and name not in BUILTINS:
            bad(f"function {name!r}")
        if node.keywords or any(isinstance(a, ast.Starred) for a in node.args):
            bad(f"keyword or starred arguments to {name}()")
        lo, hi = METRICS.get(name) or BUILTINS[name]
        if not lo <= len(node.args) <= hi:
            bad(f"{name}() with {len(node.args)} arguments (takes {lo}..{hi})")
        if name in METRICS:
            a0 = node.args[0]
            if not (isinstance(a0, ast.Constant) and isinstance(a0.value, str)):
                bad(f"{name}() whose first argument is not a string constant")
            for a in node.args[1:]:
                if not _constant(a):
                    bad(f"{name}() with an argument that is not a number")
            return
        for a in node.args:
            _validate(a, bad)
        return
    bad(type(node).__name__)


def _constant(node) -> bool:
    """True when ``node`` holds no metric call (a number)."""
    return not any(isinstance(n, ast.Call) and n.func.id in METRICS for n in ast.walk(node))


def _number(node, bad) -> float:
    if not _constant(node):
        bad("a bound that is not a number")
    try:
        return float(eval(compile(ast.Expression(node), "<check>", "eval"), {"__builtins__": {}},
                          {"abs": abs, "min": min, "max": max}))
    except (TypeError, ZeroDivisionError, ValueError) as e:
        bad(f"the bound ({e})")


def _shift(node) -> float:
    """Q with every metric call set to 0: the constant term of a linear quantity."""
    class Zero(ast.NodeTransformer):
        def visit_Call(self, n):
            if n.func.id in METRICS:
                return ast.copy_location(ast.Constant(0.0), n)
            return self.generic_visit(n)
    z = ast.fix_missing_locations(Zero().visit(ast.parse(ast.unparse(node), mode="eval")))
    return float(eval(compile(z, "<check>", "eval"), {"__builtins__": {}}, {"abs": abs, "min": min, "max": max}))


def parse_check(expr: str, claim_id: str = "?") -> tuple[Any, float, float, bool, bool, bool]:
    """(quantity, low, high, ordering, open_low, open_high) of one check; ValueError naming the claim if not allowed."""
    def bad(what: str):
        raise ValueError(f"claim {claim_id}: {what} is not allowed in check {expr!r}")

    if not isinstance(expr, str) or not expr.strip():
        raise ValueError(f"claim {claim_id}: a check's expr must be a non-empty string")
    try:
        top = ast.parse(expr.strip(), mode="eval").body
    except SyntaxError as e:
        raise ValueError(f"claim {claim_id}: check {expr!r} is not an expression: {e.msg}") from None
    if not isinstance(top, ast.Compare) or any(type(op) not in _INEQ for op in top.ops):
        bad("anything but one comparison with <, <=, > or >= (one check per comparison)")
    sides = [top.left, *top.comparators]
    for s in sides:
        _validate(s, bad)
    if len(sides) == 3:
        if not (_constant(sides[0]) and _constant(sides[2]) and not _constant(sides[1])):
            bad("a chained comparison whose ends are not numbers")
        if not all(isinstance(op, (ast.Lt, ast.LtE)) for op in top.ops):
            bad("a chained comparison other than c1 <= Q <= c2")
        lo, hi = _number(sides[0], bad), _number(sides[2], bad)
        if lo > hi:
            bad(f"an empty region [{lo:g}, {hi:g}]")
        return sides[1], lo, hi, False, isinstance(top.ops[0], ast.Lt), isinstance(top.ops[1], ast.Lt)
    if len(sides) != 2:
        bad("a comparison chain of more than three terms")
    left, right = sides
    less = isinstance(top.ops[0], (ast.Lt, ast.LtE))
    strict = isinstance(top.ops[0], (ast.Lt, ast.Gt))
    if _constant(left) and _constant(right):
        bad("a comparison of two numbers")
    if _constant(left):  # c op Q: mirror
        left, right, less = right, left, not less
    if _constant(right):
        c = _number(right, bad)
        if isinstance(left, ast.Call) and left.func.id == "abs" and less:
            if c < 0:
                bad(f"abs(...) below a negative bound {c:g}")
            return left.args[0], -c, c, False, strict, strict
        return (left, -math.inf, c, False, False, strict) if less else (left, c, math.inf, False, strict, False)
    q = ast.BinOp(left=left, op=ast.Sub(), right=right)
    ordering = _shift(q) == 0.0
    if less:
        return q, -math.inf, 0.0, ordering, False, strict
    return q, 0.0, math.inf, ordering, strict, False


_CLAIM_FIELDS = ("id", "section", "statement", "study", "checks")
_CHECK_FIELDS = ("expr", "sentence", "delta", "reason")


def _check_from(ch, cid: str, where: str, known_labels) -> Check:
    if not isinstance(ch, dict) or "expr" not in ch:
        raise ValueError(f"{where}: claim {cid}: each check is a table with 'expr'")
    extra = set(ch) - set(_CHECK_FIELDS)
    if extra:
        raise ValueError(f"{where}: claim {cid}: unknown check field(s) {', '.join(sorted(extra))}; "
                         f"allowed: {', '.join(_CHECK_FIELDS)}")
    for f in ("sentence", "delta"):
        if f not in ch:
            raise ValueError(f"{where}: claim {cid}: check {ch['expr']!r}: missing field {f!r}")
    if not isinstance(ch["sentence"], str) or not ch["sentence"].strip():
        raise ValueError(f"{where}: claim {cid}: field 'sentence' must be the paper's sentence (a non-empty string)")
    d = ch["delta"]
    if isinstance(d, bool) or not isinstance(d, (int, float)) or not d > 0 or not math.isfinite(d):
        raise ValueError(f"{where}: claim {cid}: field 'delta' must be a number > 0, got {d!r}")
    if not isinstance(ch.get("reason", ""), str):
        raise ValueError(f"{where}: claim {cid}: field 'reason' must be a string")
    try:
        q, lo, hi, ordering, open_lo, open_hi = parse_check(ch["expr"], cid)
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None
    chk = Check(ch["expr"].strip(), " ".join(ch["sentence"].split()), float(d), ch.get("reason", ""),
                q, lo, hi, ordering, open_lo, open_hi)
    if known_labels is not None:
        for lab in sorted(chk.labels - known_labels):
            raise ValueError(f"{where}: claim {cid}: unknown configuration {lab!r} in {chk.expr!r}")
    return chk


def claims_from_dict(doc: dict, where: str, known_labels: set[str] | None) -> list[Claim]:
    items = doc.get("claims")
    if not isinstance(items, list) or not items:
        raise ValueError(f"{where}: needs a non-empty [[claims]] array")
    out, seen = [], set()
    for i, c in enumerate(items):
        cid = c.get("id", f"#{i + 1}") if isinstance(c, dict) else f"#{i + 1}"
        if not isinstance(c, dict):
            raise ValueError(f"{where}: claim {cid}: must be a table")
        for f in _CLAIM_FIELDS:
            if f not in c:
                raise ValueError(f"{where}: claim {cid}: missing field {f!r}")
        unknown = set(c) - set(_CLAIM_FIELDS)
        if unknown:
            raise ValueError(f"{where}: claim {cid}: unknown field(s) {', '.join(sorted(unknown))}")
        for f in ("id", "section", "statement", "study"):
            if not isinstance(c[f], str) or not c[f].strip():
                raise ValueError(f"{where}: claim {cid}: field {f!r} must be a non-empty string")
        if cid in seen:
            raise ValueError(f"{where}: claim {cid}: duplicate id")
        seen.add(cid)
        if not isinstance(c["checks"], list) or not c["checks"]:
            raise ValueError(f"{where}: claim {cid}: field 'checks' must be a non-empty list")
        checks = tuple(_check_from(ch, cid, where, known_labels) for ch in c["checks"])
        out.append(Claim(c["id"], c["section"], " ".join(c["statement"].split()), c["study"], checks))
    return out


#: the per-episode curves of the experimental study that its claims use, "EXPERIMENT.FIELD"
EXPERIMENT_FIELDS = ("swingup_reward", "hold_reward", "mean_energy", "hold_energy")


def experiment_labels() -> list[str]:
    """Labels of the experimental study's curves (``ICO_exp.hold_reward``, ...): its experiments
    (``acrolearn/rig/experiments.toml``, read as package data) times :data:`EXPERIMENT_FIELDS`."""
    doc = tomllib.loads((resources.files("acrolearn") / "rig" / "experiments.toml").read_text())
    return [f"{e}.{f}" for e in doc.get("experiment", {}) for f in EXPERIMENT_FIELDS]


def shipped_claims_text() -> str:
    """The text of the shipped ``claims.toml``."""
    return (resources.files("acrolearn.analysis") / "claims.toml").read_text()


def claims_digest(text: str | None = None) -> str:
    """SHA-256 of a claims file's text (default: the shipped one): which rules judged a result."""
    import hashlib

    return hashlib.sha256((shipped_claims_text() if text is None else text).encode()).hexdigest()


def load_claims(path: str | Path | None = None, known_labels: Sequence[str] | None = None) -> list[Claim]:
    """Load and validate a claims file (default: the shipped ``claims.toml``).

    known_labels: configuration labels allowed as metric arguments; default, for the
    shipped file, the preset names.  Errors are one line naming the claim and field.
    """
    if path is None:
        text, where = shipped_claims_text(), "claims.toml"
        if known_labels is None:
            from acrolearn.config.presets import list_presets

            known_labels = [*list_presets(), *experiment_labels()]
    else:
        where = str(path)
        text = Path(path).read_text()
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{where}: not valid TOML: {e}") from None
    return claims_from_dict(doc, where, set(known_labels) if known_labels is not None else None)
