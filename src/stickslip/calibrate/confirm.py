"""Re-running a study's best trials with more seeds: is their objective the noise of one
seed, or the cell's? (`stickslip calibrate SPEC -o DIR --confirm K --seeds 2 3 4`)

Each of the K best complete trials runs again with every seed of the study's spec and
every confirming seed, as Dask tasks through the same task as the study's runs
(`stickslip.calibrate.trial.run_trial_seed`, into ``DIR/trials/``): a run that exists is
read, not repeated, and a killed confirmation resumes its runs from their checkpoints.
Every slip of every seed is pooled into the trial's statistics (`objective.statistics`);
the spread of the per-seed statistics gives their standard errors (of the per-seed
values, each seed weighted alike, while the pooled medians and means weight seeds by
their slips). Writes ``DIR/confirm.csv`` (a row per trial) and ``DIR/confirm-runs.csv``
(a row per run); the study itself (its journal and spec.json) is only read.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np
import pandas as pd

from stickslip.analysis.epochs import nan_mean_sem
from stickslip.calibrate.objective import objective, statistics
from stickslip.calibrate.spec import STATISTICS, Spec, SpecError, detection_for, trial_config
from stickslip.calibrate.study import JOURNAL, open_study, run_path, run_row, study_lock
from stickslip.calibrate.trial import run_trial_seed
from stickslip.orchestrate.dask import dask_client


def best_trials(study, count: int) -> list:
    """The `count` complete trials of lowest objective, best first (ties by number)."""
    import optuna

    done = [t for t in study.get_trials(deepcopy=False)
            if t.state == optuna.trial.TrialState.COMPLETE]  # fmt: skip
    return sorted(done, key=lambda t: (t.value, t.number))[:count]


def _seeds(spec: Spec, extra) -> list[int]:
    """The spec's seeds, then those of `extra` it has not run."""
    seeds = list(dict.fromkeys([*spec.seeds, *extra]))
    if len(seeds) == len(spec.seeds):
        ran = " ".join(map(str, spec.seeds))
        raise SpecError(f"--seeds {' '.join(map(str, extra))}: the study ran these already "
                        f"(its seeds: {ran}); give others")  # fmt: skip
    return seeds


def confirm_trials(spec: Spec, out_dir, count: int, seeds, *, workers: int = 2,
                   scheduler: str | None = None, progress: bool = False,
                   client=None) -> pd.DataFrame:  # fmt: skip
    """Run the `count` best trials of the study in ``out_dir`` with the spec's seeds and
    `seeds`; write confirm.csv and confirm-runs.csv; return the per-trial table."""
    from tqdm import tqdm

    from distributed import as_completed

    out = Path(out_dir).resolve()
    if count < 1:
        raise SpecError(f"--confirm must be >= 1, got {count}")
    all_seeds = _seeds(spec, seeds)
    if not (out / JOURNAL).exists():  # before study_lock, which would make the folder
        raise SpecError(f"{out}: holds no study (no {JOURNAL}); run the study there first")
    with study_lock(out):
        study = open_study(spec, out, create=False)
        trials = best_trials(study, count)
        if not trials:
            raise SpecError(f"{out}: the study has no complete trial to confirm")
        cluster = contextlib.nullcontext(client) if client else dask_client(workers, scheduler)
        with cluster as dask:
            configs = {(t.number, seed): trial_config(spec, t.params, seed)
                       for t in trials for seed in all_seeds}  # fmt: skip
            futures = {key: dask.submit(run_trial_seed, cfg, str(run_path(out, *key)),
                                        detection_for(spec, cfg), pure=False)
                       for key, cfg in configs.items()}  # fmt: skip
            with tqdm(total=len(futures), desc="confirm", unit="run", disable=not progress) as bar:
                for _ in as_completed(list(futures.values())):
                    bar.update(1)
            records = {key: f.result() for key, f in futures.items()}
    table = confirmation_table(spec, trials, all_seeds, records)
    table.to_csv(out / "confirm.csv", index=False)
    runs = [{"number": n} | run_row(r) for (n, _), r in records.items()]
    pd.DataFrame(runs).to_csv(out / "confirm-runs.csv", index=False)
    return table


def confirmation_table(spec: Spec, trials, seeds, records: dict) -> pd.DataFrame:
    """A row per trial: its proposal, the study's objective (seeds of the spec), and over
    all `seeds` pooled: every statistic, its standard error across seeds (<stat>_se: of
    the per-seed values, events.nan_mean_sem; NaN with fewer than two finite), the slips,
    the objective; errors of failed runs (such a trial has no pooled values)."""
    rows = []
    for t in trials:
        runs = [records[(t.number, seed)] for seed in seeds]
        row = {"number": t.number} | dict(t.params)
        row |= {"study_objective": t.value, "seeds": " ".join(map(str, seeds))}
        errors = [f"seed {r['seed']}: {r['error']}" for r in runs if r.get("error")]
        if errors:
            rows.append(row | {"error": "; ".join(errors)})
            continue
        pooled = statistics(runs)
        per_seed = [statistics([r]) for r in runs]
        for name in STATISTICS:
            row[name] = pooled[name]
            row[f"{name}_se"] = float(nan_mean_sem(np.array([s[name] for s in per_seed]))[1])
        row["slips"] = sum(r["slips"] for r in runs)
        row["objective"] = objective(spec.targets, pooled)[0]
        rows.append(row | {"error": ""})
    return pd.DataFrame(rows)

