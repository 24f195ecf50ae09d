"""stickslip: stick-slip in sheared 2D granular layers.

Simulate a sheared bidisperse frictional disk layer (DEM), store every contact force,
and measure what changes in the force network before a slip starts.

    import stickslip
    cfg = stickslip.load_config("demo")
    system = stickslip.System.from_config(cfg)
    run = stickslip.open_run("run.h5")
"""


def _version() -> str:
    """The installed package's version (pyproject.toml is its one source); from the
    pyproject.toml beside src/ for a source tree used without being installed."""
    from importlib import metadata

    try:
        return metadata.version("stickslip")
    except metadata.PackageNotFoundError:
        import tomllib
        from pathlib import Path

        pyproject = Path(__file__).parents[2] / "pyproject.toml"
        try:
            return tomllib.loads(pyproject.read_text())["project"]["version"]
        except (OSError, KeyError, tomllib.TOMLDecodeError):
            return "0+unknown"


__version__ = _version()

from stickslip.kernel_cache import use_keyed_cache  # noqa: E402

use_keyed_cache()  # before any kernel module is imported

from stickslip._moved import install  # noqa: E402

install()  # the import paths from before the layers still work, deprecated

from stickslip.dem.system import System  # noqa: E402
from stickslip.model.config import Config  # noqa: E402
from stickslip.model.config import load as load_config  # noqa: E402
from stickslip.store import open_run  # noqa: E402

__all__ = ["Config", "System", "load_config", "open_run", "__version__"]
