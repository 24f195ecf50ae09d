"""`stickslip calibrate`: a parallel search for the parameters that give target slip
statistics (Optuna proposals, trials as Dask tasks, a resumable study on disk).

    spec = load_spec("spec.toml")
    table = run_study(spec, "study/", workers=2)
    again = confirm_trials(spec, "study/", 3, seeds=[2, 3, 4])   # the best 3, more seeds

SPEC format, objective, resume and outputs: docs/calibration.md.
"""

from stickslip.calibrate.confirm import confirm_trials
from stickslip.calibrate.objective import D_MAX, distance, objective, run_record, statistics
from stickslip.calibrate.spec import (
    STATISTICS,
    Param,
    Spec,
    SpecError,
    Target,
    example_text,
    load_spec,
    trial_config,
)
from stickslip.calibrate.study import best_config, run_study, trials_table

__all__ = [
    "D_MAX",
    "STATISTICS",
    "Param",
    "Spec",
    "SpecError",
    "Target",
    "best_config",
    "confirm_trials",
    "distance",
    "example_text",
    "load_spec",
    "objective",
    "run_record",
    "run_study",
    "statistics",
    "trial_config",
    "trials_table",
]
