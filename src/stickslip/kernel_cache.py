"""Where numba keeps the compiled kernels: one cache directory per version of their code.

numba's own cache (next to each source) is keyed by the source file alone, so a cached
kernel is reused although a kernel it inlines from another module changed. Here every
build of the kernel sources (the modules of the package that compile with numba) gets
its own directory, $XDG_CACHE_HOME/stickslip/numba/<hash of those sources>, so an edit
anywhere in them compiles afresh; the few newest directories are kept. A NUMBA_CACHE_DIR
set by the user is left as it is.
"""

from __future__ import annotations

import ast
import hashlib
import os
import re
import shutil
import sys
from pathlib import Path

KEEP = 4  # cache directories kept besides the current one


NUMBA_DECORATORS = frozenset({"njit", "jit", "intrinsic", "vectorize", "guvectorize"})


def compiles_with_numba(source: str) -> bool:
    """Whether a module's source defines a function numba compiles (one decorated with
    njit, jit, intrinsic, vectorize or guvectorize, called or not): the one rule for a
    kernel module, here and in the engine's fingerprint (stickslip.dem). Parsed only
    where the text holds such a decorator: this runs on every module at every import."""
    if not re.search(r"@\s*(?:\w+\.)*(?:" + "|".join(NUMBA_DECORATORS) + r")\b", source):
        return False
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.FunctionDef):
            for decorator in node.decorator_list:
                target = decorator.func if isinstance(decorator, ast.Call) else decorator
                name = target.attr if isinstance(target, ast.Attribute) else getattr(
                    target, "id", "")  # fmt: skip
                if name in NUMBA_DECORATORS:
                    return True
    return False


def kernel_sources() -> list[Path]:
    """The package's kernel modules (compiles_with_numba), in a fixed order."""
    here = Path(__file__)
    modules = (p for p in here.parent.rglob("*.py") if p != here)
    return sorted(p for p in modules if compiles_with_numba(p.read_text(encoding="utf-8")))


def kernels_key() -> str:
    """Hash of the kernel sources and of the Python version (numba itself drops a cache
    index made by another numba version, so its version need not be in the key)."""
    digest = hashlib.sha256(sys.version.encode())
    for path in kernel_sources():
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def cache_root() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "stickslip" / "numba"


def use_keyed_cache() -> None:
    """Point numba's cache at this build's directory (before any kernel is compiled)."""
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    here = cache_root() / kernels_key()
    try:
        here.mkdir(parents=True, exist_ok=True)
        os.utime(here)
        _prune(here.parent, KEEP)
    except OSError:
        return  # an unwritable home: numba's default cache next to the sources
    os.environ["NUMBA_CACHE_DIR"] = str(here)
    if "numba" in sys.modules:
        from numba.core import config

        config.reload_config()


def _prune(root: Path, keep: int) -> None:
    """Delete all but the `keep` + 1 most recently used cache directories."""
    dirs = sorted((p for p in root.iterdir() if p.is_dir()), key=lambda p: p.stat().st_mtime)
    for old in dirs[: -(keep + 1)]:
        shutil.rmtree(old, ignore_errors=True)
