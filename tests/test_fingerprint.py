"""The engine's fingerprint (stickslip.dem.engine_fingerprint): a hash of the code that
decides a trajectory, so that a run replays only on a build that computes it the same
way. Checked on a copy of the engine's modules, edited as a developer would edit them."""

import ast
import shutil
import types
from pathlib import Path

import pytest

import stickslip.dem as dem
from stickslip.dem import code_of, engine_fingerprint

DEM = Path(dem.__file__).parent


@pytest.fixture
def engine(tmp_path, monkeypatch):
    """A copy of the engine's modules, which the fingerprint reads instead of its own."""
    folder = tmp_path / "dem"
    folder.mkdir()
    for source in DEM.glob("*.py"):
        shutil.copy(source, folder / source.name)
    monkeypatch.setattr(dem, "resources", types.SimpleNamespace(files=lambda name: folder))
    return folder


def fingerprint() -> str:
    """The fingerprint of the modules as they are now (not the cached one of the build)."""
    return engine_fingerprint.__wrapped__()


def edit(path: Path, change) -> None:
    before = path.read_text()
    after = change(before)
    assert after != before
    ast.parse(after)  # still Python
    path.write_text(after)


def flip_first_operator(source: str) -> str:
    """The source with the operator of its first +, - or * inside a function flipped
    (+ to -, - to +, * to /): one arithmetic line changed."""
    flip = {ast.Add: "-", ast.Sub: "+", ast.Mult: "/"}
    lines = source.splitlines(keepends=True)
    functions = (n for n in ast.walk(ast.parse(source)) if isinstance(n, ast.FunctionDef))
    for function in functions:
        for node in ast.walk(function):
            if (isinstance(node, ast.BinOp) and type(node.op) in flip
                    and node.left.end_lineno == node.right.lineno):  # fmt: skip
                row = lines[node.right.lineno - 1]
                lo, hi = node.left.end_col_offset, node.right.col_offset
                between = row[lo:hi]
                assert between.strip() in "+-*", between
                new = between.replace(between.strip(), flip[type(node.op)])
                lines[node.right.lineno - 1] = row[:lo] + new + row[hi:]
                return "".join(lines)
    raise AssertionError("no arithmetic in the module")


def reword_and_comment(source: str) -> str:
    """The same code with another module docstring, a comment line, a comment after the
    first def and blank lines: nothing that runs changed."""
    tree = ast.parse(source)
    lines = source.splitlines(keepends=True)
    doc = tree.body[0]
    assert isinstance(doc, ast.Expr) and isinstance(doc.value, ast.Constant)
    first = lines[doc.lineno - 1]
    lines[doc.lineno - 1] = first.replace('"""', '"""Reworded: ', 1)
    function = next(n for n in tree.body if isinstance(n, ast.FunctionDef))
    head = function.lineno - 1  # the def line
    lines[head] = lines[head].rstrip("\n") + "  # a remark\n"
    top = min([d.lineno - 1 for d in function.decorator_list] + [head])
    lines.insert(top, "# a comment before it\n\n\n")
    return "".join(lines)


def test_a_copy_of_the_engine_has_the_builds_fingerprint(engine):
    assert fingerprint() == engine_fingerprint()


def test_an_arithmetic_edit_of_a_kernel_module_changes_the_fingerprint(engine):
    kernel = engine / "contact.py"
    assert kernel.name in {f.name for f in dem.semantic_sources()}
    edit(kernel, flip_first_operator)
    assert code_of(kernel.read_text()) != code_of((DEM / "contact.py").read_text())
    assert fingerprint() != engine_fingerprint()


def test_an_edit_of_the_damping_coefficients_changes_the_fingerprint(engine):
    """damping.py holds no kernel but sets the kernels' coefficients (SEMANTIC_MODULES)."""
    edit(engine / "damping.py", flip_first_operator)
    assert fingerprint() != engine_fingerprint()


@pytest.mark.parametrize("module", ["contact.py", "step.py", "damping.py"])
def test_comments_docstrings_and_blank_lines_leave_the_fingerprint(engine, module):
    edit(engine / module, reword_and_comment)
    assert fingerprint() == engine_fingerprint()


@pytest.mark.parametrize("module", ["system.py", "threads.py"])
def test_orchestration_and_the_thread_split_are_not_in_the_fingerprint(engine, module):
    """Their edits never change a result by design (system.py's do through
    ENGINE_REVISION, bumped by hand): a run made before them still replays."""
    edit(engine / module, flip_first_operator)
    assert fingerprint() == engine_fingerprint()


def test_a_new_kernel_module_and_the_revision_change_the_fingerprint(engine, monkeypatch):
    (engine / "extra.py").write_text(
        "from numba import njit\n\n\n@njit\ndef twice(x):\n    return 2 * x\n"
    )
    with_extra = fingerprint()
    assert with_extra != engine_fingerprint()
    (engine / "extra.py").unlink()
    assert fingerprint() == engine_fingerprint()
    monkeypatch.setattr(dem, "ENGINE_REVISION", dem.ENGINE_REVISION + 1)
    assert fingerprint() != engine_fingerprint()
