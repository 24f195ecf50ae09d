"""Every measure, described once: the table's columns, the plots' labels and groups, the
report's figures, the forecast's feature sets and the verdict's claims all come from here.

Units are reduced (length d, mass m, time tau_c). Groups follow the paper's Sec. 4.2:
``wall`` (Fig. 6: the top wall's motion before slips), ``global`` (Figs. 7, 8 and the
appendix: system-wide static averages), ``local`` (Fig. 9: local, time-differential
measures) and ``""`` for the columns the paper does not discuss as precursors. A ``pair``
measure in row t compares frames t and t+1; a measure with ``modulus_of`` is the modulus
of a table column, added for the statistics (it is not a column itself).
"""

from __future__ import annotations

from dataclasses import dataclass

GROUPS = ("wall", "global", "local")


@dataclass(frozen=True)
class Claim:
    """What the paper states for a measure: a few words, the kind of behaviour ('linear'
    or 'rises' before a slip, 'oscillates' after one, 'shown': drawn, nothing stated)
    and, for linear ones, the sign of the change (0: none)."""

    paper: str
    kind: str
    direction: int = 0


@dataclass(frozen=True)
class Measure:
    """One measure: its name (the table column), symbol (matplotlib mathtext), unit,
    group, whether it compares two frames, the paper's figure panel ('7e'; '' if none),
    what it means, what the paper claims of it before a slip (and after one), and the
    column it is the modulus of ('' for a table column)."""

    name: str
    symbol: str
    unit: str
    group: str
    meaning: str
    figure: str = ""
    claim: Claim | None = None
    pair: bool = False
    modulus_of: str = ""
    after: Claim | None = None  # what the paper states of it after a slip


_F = "m d / tau_c^2"
_S = "m / tau_c^2"
_V = "d / tau_c"
_E = "m d^2 / tau_c^2"
_RISES = "slow decrease, then rapid growth before the onset"


def _linear(text: str, direction: int = 0) -> Claim:
    return Claim(text, "linear", direction)


def _rises(text: str = _RISES) -> Claim:
    return Claim(text, "rises")


MEASURES = (
    Measure("time", "$t$", "tau_c", "", "sample time"),
    Measure("wall_x", "$x$", "d", "", "top-wall x"),
    Measure("wall_y", "$y$", "d", "global", "top-wall y", "7b",
            _linear("increases weakly: dilation", +1)),
    Measure("wall_vx", "$v_x$", _V, "wall", "top-wall x velocity", "6a",
            _rises("fluctuates, rises steadily from about -5, doubles over [-5, -0.2]")),
    Measure("wall_ax", "$a_x$", "d / tau_c^2", "wall", "top-wall x acceleration", "6b",
            Claim("shown with v_x; the caption states nothing of it", "shown")),
    Measure("spring_force", "$f_s$", _F, "global", "driving spring force k_s (anchor - x)",
            "7a", _linear("increases linearly", +1)),
    Measure("Z", "$Z$", "1", "global", "2 system-system contacts / n_system", "A1",
            _linear("decreases almost linearly", -1)),
    Measure("Ft_Fn", "$F_t/F_n$", "1", "global",
            "mean |ft| / fn over system-system contacts with fn > 0", "7c",
            _linear("increases linearly", +1)),
    Measure("RMN", "RMN", "1", "global",
            "mobile / non-mobile contacts (mobile: |ft| / fn > mu - 1e-3)", "7d",
            _linear("increases with F_t", +1)),
    Measure("TP0", "TP0", _F, "global", "total persistence of PD0 of FN(t)", "7e",
            _linear("increases linearly", +1)),
    Measure("TP1", "TP1", _F, "global", "total persistence of PD1 of FN(t)", "7f",
            _linear("no precursor: no clear change until the slip starts"),
            after=Claim("oscillates after a slip: damped aftershocks, compression waves "
                        "whose period scales with the bed height", "oscillates")),
    Measure("W2B0", "W2B0", _F, "local", "2-Wasserstein distance PD0(FN(t)) to PD0(FN(t+1))",
            "9a", _rises(), pair=True),
    Measure("W2B1", "W2B1", _F, "local", "2-Wasserstein distance PD1(FN(t)) to PD1(FN(t+1))",
            "9b", _rises(), pair=True),
    Measure("f_plr", "$f_{plr}$", _F, "local", "left-right percolation threshold of DFN(t)",
            "9c", _rises(), pair=True),
    Measure("f_ptb", "$f_{ptb}$", _F, "local", "top-bottom percolation threshold of DFN(t)",
            "9d", _rises(), pair=True),
    Measure("r_bc", "$r_{bc}$", "1", "local", "broken contacts / contacts at t", "9e",
            _rises(), pair=True),
    Measure("f_bc", "$f_{bc}$", _F, "local",
            "mean fn at t of the broken contacts; undefined (NaN) if none",
            "9f", _rises(), pair=True),
    Measure("v_mean", r"$\overline{v_p}$", _V, "local", "mean speed of the system particles",
            "9g", _rises()),
    Measure("v_std", "$s_{v_p}$", _V, "local", "standard deviation (ddof 0) of their speed",
            "9h", _rises()),
    Measure("Ek", "$E_k$", _E, "", "translational kinetic energy of the system particles"),
    Measure("Ep", "$E_p$", _E, "", "elastic normal energy of the system-system contacts"),
    Measure("Ek_Ep", "$E_k/E_p$", "1", "local", "Ek / Ep", "A3",
            _rises("like the local measures, rise delayed")),
    Measure("sxx", r"$\sigma_{xx}$", _S, "global", "Cauchy stress xx (tension > 0)", "A2a",
            _linear("like the other global measures")),
    Measure("sxy", r"$\sigma_{xy}$", _S, "global", "Cauchy stress xy (drawn as |sxy|)"),
    Measure("syx", r"$\sigma_{yx}$", _S, "global", "Cauchy stress yx (drawn as |syx|)"),
    Measure("syy", r"$\sigma_{yy}$", _S, "global", "Cauchy stress yy (tension > 0)", "A2d",
            _linear("like the other global measures")),
    Measure("sxy_abs", r"$|\sigma_{xy}|$", _S, "global", "|sxy|: the shear stress", "A2b",
            _linear("the shear stress (|sigma_xy| = |sigma_yx|: sigma is symmetric) grows "
                    "with the spring force, like the global measures (abstract)", +1),
            modulus_of="sxy"),
    Measure("syx_abs", r"$|\sigma_{yx}|$", _S, "global", "|syx| (equal to |sxy|)", "A2c",
            modulus_of="syx"),
)  # fmt: skip

