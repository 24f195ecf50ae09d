"""Contact measures over system-system contacts (paper Sec. 3.4 and Appendix).

Forces in units of m d / tau_c^2. Contacts with fn = 0 have no defined F_t/F_n and are left
out of `Ft_Fn` and `RMN`; they count for Z and for broken contacts. Every function takes an
optional precomputed `SystemContacts` (``sc=``) of its frame(s).
"""

from __future__ import annotations

import numpy as np

from stickslip.measures.networks import SystemContacts, match_keys, resolve
from stickslip.model.frame import Cell, Frame

MOBILE_EPS = 1e-3  # a contact is mobile iff |ft|/fn > mu - MOBILE_EPS


def coordination(cell: Cell, frame: Frame, *, sc: SystemContacts | None = None) -> float:
    """Z = 2 * (number of system-system contacts) / n_system (contacts per system particle)."""
    return 2.0 * len(resolve(cell, frame, sc)) / cell.n_system


def friction_measures(
    cell: Cell, frame: Frame, *, sc: SystemContacts | None = None
) -> tuple[float, float]:
    """(Ft_Fn, RMN): mean |ft|/fn over contacts with fn > 0, and mobile / non-mobile.

    Mobile: |ft|/fn > cell.mu - 1e-3. Ft_Fn is NaN without contacts, RMN is NaN when no
    contact is non-mobile or mu is unknown (NaN: an imported run given none).
    """
    sc = resolve(cell, frame, sc)
    loaded = sc.fn > 0
    ratio = np.abs(sc.ft[loaded]) / sc.fn[loaded]
    ft_fn = float(ratio.mean()) if ratio.size else np.nan
    n_mobile = int(np.count_nonzero(ratio > cell.mu - MOBILE_EPS))
    n_non = ratio.size - n_mobile
    rmn = n_mobile / n_non if n_non and not np.isnan(cell.mu) else np.nan  # mu unknown: NaN
    return ft_fn, rmn


def broken_contacts(
    cell: Cell,
    frame_a: Frame,
    frame_b: Frame,
    *,
    sc_a: SystemContacts | None = None,
    sc_b: SystemContacts | None = None,
) -> tuple[float, float]:
    """(r_bc, f_bc) between frames t (a) and t+1 (b).

    A contact of t is broken if it is missing at t+1. r_bc = broken / contacts at t (NaN if
    t has none); f_bc = mean fn at t of the broken contacts, NaN if none broke (the
    paper's mean over an empty set is undefined; r_bc = 0 tells it from a missing frame).
    """
    sc_a, sc_b = resolve(cell, frame_a, sc_a), resolve(cell, frame_b, sc_b)
    if len(sc_a) == 0:
        return np.nan, np.nan
    broken = ~match_keys(sc_a.keys, sc_b.keys)
    n_broken = int(np.count_nonzero(broken))
    f_bc = float(sc_a.fn[broken].mean()) if n_broken else np.nan
    return n_broken / len(sc_a), f_bc
