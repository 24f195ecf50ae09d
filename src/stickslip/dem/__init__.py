"""The DEM engine: numba kernels (contact, integrate, neighbors, record, step, space) and
the System object that orchestrates them."""

import ast
import hashlib
from functools import cache
from importlib import resources


@cache
def engine_fingerprint() -> str:
    """A hash of the engine's code: runs made by the same code replay bit for bit, a
    different code gives (chaotically) different trajectories. Comments, docstrings and
    layout do not count (see code_of)."""
    digest = hashlib.sha256()
    for name in sorted(resources.files(__name__).iterdir(), key=lambda f: f.name):
        if name.name.endswith(".py"):
            digest.update(name.name.encode())
            digest.update(code_of(name.read_text()).encode())
    return digest.hexdigest()[:16]


def code_of(source: str) -> str:
    """The syntax tree of Python source without its docstrings, as text."""
    tree = ast.parse(source)
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if (
            isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef)
            and body
            and isinstance(body[0], ast.Expr)
            and isinstance(body[0].value, ast.Constant)
            and isinstance(body[0].value.value, str)
        ):
            node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree)
