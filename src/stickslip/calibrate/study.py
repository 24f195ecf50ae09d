"""The calibration study: Optuna proposals (ask and tell), trials as Dask tasks, outputs.

A trial is one run per seed of `trial_config(spec, proposal, seed)`, each a Dask task
(`stickslip.calibrate.trial.run_trial_seed`) that goes through `simulate_point` (the sweep's
task: it resumes a run from its checkpoint and skips a finished one) into
``DIR/trials/``. The study is an Optuna JournalStorage in ``DIR/journal.log``: finished
trials are never run again, and trials that were RUNNING when a study was killed are
submitted again with their parameters (their runs resume from their own checkpoints).
Details: docs/calibration.md.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import json
import math
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd

from stickslip.calibrate.objective import objective, statistics
from stickslip.calibrate.spec import (
    STATISTICS,
    Spec,
    SpecError,
    detection_for,
    loading_time,
    trial_config,
    unloaded,
)
from stickslip.calibrate.trial import run_trial_seed
from stickslip.model.config import ADDED_KEYS, RUN_OPTIONS, Config, from_dict
from stickslip.model.errors import ConfigError, StickslipError
from stickslip.orchestrate.dask import dask_client

STUDY_NAME = "calibrate"
JOURNAL = "journal.log"
FINGERPRINT = "spec.json"
STATUS = {"COMPLETE": "complete", "FAIL": "failed", "RUNNING": "running"}


# ----------------------------------------------------------------------------- the task


def run_path(out: Path, number: int, seed: int) -> Path:
    return out / "trials" / f"trial-{number:05d}-seed-{seed}.h5"


# ----------------------------------------------------------------------------- proposals


def trial_seed(seed: int, number: int, name: str = "") -> int:
    """The sampler seed of trial ``number`` of a study seeded ``seed`` (and of its
    parameter ``name`` when drawn independently)."""
    entropy = [seed, number] + ([zlib.crc32(name.encode())] if name else [])
    return int(np.random.SeedSequence(entropy).generate_state(1)[0])


def _sampler_factory(spec: Spec) -> Callable:
    import optuna

    if spec.sampler == "cmaes":
        return lambda s: optuna.samplers.CmaEsSampler(
            seed=s, n_startup_trials=spec.startup, warn_independent_sampling=False,
            independent_sampler=optuna.samplers.RandomSampler(seed=s))  # fmt: skip
    return lambda s: optuna.samplers.TPESampler(seed=s, n_startup_trials=spec.startup)


def trial_seeded_sampler(spec: Spec):
    """An Optuna sampler that hands trial k to a fresh sampler seeded trial_seed(seed, k)
    (and each parameter it draws independently to one seeded by its name too): a proposal
    depends on the spec, its seed, k and the trials before it, not on the draws this
    process made earlier, so a resumed study proposes what an uninterrupted one would,
    even for a trial that was killed halfway through its proposal."""
    import optuna

    factory = _sampler_factory(spec)

    class TrialSeeded(optuna.samplers.BaseSampler):
        def __init__(self):
            self._inner = {}

        def _for(self, trial):
            if trial.number not in self._inner:
                self._inner[trial.number] = factory(trial_seed(spec.seed, trial.number))
            return self._inner[trial.number]

        def infer_relative_search_space(self, study, trial):
            return self._for(trial).infer_relative_search_space(study, trial)

        def sample_relative(self, study, trial, search_space):
            return self._for(trial).sample_relative(study, trial, search_space)

        def sample_independent(self, study, trial, name, distribution):
            own = factory(trial_seed(spec.seed, trial.number, name))
            return own.sample_independent(study, trial, name, distribution)

        def before_trial(self, study, trial):
            self._for(trial).before_trial(study, trial)

        def after_trial(self, study, trial, state, values):
            self._for(trial).after_trial(study, trial, state, values)
            self._inner.pop(trial.number, None)

    return TrialSeeded()


@contextlib.contextmanager
def study_lock(out: Path):
    """Hold DIR/study.lock (released by the system when the process dies, even by kill
    -9): one calibrate process per study folder. Refuses a folder in use."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "study.lock", "a") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise StickslipError(f"{out}: another calibrate process runs this study") from None
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _drop_partial_line(journal: Path) -> None:
    """Cut a journal to its last complete line: an operation a kill interrupted while
    it was being written never happened (Optuna refuses lines after a partial one)."""
    if not journal.exists():
        return
    data = journal.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(journal, "r+b") as handle:
            handle.truncate(data.rfind(b"\n") + 1)


def _canonical(fingerprint: dict) -> str:
    return json.dumps(fingerprint, indent=1, sort_keys=True)


