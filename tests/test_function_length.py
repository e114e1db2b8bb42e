"""No function of the package is over 120 lines, its docstring not counted (issue 19, part 8).

Long kernels are split into ``@njit(inline="always")`` helpers, which numba inlines at no call
cost; a split that measured slower is not made (see dem/bond.py's ``bond_forces``).
"""

import ast
from pathlib import Path

import bondcal

MAX_LINES = 120


def _body_lines(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    body = fn.body
    first = body[0]
    if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(first.value.value, str):
        if len(body) == 1:
            return 0
        first = body[1]
    return fn.end_lineno - first.lineno + 1


def test_no_function_is_over_120_lines():
    root = Path(bondcal.__file__).parent
    long = []
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and _body_lines(node) > MAX_LINES:
                long.append(f"{path.relative_to(root)}:{node.lineno} {node.name} ({_body_lines(node)} lines)")
    assert not long, "functions over 120 lines: " + ", ".join(long)
