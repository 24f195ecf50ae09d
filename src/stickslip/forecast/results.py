"""The results of a forecast (stickslip.forecast.driver): frozen dataclasses, each with
`to_json()` (its object in forecast.json; the layout is in docs/forecast.md) and
`from_json(obj)`, which reads it back."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np


def _plain(obj) -> dict:
    """A result's fields in order, those that default to None only when set."""
    out = {}
    for f in fields(obj):
        value = getattr(obj, f.name)
        if value is not None or f.default is not None:
            out[f.name] = value
    return out


def _each(mapping: dict | None, convert) -> dict | None:
    """`convert` applied to each value of `mapping` (None stays None)."""
    return None if mapping is None else {k: convert(v) for k, v in mapping.items()}


class _Plain:
    """A result whose forecast.json object is its fields (see `_plain`)."""

    def to_json(self) -> dict:
        return _plain(self)

    @classmethod
    def from_json(cls, data: dict):
        return cls(**data)


@dataclass(frozen=True)
class SetScore(_Plain):
    """Test scores of a feature set (or of one model) at one horizon; the fields after ap
    only for a set's chosen model on a scored horizon."""

    auc: float | None  # ROC AUC
    ap: float | None  # average precision
    model: str | None = None  # the chosen model, one of MODELS
    auc_ci: list[float] | None = None  # 95 % interval over resampled test slips
    p_beats_baselines: float | None = None  # fraction of resamples above both baselines
    auc_over_baselines: float | None = None  # auc minus the better baseline's
    ap_over_baselines: float | None = None  # ap minus the better baseline's
    beats_baselines: bool | None = None  # auc and ap above both baselines'


@dataclass(frozen=True)
class Counts(_Plain):
    """Rows (train, test) and positive rows at one horizon; slips with a positive row."""

    train: int
    train_positive: int
    test: int
    test_positive: int
    train_slips: int
    test_slips: int


@dataclass(frozen=True)
class LeadTimes(_Plain):
    """Warnings on the test slips at the training threshold (`lead_times`; tau_c)."""

    threshold: float  # model score
    test_false_alarm_rate: float  # fraction of the negative test rows with an alarm
    n_events: int  # test slips
    n_warned: int  # test slips with a sustained warning
    median_sustained: float | None
    first: list[float | None]  # per test slip
    sustained: list[float | None]  # per test slip


@dataclass(frozen=True)
class Roc(_Plain):
    """A test ROC curve on a grid of false-positive rates (for the figure)."""

    fpr: list[float]
    tpr: list[float]


@dataclass(frozen=True)
class TtfScore(_Plain):
    """A feature set's time-to-failure regression on the test rows."""

    r2: float | None
    r2_ci: list[float] | None  # 95 % interval over resampled test slips
    model: str  # the chosen regressor, one of TTF_MODELS
    validation_r2: dict[str, float | None]  # per regressor, on the inner time split


@dataclass(frozen=True)
class TtfResult:
    """The time-to-failure regression on one split (`evaluate_ttf`)."""

    target: str  # what is regressed, with its unit
    test: int  # test rows
    test_slips: int
    status: str  # "ok" or "too_few_test_slips"
    message: str  # why there are no scores ("" when ok)
    sets: dict[str, TtfScore]  # per feature set (SETS), when ok

    def to_json(self) -> dict:
        return {**_plain(self), "sets": _each(self.sets, TtfScore.to_json)}

    @classmethod
    def from_json(cls, data: dict) -> TtfResult:
        return cls(**{**data, "sets": _each(data["sets"], TtfScore.from_json)})


PARTS = ("counts", "models", "lead_times", "roc", "importance")  # per-horizon tables
NO_POSITIVES = "no positive (or no negative) samples in the training or test rows"


@dataclass(frozen=True)
class HorizonResult:
    """Every set and model at one horizon (`evaluate_horizon`); the fields after counts
    only on a scored horizon (importance: if asked for)."""

    status: str  # "ok", "no_positives", "too_few_test_slips" or "too_few_slips"
    message: str  # why there are no scores ("" when ok)
    sets: dict[str, SetScore]  # per set (SETS): the chosen model's test scores
    counts: Counts | None = None
    models: dict[str, dict[str, SetScore]] | None = None  # per set, per model: test scores
    validation_auc: dict[str, dict[str, float | None]] | None = None  # per set, per model
    lead_times: dict[str, LeadTimes] | None = None  # per set
    roc: dict[str, Roc] | None = None  # per set
    importance: dict[str, dict[str, float]] | None = None  # per set: measure -> AUC drop

    @property
    def note(self) -> str:
        """forecast.json's horizon_status: "ok" or why there are no scores."""
        return "ok" if self.status == "ok" else self.message

    def parts(self) -> dict:
        """This horizon's entries of the per-horizon tables of forecast.json (PARTS)."""
        models = None if self.models is None else {
            n: {**_each(per, SetScore.to_json), "validation_auc": self.validation_auc[n]}
            for n, per in self.models.items()}  # fmt: skip
        parts = {"counts": None if self.counts is None else self.counts.to_json(),
                 "models": models, "lead_times": _each(self.lead_times, LeadTimes.to_json),
                 "roc": _each(self.roc, Roc.to_json), "importance": self.importance}  # fmt: skip
        return {k: v for k, v in parts.items() if v is not None}

    @classmethod
    def from_json(cls, data: dict, h: str) -> HorizonResult:
        """Horizon `h` (its key) of a split's forecast.json object."""
        note = data.get("horizon_status", {}).get(h)
        part = {k: data.get(k, {}).get(h) for k in PARTS}
        return cls(*_status_of(note, data), _each(data["horizons"][h], SetScore.from_json),
                   counts=None if part["counts"] is None else Counts.from_json(part["counts"]),
                   models=_each(part["models"], _model_scores),
                   validation_auc=_each(part["models"], lambda per: per["validation_auc"]),
                   lead_times=_each(part["lead_times"], LeadTimes.from_json),
                   roc=_each(part["roc"], Roc.from_json),
                   importance=part["importance"])  # fmt: skip