def _saved_fingerprint(path: Path) -> str | None:
    """A study's saved spec fingerprint without the base's run options (studies saved
    before they were left out of the fingerprint kept them) and with the config keys
    added since at their old values; None if unreadable."""
    try:
        saved = json.loads(path.read_text())
        saved["base"] = ADDED_KEYS | {k: v for k, v in saved["base"].items()
                                      if k not in RUN_OPTIONS}  # fmt: skip
    except (ValueError, TypeError, KeyError, AttributeError):
        return None
    return _canonical(saved)


def open_study(spec: Spec, out: Path, *, create: bool = True):
    """The study of ``out`` (its journal file), created if new; with create=False the
    caller has checked that there is one, and its spec.json is not rewritten. A study of
    another spec (anything but the number of trials and the base's run options changed)
    is refused. Call it holding study_lock(out): the journal's own lock file, if a killed
    process left one, is stale then and removed."""
    import optuna
    from optuna.storages.journal import JournalFileBackend, JournalStorage

    (out / "trials").mkdir(parents=True, exist_ok=True)
    (out / (JOURNAL + ".lock")).unlink(missing_ok=True)  # Optuna's lock: journal path + .lock
    _drop_partial_line(out / JOURNAL)
    mine = _canonical(spec.fingerprint())
    saved = out / FINGERPRINT
    if (out / JOURNAL).exists() and saved.exists() and _saved_fingerprint(saved) != mine:
        raise SpecError(f"{out}: holds a study of another spec ({spec.path} differs in more "
                        "than [search] trials and run options); use another -o DIR")  # fmt: skip
    if create:
        saved.write_text(mine)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = JournalStorage(JournalFileBackend(str(out / JOURNAL)))
    return optuna.create_study(storage=storage, study_name=STUDY_NAME, direction="minimize",
                               sampler=trial_seeded_sampler(spec), load_if_exists=True)  # fmt: skip


# ----------------------------------------------------------------------------- the loop


@dataclasses.dataclass
class _InFlight:
    """A trial whose runs are submitted (futures: one per seed)."""

    number: int
    trial_id: int
    params: dict
    futures: list
    config: dict | None = None
    error: str = ""
    unscored: str = ""  # why it is not run: its spring could not load (spec.unloaded)


def _submit(client, spec: Spec, out: Path, number: int, trial_id: int, params: dict):
    flight = _InFlight(number, trial_id, dict(params), [])
    try:
        configs = [trial_config(spec, params, seed) for seed in spec.seeds]
    except ConfigError as exc:
        flight.error = f"ConfigError: {exc}"
        return flight
    flight.config = configs[0].to_dict()
    if spec.steady and unloaded(spec, configs[0]):
        flight.unscored = (f"not run: its spring needs {loading_time(spec, configs[0]):.3g} "
                           f"tau_c to load, past shear_max = {spec.shear_max:g}")  # fmt: skip
        return flight
    flight.futures = [client.submit(run_trial_seed, cfg, str(run_path(out, number, cfg.seed)),
                                    detection_for(spec, cfg), pure=False)
                      for cfg in configs]  # fmt: skip
    return flight


def _next_done(pending: list[_InFlight], schedule: str) -> _InFlight:
    """The trial to tell next: the oldest ('ordered', which makes the study reproducible)
    or the first whose runs are all done ('as-completed')."""
    candidates = pending[:1] if schedule == "ordered" else pending
    while True:
        for flight in candidates:
            if all(f.done() for f in flight.futures):
                return flight
        from distributed import wait

        waiting = [f for flight in candidates for f in flight.futures if not f.done()]
        wait(waiting, return_when="FIRST_COMPLETED")


def _clean(value):
    """JSON-safe: NaN becomes None."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    return value


RUN_KEYS = ("seed", "run", "run_status", "regime", "relax_steps", "relaxed", "steady", "wall_s",
            "error")


def run_row(record: dict) -> dict:
    """A run's row of runs.csv (and confirm-runs.csv) from its task's record: RUN_KEYS,
    the run's own statistics (none if it failed) and its slips."""
    stats = statistics([record]) if not record["error"] else {}
    return {k: record.get(k) for k in RUN_KEYS} | stats | {"slips": record.get("slips")}


