"""numba's cache directory, keyed by the kernel sources (stickslip.kernel_cache): one
directory per version of the kernels' code, so an edit compiles afresh. Checked on a copy
of the package's sources, in a cache folder of the test's own."""

import os
import shutil
import sys
import types
from pathlib import Path

import numba.core.config
import pytest

from stickslip import kernel_cache

PACKAGE = Path(kernel_cache.__file__).parent


@pytest.fixture
def package(tmp_path, monkeypatch):
    """A copy of the package's sources that kernel_cache reads as its own, a cache home
    of the test's own, no NUMBA_CACHE_DIR, and numba's configuration left as it is."""
    copy = tmp_path / "src" / "stickslip"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__", "*.nb[ic]"))
    monkeypatch.setattr(kernel_cache, "__file__", str(copy / "kernel_cache.py"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)  # restored afterwards
    reloads = []
    monkeypatch.setattr(numba.core.config, "reload_config", lambda: reloads.append(1))
    return types.SimpleNamespace(root=copy, reloads=reloads)


def keyed_directory() -> Path:
    """Where use_keyed_cache points numba."""
    kernel_cache.use_keyed_cache()
    return Path(os.environ["NUMBA_CACHE_DIR"])


def test_the_same_sources_give_the_same_directory(package, tmp_path):
    first = keyed_directory()
    assert first == tmp_path / "cache" / "stickslip" / "numba" / kernel_cache.kernels_key()
    assert first.is_dir() and len(package.reloads) == 1  # numba reads the new setting
    del os.environ["NUMBA_CACHE_DIR"]  # as in the next process
    assert keyed_directory() == first


def test_the_copy_is_keyed_as_the_package():
    """What the other tests edit is what the package's key is made of."""
    names = {p.relative_to(PACKAGE).as_posix() for p in kernel_cache.kernel_sources()}
    assert {"dem/contact.py", "dem/step.py", "measures/_kernels.py"} <= names
    assert "kernel_cache.py" not in names


def test_an_edited_kernel_module_gets_a_directory_of_its_own(package):
    before = keyed_directory()
    kernel = package.root / "measures" / "_kernels.py"
    assert kernel in kernel_cache.kernel_sources()
    kernel.write_text(kernel.read_text() + "\n# any edit, a comment too, compiles afresh\n")
    del os.environ["NUMBA_CACHE_DIR"]
    after = keyed_directory()
    assert after != before and after.parent == before.parent
    assert before.is_dir()  # kept: the previous build may be run again


def test_an_edit_outside_the_kernels_keeps_the_directory(package):
    before = keyed_directory()
    other = package.root / "model" / "frame.py"
    assert other not in kernel_cache.kernel_sources()
    other.write_text(other.read_text() + "\n# no kernel here\n")
    del os.environ["NUMBA_CACHE_DIR"]
    assert keyed_directory() == before


def test_another_python_gets_another_directory(package, monkeypatch):
    before = keyed_directory()
    monkeypatch.setattr(sys, "version", sys.version + " (another build)")
    del os.environ["NUMBA_CACHE_DIR"]
    assert keyed_directory() != before


def test_a_numba_cache_dir_set_by_the_user_is_left_alone(package, tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    kernel_cache.use_keyed_cache()
    assert os.environ["NUMBA_CACHE_DIR"] == str(tmp_path / "mine")
    assert not (tmp_path / "cache").exists() and package.reloads == []


def test_only_the_newest_directories_are_kept(package, tmp_path):
    root = tmp_path / "cache" / "stickslip" / "numba"
    old = [root / f"old{k}" for k in range(kernel_cache.KEEP + 3)]
    for age, folder in enumerate(old, start=1):  # old0 is the newest
        folder.mkdir(parents=True)
        os.utime(folder, (1e9 - age, 1e9 - age))
    current = keyed_directory()
    kept = {p.name for p in root.iterdir()}
    assert kept == {current.name} | {f"old{k}" for k in range(kernel_cache.KEEP)}


@pytest.mark.parametrize(("source", "compiles"), [
    ("from numba import njit\n\n@njit(cache=True)\ndef f(x):\n    return x\n", True),
    ("import numba\n\n@numba.njit\ndef f(x):\n    return x\n", True),
    ("from numba.extending import intrinsic\n\n@intrinsic\ndef f(t, x):\n    pass\n", True),
    ("from numba import njit  # imported, nothing compiled\n\ndef f(x):\n    return x\n", False),
    ('"""A docstring that says njit."""\n\ndef njit_like(x):\n    return x\n', False),
])  # fmt: skip
def test_a_kernel_module_is_one_that_defines_a_compiled_function(source, compiles):
    """One rule for the kernel cache's key and the engine's fingerprint."""
    assert kernel_cache.compiles_with_numba(source) is compiles


def test_the_cache_key_and_the_fingerprint_see_the_same_engine_kernels():
    from stickslip.dem import SPLITTING_MODULES, semantic_sources

    engine = {p.name for p in kernel_cache.kernel_sources() if p.parent.name == "dem"}
    semantic = {f.name for f in semantic_sources()} - {"damping.py"}
    assert engine - set(SPLITTING_MODULES) == semantic and "step.py" in semantic
