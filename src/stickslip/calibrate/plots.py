"""Figures of a calibration study, and which parameters matter most.

objective.png: the objective of every trial and the best so far; statistics.png: every
statistic against every parameter, with the targets; regime-map.png: the trials in the
plane of the two most influential parameters, coloured by objective, marked by regime.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from stickslip.calibrate.spec import LOG_STATISTICS, STATISTICS, Param, Spec

FANOVA_MIN = 10  # complete trials from which fANOVA ranks the parameters
REGIME_MARKERS = {"stick-slip": "o", "steady sliding": "s", "creep/stick": "^"}


def _coordinate(param: Param, values: pd.Series) -> np.ndarray:
    """Numbers to plot or rank a parameter by (a choice: its index in the list)."""
    if param.kind == "choice":
        index = {repr(c): i for i, c in enumerate(param.choices)}
        return np.array([index.get(repr(v), np.nan) for v in values], float)
    return values.to_numpy(float)


def importance(study, spec: Spec, table: pd.DataFrame) -> tuple[pd.Series, str]:
    """Importance of each parameter for the objective, largest first, and the method:
    Optuna's fANOVA from FANOVA_MIN complete trials on, else |Spearman rank
    correlation| of parameter and objective (0 where undefined)."""
    from scipy.stats import spearmanr

    names = [p.name for p in spec.params]
    done = table[table["status"] == "complete"] if len(table) else table
    if len(done) >= FANOVA_MIN:
        import optuna

        evaluator = optuna.importance.FanovaImportanceEvaluator(seed=spec.seed)
        try:
            scores = optuna.importance.get_param_importances(study, evaluator=evaluator,
                                                             params=names)  # fmt: skip
        except (ValueError, RuntimeError):  # e.g. every objective equal: rank instead
            scores = None
        if scores is not None:
            ranked = pd.Series(scores, dtype=float).reindex(names).fillna(0.0)
            return ranked.sort_values(ascending=False, kind="stable"), "fANOVA"
    scores = {}
    for p in spec.params:
        x, y = _coordinate(p, done[p.name]) if len(done) else [], done.get("objective", [])
        rho = spearmanr(x, y).statistic if len(done) >= 3 and np.ptp(x) > 0 else np.nan
        scores[p.name] = abs(rho) if np.isfinite(rho) else 0.0
    return pd.Series(scores, dtype=float).sort_values(ascending=False, kind="stable"), "Spearman"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _axis(ax, param: Param, which: str) -> None:
    """The parameter's search range (log scale for log-float), or the choices' names as
    ticks for a choice."""
    if param.kind != "choice":
        low, high = (np.log(param.low), np.log(param.high)) if param.log else (param.low,
                                                                                 param.high)
        pad = 0.04 * (high - low)
        limits = (low - pad, high + pad)
        getattr(ax, f"set_{which}lim")(np.exp(limits) if param.log else limits)
    if param.log:
        from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

        getattr(ax, f"set_{which}scale")("log")
        axis = getattr(ax, f"{which}axis")
        axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        axis.set_minor_formatter(NullFormatter())
    if param.kind == "choice":
        getattr(ax, f"set_{which}ticks")(range(len(param.choices)))
        getattr(ax, f"set_{which}ticklabels")([str(c) for c in param.choices])
    getattr(ax, f"set_{which}label")(param.name + (" (x base)" if param.relative else ""))


def plot_objective(table: pd.DataFrame, path) -> Path:
    """Objective against trial number (failed trials: red x at the top), best so far."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    done = table[table["status"] == "complete"]
    ax.plot(done["number"], done["objective"], "o", ms=4, color="tab:blue", label="trial")
    best = done["objective"].cummin()
    ax.step(done["number"], best, where="post", color="k", label="best so far")
    failed = table[table["status"] == "failed"]
    top = done["objective"].max() if len(done) else 1.0
    ax.plot(failed["number"], np.full(len(failed), top), "x", color="tab:red", label="failed")
    ax.set(xlabel="trial", ylabel="objective", ylim=(0, None))
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.legend(frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def plot_statistics(table: pd.DataFrame, spec: Spec, path) -> Path:
    """Every statistic (rows) against every parameter (columns), targets dashed."""
    plt = _pyplot()
    done = table[table["status"] == "complete"]
    targets = {t.name: t.value for t in spec.targets}
    rows, cols = len(STATISTICS), len(spec.params)
    fig, axes = plt.subplots(rows, cols, figsize=(3.0 * cols + 0.5, 2.1 * rows),
                             squeeze=False, sharex="col", sharey="row")  # fmt: skip
    for j, p in enumerate(spec.params):
        x = _coordinate(p, done[p.name])
        for i, stat in enumerate(STATISTICS):
            ax = axes[i, j]
            y = done[stat].to_numpy(float)
            if stat in LOG_STATISTICS:
                y = np.where(y > 0, y, np.nan)
                ax.set_yscale("log")
            ax.plot(x, y, "o", ms=3.5, color="tab:blue")
            if stat in targets:
                ax.axhline(targets[stat], color="tab:red", ls="--", lw=1)
            if j == 0:
                ax.set_ylabel(stat)
        _axis(axes[-1, j], p, "x")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_regime_map(table: pd.DataFrame, params: tuple[Param, Param], title: str, path) -> Path:
    """The trials in the plane of two parameters: colour the objective, marker the
    regime, grey x the failed trials, a star around the best."""
    plt = _pyplot()
    px, py = params
    fig, ax = plt.subplots(figsize=(6.2, 4.8))
    done = table[table["status"] == "complete"]
    scatter = None
    for regime, group in done.groupby(done["regime"].where(done["regime"] != "", "none")):
        marker = REGIME_MARKERS.get(regime, "D")
        scatter = ax.scatter(_coordinate(px, group[px.name]), _coordinate(py, group[py.name]),
                             c=group["objective"], cmap="viridis", vmin=0,
                             vmax=max(done["objective"].max(), 1e-9), marker=marker, s=40,
                             edgecolors="k", linewidths=0.4, label=regime)  # fmt: skip
    failed = table[table["status"] == "failed"]
    ax.scatter(_coordinate(px, failed[px.name]), _coordinate(py, failed[py.name]),
               marker="x", color="0.5", label="failed")  # fmt: skip
    if len(done):
        best = done.loc[done["objective"].idxmin()]
        ax.scatter(_coordinate(px, best[[px.name]]), _coordinate(py, best[[py.name]]), s=260,
                   marker="*", facecolors="none", edgecolors="tab:red", label="best")  # fmt: skip
    if scatter is not None:
        fig.colorbar(scatter, ax=ax, label="objective")
    _axis(ax, px, "x")
    _axis(ax, py, "y")
    ax.set_title(title, fontsize=10)
    ax.legend(frameon=False, fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def write_plots(study, spec: Spec, table: pd.DataFrame, out: Path) -> list[Path]:
    """objective.png, statistics.png, importance.csv and (two parameters or more)
    regime-map.png in ``out``."""
    if table.empty:
        return []
    paths = [plot_objective(table, out / "objective.png"),
             plot_statistics(table, spec, out / "statistics.png")]  # fmt: skip
    scores, method = importance(study, spec, table)
    frame = scores.rename("importance").rename_axis("parameter").reset_index()
    frame.assign(method=method).to_csv(out / "importance.csv", index=False)
    paths.append(out / "importance.csv")
    if len(spec.params) >= 2:
        by_name = {p.name: p for p in spec.params}
        first, second = (by_name[n] for n in scores.index[:2])
        title = f"objective; axes: the two most influential parameters ({method})"
        paths.append(plot_regime_map(table, (first, second), title, out / "regime-map.png"))
    return paths
