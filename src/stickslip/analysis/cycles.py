"""Epochs placed in the stick-slip cycle: control times, windows cut from strided rows,
cycle-phase epochs, epochs after a slip, and the periodogram of an averaged curve.

Pure numpy over sample indices (0-based positions in the wall series); no I/O. A
*cycle* runs from one onset to the next; its *stick* from the previous slip's end to
the onset. docs/events.md, section 3, gives the definitions and the reasons.
"""

from __future__ import annotations

import numpy as np

CONTROL_STREAM = 0x5C0A7  # the control draw's stream, apart from the config's other draws
PHASE_BINS = 20  # bins of the cycle phase 0 -> 1
DETREND_DEGREE = 3  # the polynomial taken off a curve before its periodogram (relaxation)
MIN_CYCLES = 3  # the periodogram's lowest frequency: cycles per window
MIN_PERIOD = 4  # samples: its shortest period (the strided rows alias anything faster)


# ----------------------------------------------------------------------------- control times


def stick_stretches(onsets, previous_ends, ends, n_samples: int) -> list[tuple[int, int, bool]]:
    """(first, stop, slip_follows) of every stick stretch: from each slip's end (0 for the
    series start) to the next onset (slip_follows True), and after the last slip's end to
    the series end (False). previous_ends as SlipEvents.previous_ends(): -1 none,
    n_samples for a slip that never ended; ends: each event's end (-1 never ended)."""
    onsets = np.asarray(onsets, dtype=np.int64)
    out = []
    for onset, prev in zip(onsets, np.asarray(previous_ends, dtype=np.int64), strict=True):
        first = 0 if prev < 0 else int(prev)
        if first < onset:
            out.append((first, int(onset), True))
    last_end = int(ends[-1]) if len(onsets) else 0
    if len(onsets) == 0:
        out.append((0, int(n_samples), False))
    elif last_end >= 0 and last_end < n_samples:
        out.append((last_end, int(n_samples), False))
    return out


def control_onsets(onsets, previous_ends, ends, n_samples: int, window: int, count: int,
                   seed: int) -> np.ndarray:  # fmt: skip
    """`count` sample indices c drawn at random (seeded, without replacement) among the
    stick times whose window [c - window, c] lies in one stick and after which no slip
    starts within `window` samples (c + window before the next onset, and before the
    series end, where it is not known whether one follows). Sorted; fewer when fewer
    such times exist."""
    pools = []
    for first, stop, _ in stick_stretches(onsets, previous_ends, ends, n_samples):
        lo, hi = first + window, stop - window  # c in [lo, hi): c + window < stop
        if hi > lo:
            pools.append(np.arange(lo, hi, dtype=np.int64))
    if not pools or count <= 0:
        return np.zeros(0, dtype=np.int64)
    candidates = np.concatenate(pools)
    rng = np.random.default_rng([int(seed), CONTROL_STREAM])
    take = min(int(count), candidates.size)
    return np.sort(rng.choice(candidates, size=take, replace=False))


# ----------------------------------------------------------------------------- binned epochs


def bin_means(samples: np.ndarray, values: np.ndarray, lo: np.ndarray,
              hi: np.ndarray) -> np.ndarray:  # fmt: skip
    """Mean of the rows of `values` (R, m) whose sample (sorted, (R,)) lies in [lo, hi),
    for every pair of bounds (any shape S): (*S, m), NaN for an empty bin; NaN values
    are left out of their bin's mean."""
    samples = np.asarray(samples)
    finite = np.isfinite(values)
    csum = np.vstack([np.zeros((1, values.shape[1])), np.cumsum(np.where(finite, values, 0),
                                                                axis=0)])  # fmt: skip
    ccount = np.vstack([np.zeros((1, values.shape[1])), np.cumsum(finite, axis=0)])
    a = np.searchsorted(samples, np.asarray(lo), side="left")
    b = np.searchsorted(samples, np.asarray(hi), side="left")
    n = ccount[b] - ccount[a]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, (csum[b] - csum[a]) / n, np.nan)


