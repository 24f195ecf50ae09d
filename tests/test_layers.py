"""The package's layers (docs/architecture.md): imports point downward only, the old import
paths still work (deprecated), and what was coded twice is coded once."""

import importlib
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from stickslip._moved import MOVED, PACKAGED, SPLIT

ROOT = Path(__file__).resolve().parents[1]
LINT = "from importlinter.cli import lint_imports_command; lint_imports_command()"


def lint(where: Path, env=None) -> subprocess.CompletedProcess:
    """`lint-imports` in `where` (its pyproject.toml's contracts)."""
    return subprocess.run([sys.executable, "-c", LINT], cwd=where, capture_output=True,
                          text=True, env=env)  # fmt: skip


def test_imports_point_downward_only():
    """import-linter's layers contract of pyproject.toml, run as CI runs it."""
    pytest.importorskip("importlinter")
    done = lint(ROOT)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "0 broken" in done.stdout and "KEPT" in done.stdout


def test_a_module_that_imports_upward_breaks_the_contract(tmp_path):
    """The contract can fail: a copy of the package in which the model imports the
    report is refused."""
    pytest.importorskip("importlinter")
    src = tmp_path / "src"
    shutil.copytree(ROOT / "src" / "stickslip", src / "stickslip")
    model = src / "stickslip" / "model" / "frame.py"
    model.write_text(model.read_text() + "\nfrom stickslip.present import report  # noqa\n")
    shutil.copy(ROOT / "pyproject.toml", tmp_path)
    done = lint(tmp_path, env={**os.environ, "PYTHONPATH": str(src)})
    assert done.returncode != 0
    assert "BROKEN" in done.stdout and "stickslip.model.frame -> stickslip.present.report" in (
        done.stdout)  # fmt: skip


@pytest.mark.parametrize("old", sorted(MOVED))
def test_an_old_import_path_warns_and_serves_the_new_modules_names(old):
    new = importlib.import_module(MOVED[old])
    sys.modules.pop(old, None)
    with pytest.warns(DeprecationWarning, match=f"{old} moved to {MOVED[old]}"):
        module = importlib.import_module(old)
    public = [n for n in dir(new) if not n.startswith("_")]
    assert public and all(getattr(module, n) is getattr(new, n) for n in public)
    for place in SPLIT.get(old, ()):  # a module split in several serves all their names
        split = importlib.import_module(place)
        assert all(getattr(module, n) is getattr(split, n) for n in dir(split)
                   if not n.startswith("_") and n not in public)  # fmt: skip
    with pytest.raises(AttributeError, match="has no attribute"):
        module.no_such_name  # noqa: B018


@pytest.mark.parametrize("package", sorted(PACKAGED))
def test_an_old_module_that_became_a_package_serves_its_names(package):
    new = importlib.import_module(PACKAGED[package][0])
    name = next(n for n in dir(new) if not n.startswith("_") and callable(getattr(new, n)))
    with pytest.warns(DeprecationWarning, match=f"{package}.{name} moved"):
        value = getattr(importlib.import_module(package), name)
    assert value is getattr(new, name)
    with pytest.raises(AttributeError, match="has no attribute"):
        importlib.import_module(package).no_such_name  # noqa: B018


def test_nothing_in_the_package_uses_an_old_path():
    """Importing every module of the package raises no DeprecationWarning of ours."""
    import pkgutil

    import stickslip

    code = ("import pkgutil, importlib, warnings, stickslip\n"
            "warnings.simplefilter('error', DeprecationWarning)\n"
            "for m in pkgutil.walk_packages(stickslip.__path__, 'stickslip.'):\n"
            "    importlib.import_module(m.name)\n")  # fmt: skip
    assert list(pkgutil.walk_packages(stickslip.__path__))
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]


def test_the_minimum_image_outside_the_kernels_is_the_kernels_bit_for_bit():
    from stickslip.dem.space import min_image_array
    from stickslip.model.frame import min_image_x

    lx = 35.0
    rng = np.random.default_rng(3)
    dx = np.concatenate([rng.uniform(-1.49 * lx, 1.49 * lx, 10000),
                         [0.5 * lx, -0.5 * lx, np.nextafter(0.5 * lx, lx), 0.0, -0.0]])  # fmt: skip
    d = np.column_stack([dx, rng.normal(size=dx.size)])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        folded = min_image_x(d, lx)
    np.testing.assert_array_equal(folded[:, 0], min_image_array(dx.copy(), lx))
    np.testing.assert_array_equal(folded[:, 1], d[:, 1])
    assert np.all(np.abs(folded[:, 0]) <= 0.5 * lx) and folded is not d


def test_our_engine_satisfies_the_protocol_the_run_asks():
    """Without LAMMPS too: dem.System is a RecordingEngine, and --engine stickslip is it."""
    from stickslip.dem.system import System
    from stickslip.model.config import Config
    from stickslip.model.engine import RecordingEngine
    from stickslip.simulate.run import engine_class

    cfg = Config(n_particles=60, box_width=8.0, top_wall_particles=7, threads=1)
    system = System.from_config(cfg)
    assert isinstance(system, RecordingEngine) and engine_class("stickslip") is System
    assert System.config_for(cfg) is cfg and System.can_checkpoint and System.records_in_place
