"""The one reader of parameter values written as text (table cells, ``--set``): literals only.

A campaign table is a file researchers exchange, and a ``--set`` value is typed by hand; both are
data, never code. :func:`parse_literal` accepts exactly

* numbers (``0.005``, ``-3``, ``1e-4``; a leading ``+`` or ``-``), strings in quotes,
  ``True``, ``False``, ``None``;
* lists and tuples of those (nested at most :data:`MAX_DEPTH` deep);
* the named constants of :data:`NAMED_CONSTANTS` (``inf``, ``nan``: the names YADE's table
  reader takes from ``math``; the parameter table then refuses them where a finite value is
  needed);

and refuses everything else before any of it is evaluated: names, attribute access, calls,
subscripts, operators, comprehensions, lambdas, f-strings, assignment expressions, starred
items, dicts, sets, bytes and complex numbers, and values longer than :data:`MAX_LENGTH`
characters. The text is parsed (``ast.parse``) and the tree checked node by node; a value is
built from the checked tree only, so no text is ever executed. YADE's own table reader
(``readParamsFromTable``) evaluates every cell with ``eval``: the scenes and drivers pass a
table to YADE only after every cell of it has passed this reader, so YADE's ``eval`` only meets
literals, whose evaluation is the literal itself.

Pure Python, no YADE.
"""
from __future__ import annotations

import ast
import math
import re
from typing import Any, Dict

#: names a value may use, with their values (YADE's table reader takes these from ``math``)
NAMED_CONSTANTS: Dict[str, float] = {"inf": math.inf, "nan": math.nan}
#: longest value text accepted (the longest legitimate value, a list of 15 orifices, is ~150)
MAX_LENGTH = 1000
#: deepest nesting of lists / tuples accepted (a parameter is at most a list of numbers)
MAX_DEPTH = 3
_BARE_WORD = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


class LiteralError(ValueError):
    """A value is not a literal: ``reason`` says which construct was found."""

    def __init__(self, text: str, reason: str):
        self.text = text
        self.reason = reason
        super().__init__(f"value {shown(text)} is not a literal ({reason}); allowed: numbers, quoted strings, "
                         f"True, False, None, {', '.join(sorted(NAMED_CONSTANTS))}, and lists or tuples of these")


def shown(text: str, limit: int = 80) -> str:
    """``text`` quoted for a one-line message (long values cut, line breaks escaped)."""
    t = repr(text)
    return t if len(t) <= limit else t[:limit - 5] + "...'" + f" ({len(text)} characters)"


def _nesting(text: str) -> int:
    """Deepest bracket nesting of ``text`` outside quotes (checked before parsing, so a deeply
    nested value cannot exhaust the parser's recursion)."""
    depth = worst = 0
    quote = ""
    escaped = False
    for ch in text:
        if quote:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == quote:
                quote = ""
        elif ch in "'\"":
            quote = ch
        elif ch in "([{":
            depth += 1
            worst = max(worst, depth)
        elif ch in ")]}":
            depth -= 1
    return worst


_REFUSED = {
    ast.Call: "a call", ast.Attribute: "attribute access", ast.Subscript: "a subscript",
    ast.Lambda: "a lambda", ast.ListComp: "a comprehension", ast.SetComp: "a comprehension",
    ast.DictComp: "a comprehension", ast.GeneratorExp: "a generator", ast.JoinedStr: "an f-string",
    ast.NamedExpr: "an assignment expression", ast.Starred: "a starred item", ast.Dict: "a dict",
    ast.Set: "a set", ast.BinOp: "an operator", ast.BoolOp: "an operator", ast.Compare: "a comparison",
    ast.IfExp: "a conditional expression", ast.Await: "await", ast.Yield: "yield", ast.YieldFrom: "yield",
}


def _build(node: ast.AST, text: str, depth: int = 0) -> Any:
    """The value of a checked node (raises :class:`LiteralError` on anything not allowed)."""
    if isinstance(node, ast.Constant):
        v = node.value
        if isinstance(v, bool) or v is None or isinstance(v, (int, float, str)):
            return v
        raise LiteralError(text, f"a {type(v).__name__} constant")
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        inner = node.operand
        value = _build(inner, text, depth)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise LiteralError(text, "a sign before something that is not a number")
        return -value if isinstance(node.op, ast.USub) else value
    if isinstance(node, ast.Name):
        if node.id in NAMED_CONSTANTS:
            return NAMED_CONSTANTS[node.id]
        raise LiteralError(text, f"the name {node.id!r}")
    if isinstance(node, (ast.List, ast.Tuple)):
        if depth + 1 > MAX_DEPTH:
            raise LiteralError(text, f"nested deeper than {MAX_DEPTH}")
        items = [_build(e, text, depth + 1) for e in node.elts]
        return items if isinstance(node, ast.List) else tuple(items)
    for kind, what in _REFUSED.items():
        if isinstance(node, kind):
            raise LiteralError(text, what)
    raise LiteralError(text, f"a {type(node).__name__} expression")


def parse_literal(text: str, bare_words: bool = False) -> Any:
    """The value written in ``text`` if it is a literal (module docstring), else
    :class:`LiteralError`. ``bare_words``: an unquoted word of letters, digits and ``_``
    (``--set reservoir=funnel``) is that string instead of a name."""
    if not isinstance(text, str):
        raise LiteralError(repr(text), f"not text but {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise LiteralError(text, f"longer than {MAX_LENGTH} characters")
    if _nesting(text) > MAX_DEPTH:
        raise LiteralError(text, f"nested deeper than {MAX_DEPTH}")
    stripped = text.strip()
    if not stripped:
        raise LiteralError(text, "empty")
    if bare_words and _BARE_WORD.match(stripped) and stripped not in NAMED_CONSTANTS \
            and stripped not in ("True", "False", "None"):
        return stripped
    try:
        tree = ast.parse(stripped, mode="eval")
    except (SyntaxError, ValueError, MemoryError, RecursionError) as exc:
        raise LiteralError(text, f"not valid Python syntax: {type(exc).__name__}")
    return _build(tree.body, text)