def _tell(study, spec: Spec, flight: _InFlight) -> None:
    """Store the trial's runs, statistics and distances as user attributes and tell
    Optuna its objective (or FAIL, with the errors)."""
    import optuna

    records = [f.result() for f in flight.futures]
    trial = optuna.Trial(study, flight.trial_id)
    if flight.unscored:
        trial.set_user_attr("config", flight.config)
        trial.set_user_attr("unscored", flight.unscored)
        study.tell(trial, state=optuna.trial.TrialState.FAIL)
        return
    runs = [run_row(r) for r in records]
    errors = [r["error"] for r in records if r["error"]] + [flight.error] * bool(flight.error)
    trial.set_user_attr("runs", [_clean(r) for r in runs])
    trial.set_user_attr("config", flight.config)
    trial.set_user_attr("wall_s", sum(r["wall_s"] for r in records))
    if errors:
        trial.set_user_attr("error", "; ".join(errors))
        study.tell(trial, state=optuna.trial.TrialState.FAIL)
        return
    stats = statistics(records)
    value, distances = objective(spec.targets, stats)
    trial.set_user_attr("stats", _clean(stats))
    trial.set_user_attr("distances", distances)
    reason = unscored(spec, records)
    if reason:
        trial.set_user_attr("unscored", reason)
        study.tell(trial, state=optuna.trial.TrialState.FAIL)
        return
    study.tell(trial, value)


def unscored(spec: Spec, records: list[dict]) -> str:
    """Why a trial's runs are not scored under [protocol] steady = true (a relaxation
    cut at relax_max_steps, a counted window still drifting: analysis.steady), or ""."""
    if not spec.steady:
        return ""
    reasons = [f"seed {r['seed']}: {why}" for r in records
               for why, ok in (("relaxation cut at relax_max_steps", r.get("relaxed")),
                               ("wall y or spring force still drifting", r.get("steady")))
               if not ok]  # fmt: skip
    return "; ".join(reasons)


def _best_text(study) -> str:
    try:
        best = study.best_trial
    except ValueError:
        return "best: -"
    return f"best {best.value:.3g} (#{best.number})"


def _complete(study, frozen, distributions: dict) -> dict:
    """The parameters of a RUNNING trial of an earlier process; those it had no time to
    draw before it was killed are drawn now (by the same trial-seeded sampler)."""
    if set(frozen.params) == set(distributions):
        return frozen.params
    import optuna

    # FrozenTrial has no public id; Trial(study, id) is how ask-and-tell reaches a trial
    trial = optuna.Trial(study, frozen._trial_id)
    return {name: _suggest(trial, name, d) for name, d in distributions.items()}


def _suggest(trial, name: str, distribution):
    """trial.suggest_* for an Optuna distribution (a drawn parameter returns its value)."""
    from optuna.distributions import CategoricalDistribution, IntDistribution

    if isinstance(distribution, CategoricalDistribution):
        return trial.suggest_categorical(name, distribution.choices)
    if isinstance(distribution, IntDistribution):
        return trial.suggest_int(name, distribution.low, distribution.high)
    return trial.suggest_float(name, distribution.low, distribution.high, log=distribution.log)


def _drive(study, spec: Spec, out: Path, client, total: int, slots: int, progress: bool,
           callback: Callable | None) -> None:  # fmt: skip
    """Keep ``slots`` trials in flight until the study holds ``total`` finished ones."""
    import optuna
    from tqdm import tqdm

    distributions = {p.name: p.distribution() for p in spec.params}
    trials = study.get_trials(deepcopy=False)
    running = [t for t in trials if t.state == optuna.trial.TrialState.RUNNING]
    pending = [_submit(client, spec, out, t.number, t._trial_id, _complete(study, t, distributions))
               for t in running]  # fmt: skip
    done = len(trials) - len(running)
    bar = tqdm(total=max(total, done), initial=done, desc="calibrate", unit="trial",
               disable=not progress, dynamic_ncols=True)  # fmt: skip
    bar.set_postfix_str(_best_text(study))
    with bar:
        while True:
            while len(pending) < slots and len(study.get_trials(deepcopy=False)) < total:
                trial = study.ask(distributions)
                pending.append(_submit(client, spec, out, trial.number, trial._trial_id,
                                       trial.params))  # fmt: skip
            if not pending:
                return
            flight = _next_done(pending, spec.schedule)
            pending.remove(flight)
            _tell(study, spec, flight)
            write_trials(study, spec, out)
            bar.update(1)
            bar.set_postfix_str(_best_text(study))
            if callback is not None:
                callback(study)