def windows_before(samples, values, anchors, n_bins: int, width: int):
    """Windows of n_bins bins of `width` samples before each anchor (the bin nearest the
    anchor last): (n_anchors, n_bins, m), from rows at `samples`; bin j covers
    [anchor - (n_bins - j) width, anchor - (n_bins - j - 1) width)."""
    anchors = np.asarray(anchors, dtype=np.int64)[:, None]
    back = (n_bins - np.arange(n_bins))[None, :]
    return bin_means(samples, values, anchors - back * width, anchors - (back - 1) * width)


def windows_after(samples, values, anchors, n_bins: int, width: int):
    """Windows of n_bins bins of `width` samples from each anchor on: bin j covers
    [anchor + j width, anchor + (j + 1) width); (n_anchors, n_bins, m)."""
    anchors = np.asarray(anchors, dtype=np.int64)[:, None]
    j = np.arange(n_bins)[None, :]
    return bin_means(samples, values, anchors + j * width, anchors + (j + 1) * width)


def phase_epochs(samples, values, onsets, n_bins: int = PHASE_BINS):
    """Cycle-phase epochs: for each cycle (one onset to the next), the mean of the rows
    in each of n_bins equal parts of it (phase = time since the previous onset over the
    interval, 0 -> 1): (n_onsets - 1, n_bins, m); row k is the cycle ending at onset
    k + 1. Returns also the phase bins' centres."""
    onsets = np.asarray(onsets, dtype=np.int64)
    start, stop = onsets[:-1, None], onsets[1:, None]
    edges = np.arange(n_bins + 1)[None, :] / n_bins
    bounds = np.ceil(start + edges * (stop - start)).astype(np.int64)
    centres = (np.arange(n_bins) + 0.5) / n_bins
    return bin_means(samples, values, bounds[:, :-1], bounds[:, 1:]), centres


# ----------------------------------------------------------------------------- oscillation


def spectra(curves: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(frequencies (F,), power (B, F)) of the periodogram of each row of curves (B, T),
    each detrended first by its least-squares polynomial of DETREND_DEGREE (a slip's
    relaxation is smooth, a wave is not) and tapered by a Hann window (what is left of
    a fast transient at the window's start does not spread over every frequency), at
    MIN_CYCLES or more cycles per window and periods of MIN_PERIOD samples or more (the
    strided rows sample a process that moves between them: what is faster is aliased)."""
    curves = np.atleast_2d(curves)
    t = np.linspace(-1.0, 1.0, curves.shape[1])
    design = np.vander(t, DETREND_DEGREE + 1)
    coef = np.linalg.lstsq(design, curves.T, rcond=None)[0]
    resid = (curves - (design @ coef).T) * np.hanning(curves.shape[1])
    power = np.abs(np.fft.rfft(resid, axis=1)) ** 2
    freqs = np.fft.rfftfreq(curves.shape[1], d=dt)
    keep = (np.arange(freqs.size) >= MIN_CYCLES) & (freqs <= 1.0 / (MIN_PERIOD * dt) + 1e-12)
    return freqs[keep], power[:, keep]


def spectral_peak(curves: np.ndarray, dt: float, background=None) -> dict[str, np.ndarray]:
    """The largest ratio of each row's periodogram (`spectra`) to `background` (F,), a
    spectrum without the oscillation (default: flat), and its period (tau_c). Against
    the mean spectrum of curves without a wave, the ratio's peak is the power of a
    phase-locked wave over the background's at its frequency."""
    freqs, power = spectra(curves, dt)
    if freqs.size == 0:
        nan = np.full(power.shape[0], np.nan)
        return {"period": nan, "peak": nan}
    ratio = power / (np.ones(freqs.size) if background is None else background)
    best = np.argmax(ratio, axis=1)
    return {"period": 1.0 / freqs[best], "peak": ratio[np.arange(len(ratio)), best]}
