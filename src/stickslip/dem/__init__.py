"""The DEM engine: numba kernels (contact, integrate, neighbors, record, step, space) and
the System object that orchestrates them."""

import ast
import hashlib
import io
import tokenize
from functools import cache
from importlib import resources

_WITH_DOCSTRING = (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)


@cache
def engine_fingerprint() -> str:
    """A hash of the engine's code: runs made by the same code replay bit for bit, a
    different code gives (chaotically) different trajectories. Comments, docstrings and
    blank lines do not count (see code_of)."""
    digest = hashlib.sha256()
    for name in sorted(resources.files(__name__).iterdir(), key=lambda f: f.name):
        if name.name.endswith(".py"):
            digest.update(name.name.encode())
            digest.update(code_of(name.read_text()).encode())
    return digest.hexdigest()[:16]


def code_of(source: str) -> str:
    """Python source without its comments, docstrings, trailing spaces and blank lines
    (the text itself, so the result does not depend on the Python version)."""
    lines = source.splitlines()
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type == tokenize.COMMENT:
            row, col = token.start
            lines[row - 1] = lines[row - 1][:col]
    for node in ast.walk(ast.parse(source)):
        doc = node.body[0] if isinstance(node, _WITH_DOCSTRING) and node.body else None
        if isinstance(doc, ast.Expr) and isinstance(doc.value, ast.Constant):
            if isinstance(doc.value.value, str) and _whole_lines(lines, doc):
                lines[doc.lineno - 1 : doc.end_lineno] = [""] * (doc.end_lineno - doc.lineno + 1)
    return "\n".join(line.rstrip() for line in lines if line.strip())


def _whole_lines(lines: list[str], node: ast.AST) -> bool:
    """True if nothing but the node stands on its lines."""
    before = lines[node.lineno - 1][: node.col_offset]
    after = lines[node.end_lineno - 1][node.end_col_offset :]
    return not before.strip() and not after.strip()