def run_study(
    spec: Spec,
    out_dir,
    *,
    trials: int | None = None,
    workers: int = 2,
    scheduler: str | None = None,
    progress: bool = False,
    plots: bool = True,
    callback: Callable | None = None,
    client=None,
) -> pd.DataFrame:
    """Run (or resume) the study of ``spec`` in ``out_dir`` until it holds ``trials``
    (default: the spec's) finished trials, as many in flight as the cluster has worker
    threads; write trials.csv, runs.csv, best.toml and the plots; return the trials
    table. The cluster: ``client`` (a dask.distributed Client) if given, else
    ``dask_client(workers, scheduler)``. ``callback(study)`` runs after every trial."""
    out = Path(out_dir).resolve()
    total = spec.trials if trials is None else trials
    if total < 1:
        raise SpecError(f"--trials must be >= 1, got {total}")
    with study_lock(out):
        study = open_study(spec, out)
        cluster = contextlib.nullcontext(client) if client else dask_client(workers, scheduler)
        with cluster as dask:
            slots = max(1, sum(dask.nthreads().values()))
            _drive(study, spec, out, dask, total, slots, progress, callback)
        table = write_trials(study, spec, out)
        write_best(study, spec, out)
        if plots:
            from stickslip.calibrate.plots import write_plots

            write_plots(study, spec, table, out)
    return table


# ----------------------------------------------------------------------------- outputs


def trials_table(study, spec: Spec) -> pd.DataFrame:
    """One row per trial: number, status, the proposal (for a scale-form parameter the
    multiplier, and <name>_value the config value), seeds, every statistic, slips,
    regime, the distances d_<target>, objective, wall_s (worker seconds) and error."""
    rows = []
    for t in study.get_trials(deepcopy=False):
        attrs, config = t.user_attrs, t.user_attrs.get("config") or {}
        status = STATUS.get(t.state.name, t.state.name.lower())
        row = {"number": t.number, "status": "unscored" if "unscored" in attrs else status}
        for p in spec.params:
            row[p.name] = t.params.get(p.name)
            if p.relative:
                row[f"{p.name}_value"] = config.get(p.name, np.nan)
        runs = attrs.get("runs", [])
        stats = attrs.get("stats") or {}
        row["seeds"] = " ".join(str(s) for s in spec.seeds)
        row |= {s: stats.get(s, np.nan) for s in STATISTICS}
        row["slips"] = sum(r["slips"] for r in runs) if runs and not attrs.get("error") else np.nan
        row["regime"] = "/".join(dict.fromkeys(r["regime"] for r in runs if r.get("regime")))
        row |= {f"d_{k}": v for k, v in (attrs.get("distances") or {}).items()}
        row |= {"objective": t.value if t.value is not None else np.nan,
                "wall_s": attrs.get("wall_s", np.nan), "error": attrs.get("error", "")}  # fmt: skip
        if spec.steady:
            row["unscored"] = attrs.get("unscored", "")
        rows.append(row)
    return pd.DataFrame(rows).fillna({"regime": "", "error": ""}) if rows else pd.DataFrame()


def runs_table(study) -> pd.DataFrame:
    """One row per run (trial and seed): its own statistics, regime, status, wall_s."""
    rows = [{"number": t.number} | r for t in study.get_trials(deepcopy=False)
            for r in t.user_attrs.get("runs", [])]  # fmt: skip
    return pd.DataFrame(rows)


def write_trials(study, spec: Spec, out: Path) -> pd.DataFrame:
    """Write DIR/trials.csv and DIR/runs.csv; return the trials table."""
    table = trials_table(study, spec)
    table.to_csv(out / "trials.csv", index=False)
    runs_table(study).to_csv(out / "runs.csv", index=False)
    return table


def best_config(study, spec: Spec) -> Config | None:
    """The config of the best complete trial's first seed (threads as in the base), or
    None if no trial completed."""
    try:
        best = study.best_trial
    except ValueError:
        return None
    cfg = from_dict(best.user_attrs["config"], source=f"trial {best.number}")
    return cfg.replace(threads=spec.base.threads)


def write_best(study, spec: Spec, out: Path) -> Path | None:
    """DIR/best.toml: the best trial's complete config, with a comment header of its
    number, objective, proposal and statistics (None if no trial completed)."""
    cfg = best_config(study, spec)
    if cfg is None:
        return None
    best = study.best_trial
    stats = best.user_attrs.get("stats") or {}
    lines = [f"# best trial {best.number} of calibration '{spec.name}': objective "
             f"{best.value:.6g} (seeds {' '.join(map(str, spec.seeds))}; this is seed "
             f"{cfg.seed}'s run)",  # fmt: skip
             "# proposal: " + ", ".join(f"{k} = {v!r}" for k, v in best.params.items()),
             "# statistics: " + ", ".join(f"{k} = {v:.4g}" if v is not None else f"{k} = -"
                                          for k, v in stats.items()),
             "# the trial's protocol: raise samples, lower frame_every for a full run"]  # fmt: skip
    path = out / "best.toml"
    path.write_text("\n".join(lines) + "\n\n" + cfg.to_toml())
    return path
