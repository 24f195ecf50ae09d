"""The DEM engine: numba kernels (contact, integrate, neighbors, packing, record, step,
space), the damping coefficients, and the System object that orchestrates them."""

import ast
import hashlib
import io
import tokenize
from functools import cache
from importlib import resources

_WITH_DOCSTRING = (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)

# Bump when a change outside the kernel modules (the orchestration in system.py, say)
# alters trajectories; tests/test_pinned.py fails on such a change until it is decided.
ENGINE_REVISION = 1
# Earlier fingerprints whose trajectories are bitwise those of this build (shown by
# tests/test_pinned.py when the fingerprint's definition changed): their runs replay.
# c0a43e67f3360f82: before step._predict lost its empty branch (the same arithmetic);
# d7dbf827951f30f0: before the pair loop ran in two passes (the same arithmetic);
# 200b8c9e2370244a: before the pair and particle passes ran in blocks (the same arithmetic);
# d36942ca3a0d8cbc: before the blocks were sized evenly for the threads (the same arithmetic);
# 148ce427e7bcd09b: while threads.py (which sizes them) counted as a kernel module;
# 11b183e3b22b13d0: before the threads ran the step loop as a team (the same arithmetic);
# 85fded43424a7482: before the team's shares and the serial passes were one loop each;
# ee4f6214cd403325: before the top wall's drag (relax_wall_speed; none: the same arithmetic);
# e11ea46930f3cd57: before packing.py imported the frame from stickslip.model (the same code)
# a772f93ecc5a8947: before the flexible top wall (top_wall; rigid: the same arithmetic)
# 5d5615144975a3f1: before check_state took the wall's top by an array max (the same)
EQUIVALENT_BUILDS = frozenset({
    "3661077ace61f8f5", "c0a43e67f3360f82", "d7dbf827951f30f0", "200b8c9e2370244a",
    "d36942ca3a0d8cbc", "148ce427e7bcd09b", "11b183e3b22b13d0", "85fded43424a7482",
    "ee4f6214cd403325", "e11ea46930f3cd57", "a772f93ecc5a8947", "5d5615144975a3f1",
})  # fmt: skip
SEMANTIC_MODULES = ("damping.py",)  # no kernel, but it sets the kernels' coefficients
SPLITTING_MODULES = ("threads.py",)  # its one kernel splits a loop's work: never a result


def semantic_sources() -> list:
    """The engine modules whose code decides a trajectory: the kernel modules
    (stickslip.kernel_cache.compiles_with_numba, the rule of the kernel cache too) but
    SPLITTING_MODULES, and SEMANTIC_MODULES, in name order. Orchestration such as
    system.py is left out."""
    from stickslip.kernel_cache import compiles_with_numba

    files = sorted(resources.files(__name__).iterdir(), key=lambda f: f.name)
    return [f for f in files if f.name.endswith(".py") and f.name != "__init__.py"
            and f.name not in SPLITTING_MODULES
            and (f.name in SEMANTIC_MODULES or compiles_with_numba(f.read_text()))]  # fmt: skip


@cache
def engine_fingerprint() -> str:
    """A hash of the engine's semantics: the kernel modules' code without comments,
    docstrings and blank lines (see code_of), and ENGINE_REVISION. Runs made by the same
    fingerprint replay bit for bit; another gives (chaotically) different trajectories."""
    digest = hashlib.sha256(f"revision {ENGINE_REVISION}".encode())
    for source in semantic_sources():
        digest.update(source.name.encode())
        digest.update(code_of(source.read_text()).encode())
    return digest.hexdigest()[:16]


def replays(built_by: str) -> bool:
    """Whether a run made by engine build `built_by` replays bit for bit with this one."""
    return built_by == engine_fingerprint() or built_by in EQUIVALENT_BUILDS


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