def _model_scores(per: dict) -> dict[str, SetScore]:
    """Each model's test scores from a set's forecast.json "models" entry."""
    return {m: SetScore.from_json(s) for m, s in per.items() if m != "validation_auc"}


def _status_of(note: str | None, split: dict) -> tuple[str, str]:
    """A horizon's (status, message) from its horizon_status note; a split without notes
    (too few slips) gives its own."""
    if note is None:
        return split["status"], split["message"]
    if note == "ok":
        return "ok", ""
    return ("no_positives" if note == NO_POSITIVES else "too_few_test_slips"), note


@dataclass(frozen=True)
class SplitResult:
    """The forecast on one split (by time or by realization). Horizons are keyed as in
    forecast.json ("1", "2", "0.5": tau_c). A split with too few slips has no scores, no
    split description and no ttf, but its n_events."""

    status: str  # "ok", "too_few_slips", "too_few_test_slips" or "no_positives"
    message: str  # why there are no scores ("" when ok)
    horizons: dict[str, HorizonResult]
    split: dict | None = None  # the split's description (forecast.json "split")
    ttf: TtfResult | None = None
    false_alarm: float | None = None  # training false-alarm rate of the lead-time threshold
    n_events: int | None = None  # slip cycles with stick rows, when too few

    def to_json(self) -> dict:
        head = {"status": self.status, "message": self.message}
        sets = {h: _each(r.sets, SetScore.to_json) for h, r in self.horizons.items()}
        if self.split is None:
            return {**head, "n_events": self.n_events, "horizons": sets}
        parts = [(h, r.parts()) for h, r in self.horizons.items()]
        tables = {k: {h: p[k] for h, p in parts if k in p} for k in PARTS}
        return {**head, "horizons": sets, **tables,
                "horizon_status": {h: r.note for h, r in self.horizons.items()},
                "split": self.split, "ttf": self.ttf.to_json(),
                "false_alarm": self.false_alarm}  # fmt: skip

    @classmethod
    def from_json(cls, data: dict) -> SplitResult:
        horizons = {h: HorizonResult.from_json(data, h) for h in data["horizons"]}
        if "split" not in data:
            return cls(data["status"], data["message"], horizons, n_events=data["n_events"])
        return cls(data["status"], data["message"], horizons, data["split"],
                   TtfResult.from_json(data["ttf"]), data["false_alarm"])  # fmt: skip


@dataclass(frozen=True)
class ForecastResult:
    """The forecast of one or more realizations (`forecast_tables`, `forecast_runs`).

    primary: the results of the split by realization when there are several, else by
    time; other_splits: the other one's. forecast.json holds the primary's keys at its
    top level, then these fields in this order (None: absent, as for a forecast made
    without any usable measure table)."""

    primary: SplitResult
    split_kind: str | None = None  # the primary's split: "realization" or "time"
    other_splits: dict[str, SplitResult] | None = None
    n_realizations: int | None = None
    false_alarm: float | None = None  # training false-alarm rate of the lead-time threshold
    train_fraction: float | None = None  # of the cycles (time) or realizations
    n_events: int | None = None  # slip cycles with stick rows, all realizations
    features: dict | None = None  # lag_rows, row_spacing and delay (tau_c), sets (names)
    run: str | list[str] | None = None  # the run file's name (several: a list)
    stride: int | None = None  # production samples between measured rows
    sample_spacing: float | None = None  # tau_c
    n_slips: int | None = None  # slips detected in the runs
    measures_table: str | None = None  # file name of the strided measure tables
    figures: dict[str, str] | None = None  # figure ("roc", "lead_times") -> file name

    @property
    def status(self) -> str:
        return self.primary.status

    @property
    def message(self) -> str:
        return self.primary.message

    @property
    def splits(self) -> dict[str, SplitResult]:
        """Every split's results by kind, the primary first."""
        return {self.split_kind or "time": self.primary, **(self.other_splits or {})}

    def to_json(self) -> dict:
        """The forecast.json object (numbers as Python numbers, NaN and inf as null)."""
        meta = {**_plain(self), "other_splits": _each(self.other_splits, SplitResult.to_json)}
        meta = {k: v for k, v in meta.items() if k != "primary" and v is not None}
        return _jsonable({**self.primary.to_json(), **meta})

    @classmethod
    def from_json(cls, data: dict) -> ForecastResult:
        """The result a forecast.json object holds; ValueError if it holds none."""
        try:
            meta = {f.name: data[f.name] for f in fields(cls) if f.name in data}
            meta.pop("primary", None)
            meta["other_splits"] = _each(meta.get("other_splits"), SplitResult.from_json)
            return cls(SplitResult.from_json(data), **meta)
        except (KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f"not a forecast.json object: {exc!r}") from exc


def _jsonable(value):
    """The result with numpy scalars as Python numbers and NaN / inf as null."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value
