"""Vehicle connection strings: templates such as ``udpin:0.0.0.0:{14550+10*i}`` and their checks."""

from __future__ import annotations

import ast
import re

_BRACES = re.compile(r"\{([^{}]*)\}")
_OPERATORS = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.FloorDiv: lambda a, b: a // b,
    ast.Mod: lambda a, b: a % b,
}


def _evaluate(node: ast.AST, i: int) -> int:
    """Integer arithmetic over ``i`` and integer literals; nothing else is ever evaluated."""
    if isinstance(node, ast.Expression):
        return _evaluate(node.body, i)
    if isinstance(node, ast.Constant) and type(node.value) is int:
        return node.value
    if isinstance(node, ast.Name) and node.id == "i":
        return i
    if isinstance(node, ast.BinOp) and type(node.op) in _OPERATORS:
        return _OPERATORS[type(node.op)](_evaluate(node.left, i), _evaluate(node.right, i))
    raise ValueError("only integers, i, and + - * // % are allowed inside {}")


def expand_template(template: str, i: int) -> str:
    """``udpin:0.0.0.0:{14550+10*i}`` with i = 2 -> ``udpin:0.0.0.0:14570``."""

    def one(match: re.Match[str]) -> str:
        try:
            return str(_evaluate(ast.parse(match.group(1).strip(), mode="eval"), i))
        except SyntaxError:
            raise ValueError(f"cannot read {{{match.group(1)}}} in {template!r}") from None

    return _BRACES.sub(one, template)


def endpoint_key(connection: str) -> str | None:
    """What two links may not share: the local port of a listening link (``udpin``/``tcpin``),
    the remote address of an outgoing one; None for other kinds (serial devices are their path)."""
    kind, _, rest = connection.partition(":")
    host, _, port = rest.rpartition(":")
    if kind in ("udpin", "udp", "tcpin"):
        return f"listen:{port}"
    if kind in ("udpout", "tcp"):
        return f"to:{host}:{port}"
    return connection
