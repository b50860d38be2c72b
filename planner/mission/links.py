"""Vehicle connection strings: templates such as ``udpin:0.0.0.0:{14550+10*i}`` and their checks."""

from __future__ import annotations

import ast
import re

_BRACES = re.compile(r"\{([^{}]*)\}")
_ALLOWED_OPS = (ast.Add, ast.Sub, ast.Mult, ast.FloorDiv, ast.Mod)


def _arith(node: ast.AST, i: int) -> int:
    """Integer arithmetic over ``i`` and literals only: nothing else in a template is evaluated."""
    if isinstance(node, ast.Expression):
        return _arith(node.body, i)
    if isinstance(node, ast.Constant) and type(node.value) is int:
        return node.value
    if isinstance(node, ast.Name) and node.id == "i":
        return i
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
        value = _arith(node.operand, i)
        return -value if isinstance(node.op, ast.USub) else value
    if isinstance(node, ast.BinOp) and isinstance(node.op, _ALLOWED_OPS):
        left, right = _arith(node.left, i), _arith(node.right, i)
        if isinstance(node.op, ast.Add):
            return left + right
        if isinstance(node.op, ast.Sub):
            return left - right
        if isinstance(node.op, ast.Mult):
            return left * right
        if right == 0:
            raise ValueError("division by zero")
        return left // right if isinstance(node.op, ast.FloorDiv) else left % right
    raise ValueError("only integers, i, + - * // % and parentheses are allowed")


def expand_template(template: str, i: int) -> str:
    """``udpout:127.0.0.1:{14550+10*i}`` for vehicle ``i`` (0-based) -> ``udpout:127.0.0.1:14560``."""

    def one(match: re.Match[str]) -> str:
        expr = match.group(1)
        try:
            return str(_arith(ast.parse(expr, mode="eval"), i))
        except (SyntaxError, ValueError) as exc:
            raise ValueError(f"link template {template!r}: cannot evaluate {{{expr}}}: {exc}") from None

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