BY_NAME = {m.name: m for m in MEASURES}
COLUMNS = tuple(m.name for m in MEASURES if not m.modulus_of)
PAIR_COLUMNS = tuple(m.name for m in MEASURES if m.pair)
MODULI = {m.name: m.modulus_of for m in MEASURES if m.modulus_of}


def _figure_order(m: Measure) -> tuple[bool, bool, int, str]:
    """Main-text figures first, then the appendix, by figure number and panel; measures
    drawn in no figure last (a stable sort keeps them in registry order)."""
    fig = m.figure
    digits = "".join(c for c in fig if c.isdigit())
    return not fig, fig.startswith("A"), int(digits or 0), fig


def precursors() -> tuple[Measure, ...]:
    """The measures the paper draws before slips (Figs. 6-9, appendix), in figure order."""
    return tuple(sorted((m for m in MEASURES if m.figure), key=_figure_order))


def figure(number: str) -> tuple[str, ...]:
    """Names of the measures drawn in the paper's figure `number` ('7', 'A2'), by panel."""
    return tuple(m.name for m in precursors() if m.figure.rstrip("abcdefgh") == number)


def group_of(name: str) -> str:
    """The measure's group ('' for unknown names and columns outside the groups)."""
    measure = BY_NAME.get(name)
    return measure.group if measure else ""


def claims(after: bool = False) -> dict[str, Claim]:
    """measure -> what the paper claims before a slip (after one, with `after`), for
    every measure with such a claim, figure order; the claim's text names the figure."""
    chosen = ((m, m.after if after else m.claim) for m in precursors())
    return {m.name: Claim(f"{c.paper} (Fig. {m.figure})", c.kind, c.direction)
            for m, c in chosen if c}  # fmt: skip


def table_columns(group: str, *, exclude=()) -> tuple[str, ...]:
    """Table columns of a group, figure order: what a model may read from a measure row."""
    chosen = (m for m in MEASURES
              if m.group == group and not m.modulus_of and m.name not in exclude)  # fmt: skip
    return tuple(m.name for m in sorted(chosen, key=_figure_order))


def markdown() -> str:
    """The registry as the Markdown table of docs/measures.md."""
    lines = ["| column | unit | group | pair | paper | meaning |", "|---|---|---|---|---|---|"]
    for m in MEASURES:
        pair = "yes" if m.pair else ""
        kind = f"{m.meaning} (added for the statistics)" if m.modulus_of else m.meaning
        fig = f"Fig. {m.figure}" if m.figure else ""
        lines.append(f"| {m.name} | {m.unit} | {m.group} | {pair} | {fig} | {kind} |")
    return "\n".join(lines)
