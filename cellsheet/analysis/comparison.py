"""The paper against cellsheet: every result of Too et al. that docs/results.md compares, as
data. Each row of the table is one ``ResultRow``: the quantity, the paper's value and where
the paper states it, the criterion (``criteria``: one object that both judges and prints the
rule) and the metric that measures it from the runs (``metrics``). ``comparison_table`` runs
every row over the conditions of runs (``ConditionRuns``) and ``write_table`` writes them as
Markdown and CSV.

The conventions every metric shares (bulk, front, windows, ensemble values) are stated in
``metrics`` and in docs/results.md. **Flag**: ``agrees`` when the ensemble value meets the
row's criterion, ``differs`` when it does not, ``n/a`` when the inputs lack the conditions the
row needs, or its runs do not cover its time windows (the detail then says "not measured"
and why).
"""

from __future__ import annotations

import csv
import warnings
from pathlib import Path

import attrs
import numpy as np

from . import metrics as M
from .conditions import ConditionRuns  # noqa: F401  (what comparison_table takes)
from .criteria import (AtLeast, AtMost, Between, Criterion, Decreasing, FrontLowest,
                       InsideWindow, Near, NotEdgeBin, SmallChange, Within)
from .metrics import REFERENCE_LENGTH, Windows, table_data
from .metrics import run_births  # noqa: F401  (rundata reads it from here)


# -- the rows --------------------------------------------------------------------------------
@attrs.frozen
class ResultRow:
    """One result of the paper: what is measured, the paper's value and its source, the
    criterion our value is judged by, the metric (``TableData`` -> ``Measured``) and how the
    value is printed."""

    key: str
    quantity: str
    paper: str  # the paper's value, as the paper states it
    source: str  # where in the paper
    criterion: Criterion
    metric: object
    fmt: str = ".2f"

    def judge(self, data) -> Row:
        """This row's line of the table from the measured conditions."""
        m = attrs.evolve(self.metric(data), windows=data.windows)
        verdict = None if m.missing or not np.isfinite(m.mean) else self.criterion(m)
        flag = "n/a" if verdict is None else ("agrees" if verdict else "differs")
        return Row(self.key, self.quantity, self.paper, self.source, str(self.criterion),
                   m.condition, m.mean, m.std, m.n, self.fmt, m.missing or m.detail, flag)


def _ref(key, criterion, quantity, paper, source, fmt=".2f", **kw):
    return ResultRow(key, quantity, paper, source, criterion, M.OnReference(key, **kw), fmt)


_DEFECTS = "Results (Fig. 5D, E text)"

ROWS: tuple[ResultRow, ...] = (
    _ref("mean_area_t0", Within(7.1, rel=0.05),
         "⟨Ā⟩ at t = 0 (µm²)", "≈ 7.1", "Results, first paragraph"),
    _ref("area_ratio", Within(5.0, rel=0.40),
         "front/bulk area ratio A(front)/A(bulk), largest over t = 20–100 hr",
         "up to ≈ 5", "Results (Fig. 2D–F text)"),
    _ref("boundary_layer", Within(0.6, abs=0.15),
         "boundary-layer start: first x where ⟨A(x)⟩ > 1.5 × bulk mean",
         "≈ 0.6 (“beyond ~60 % of the sheet length”)", "Results (Fig. 2D–F text)",
         detail=M.undefined_runs),
    _ref("hexatic_peak", Between(0.1, 0.3, widen=0.05),
         "x of the maximum of ⟨|γ6(x)|⟩", "x ≈ 0.1–0.3", "Results (Fig. 2G–I text)",
         detail=M.hexatic_profile),
    ResultRow("hexatic_drop", "fall of ⟨|γ6(x)|⟩ from its peak to the front bin",
              "decreases progressively to its minimum near the front",
              "Results (Fig. 2G–I text)", AtLeast(0.1) & FrontLowest(), M.HexaticFall()),
    _ref("steady_speed", Between(2.0, 3.0),
         "steady ⟨v̄⟩: mean over 20–100 hr (µm/hr)", "2–3 after ≈ 20 hr",
         "Results (Fig. 3D text)"),
    _ref("speed_drift", Within(1.0, rel=0.2),
         "steadiness: ⟨v̄⟩ over 80–100 hr / over 20–40 hr", "≈ 1 (steady after ≈ 20 hr)",
         "Results (Fig. 3D text)"),
    _ref("speed_peak", AtLeast(1.1, on="peak / steady"),
         "early peak of ⟨v̄⟩: max over 0–20 hr (µm/hr)",
         "rises sharply, peaks, then decays to the steady value", "Results (Fig. 3D text)",
         judged=(("peak / steady", "speed_peak_excess"),), detail=M.speed_peak_excess),
    _ref("speed_peak_time", InsideWindow("early"),
         "time of the early peak (hr)", "early (during the initial equilibration, < 20 hr)",
         "Results (Fig. 3D text)", fmt=".1f"),
    _ref("border_speed", Within(2.5, rel=0.2),
         "border speed: slope of x_b(t) for t ≥ 10 hr (µm/hr)", "≈ 2.5",
         "Results (Fig. 3E, H text)"),
    ResultRow("rd_growth", "R_d: (N_t(100) at smallest R_d − at largest) / at largest",
              "> 0: N_t grows faster for smaller R_d", "Results (Fig. 3C text)",
              Decreasing("⟨N_t(100)⟩", over="R_d"),
              M.SweepChange("R_d", "n_end", "⟨N_t(100)⟩", 0, reverse=True, ordered=True),
              ".3f"),
    ResultRow("rd_area", "R_d: relative change of bulk ⟨A⟩ (t ≥ 20 hr), largest vs smallest R_d",
              "≈ 0: R_d “does not significantly alter” ⟨A(x)⟩", "Results (Fig. 2D–F text)",
              SmallChange(0.2), M.SweepChange("R_d", "bulk_area", "bulk ⟨A⟩ (µm²)", 1),
              ".3f"),
    ResultRow("beta_speed", "β: relative change of steady ⟨v̄⟩, largest vs smallest β",
              "< 0: larger β “strongly reduces” ⟨v̄⟩", "Results (Fig. 3G text)",
              AtMost(-0.1, percent=True),
              M.SweepChange("beta", "steady_speed", "steady ⟨v̄⟩ (µm/hr)", 2), ".3f"),
    ResultRow("beta_border", "β: relative change of x_b(100 hr), largest vs smallest β",
              "≈ 0: x_b “largely insensitive to β”", "Results (Fig. 3H text)",
              SmallChange(0.1), M.SweepChange("beta", "border_end", "x_b(100) (µm)", 1),
              ".3f"),
    ResultRow("kappa0_bulk_migration",
              "κ = 0: net migration of bulk cells, steady mean v_x (A < 27.8 µm², 20–100 hr) / "
              "the full model's", "≈ 0: bulk migration “essentially abolished”",
              "Results; SI Fig. 5", AtMost(0.3), M.KappaZero("bulk_vx", detail=True), ".3f"),
    ResultRow("kappa0_area",
              "κ = 0: largest relative difference of ⟨A(x)⟩ (t ≥ 20 hr) from the full model",
              "≈ 0: profiles “closely resemble” the full model's", "Results; SI Fig. 5",
              AtMost(0.25), M.KappaZero("area_profile", kind="profile", relative=True), ".3f"),
    ResultRow("kappa0_hexatic",
              "κ = 0: largest difference of ⟨|γ6(x)|⟩ (t ≥ 20 hr) from the full model",
              "≈ 0: profiles “closely resemble” the full model's", "Results; SI Fig. 5",
              AtMost(0.1), M.KappaZero("hexatic_profile", kind="profile"), ".3f"),
    _ref("polarity_ratio", AtLeast(1.5),
         "mean |p| of peripheral / bulk cells at t = 100 hr",
         "> 1: peripheral cells clearly more polarised", "Results (Fig. 4C, D text)",
         detail=M.peripheral_cells),
    _ref("director_bulk", AtMost(0.1),
         "bulk director uniformity R = |⟨e^{2iθ}⟩| at t = 100 hr",
         "≈ 0: “near uniform angular distribution”", "Results (Fig. 4E, F text)", ".3f",
         detail=M.bulk_forward),
    _ref("director_front", AtLeast(0.05) & AtMost(30.0, on="θ̄", absolute=True, unit="°"),
         "peripheral director forward alignment ⟨cos 2θ⟩ at t = 100 hr",
         "> 0, small: “slightly peaked in the forward direction”",
         "Results (Fig. 4E, F text)", ".3f", judged=(("θ̄", "director_front_axis"),),
         detail=M.front_axis),
    _ref("defects_bulk", Within(0.10, abs=0.05),
         "defect fraction P(s ≠ 0) in the bulk (t ≥ 20 hr)", "≈ 0.10", _DEFECTS, ".3f",
         detail=M.defect_profile),
    _ref("defects_near_front", Within(0.20, abs=0.10),
         "defect fraction P(s ≠ 0) near the front, x ∈ [0.8, 0.9)", "≈ 0.20", _DEFECTS,
         ".3f"),
    _ref("defects_front", Within(0.20, abs=0.10),
         "defect fraction P(s ≠ 0) in the front bin, x ∈ [0.9, 1]", "≈ 0.20", _DEFECTS, ".3f"),
    _ref("defects_near_front_inner", Within(0.20, abs=0.10),
         "defect fraction near the front, x ∈ [0.8, 0.9), without the ghost-bordered "
         "outermost row", "≈ 0.20",
         "Results (Fig. 5D inset, which leaves the boundary rows out)", ".3f",
         detail=M.inner_defect_profile),
    _ref("defects_front_inner", Within(0.20, abs=0.10),
         "defect fraction in the front bin without the ghost-bordered outermost row",
         "≈ 0.20", "Results (Fig. 5D inset)", ".3f"),
    _ref("defect_growth", Between(1.0, 3.0, open_lo=True),
         "N± growth: number of defects at t = 100 hr / at t = 20 hr",
         "increases moderately with time", "Results (Fig. 5B, C text)"),
    _ref("speed_contrast", AtLeast(1.5),
         "peripheral / bulk mean speed, steady (20–100 hr)",
         "peripheral cells “significantly faster than bulk cells”", "Results (Fig. 3A text)",
         detail=M.bulk_migration),
    _ref("motility_contrast", Between(0.67, 1.5),
         "peripheral / bulk mean |m|, steady (20–100 hr)",
         "no clear front–bulk separation of the motility field", "Results (Fig. 3B text)"),
    ResultRow("rd_speed", "R_d: relative change of steady ⟨v̄⟩, largest vs smallest R_d",
              "≈ 0: “little effect on the mean speed”", "Results (Fig. 3D text)",
              SmallChange(0.2), M.SweepChange("R_d", "steady_speed", "steady ⟨v̄⟩ (µm/hr)", 2),
              ".3f"),
    ResultRow("rd_border", "R_d: relative change of x_b(100 hr), largest vs smallest R_d",
              "“varies only modestly across division thresholds”", "Results (Fig. 3E text)",
              SmallChange(0.2), M.SweepChange("R_d", "border_end", "x_b(100) (µm)", 1), ".3f"),
    ResultRow("beta_population", "β: relative change of N_t(100 hr), largest vs smallest β",
              "≈ 0: “little effect on population size”", "Results (Fig. 3F text)",
              SmallChange(0.1), M.SweepChange("beta", "n_end", "N_t(100)", 0), ".3f"),
    ResultRow("low_density",
              "lower initial density: front/bulk area ratio and fall of ⟨|γ6(x)|⟩",
              "“a consistent morphology trend”", "Results (first paragraph); SI",
              AtLeast(2.0, on="area ratio") & AtLeast(0.1, on="|γ6| fall"), M.LowDensity()),
    ResultRow("division_peak", "x where births per unit area over the run peak",
              "at the periphery–bulk interface", "Discussion (first limitation)",
              NotEdgeBin("the peak of the ensemble-mean rate")
              & Near("the peak of the ensemble-mean rate", "our boundary-layer start", 0.2),
              M.DivisionPeak()),
)

PAPER: dict[str, ResultRow] = {r.key: r for r in ROWS}


# -- the table -------------------------------------------------------------------------------
@attrs.frozen
class Row:
    key: str
    quantity: str
    paper: str
    source: str
    criterion: str
    condition: str  # the condition(s) the value comes from
    mean: float
    std: float  # between runs (or run pairs), ddof = 1
    n: int  # runs (or run pairs)
    unit_format: str  # how to print mean and std
    detail: str  # further numbers (e.g. the per-condition values), or why not measured
    flag: str  # "agrees", "differs", "n/a"

    @property
    def ours(self) -> str:
        if not np.isfinite(self.mean):
            return "—"
        f = self.unit_format
        s = f"{self.mean:{f}}"
        if self.n > 1 and np.isfinite(self.std):
            s += f" ± {self.std:{f}}"
        return s + f" (n = {self.n})"


def comparison_table(conds: list, windows: Windows | None = None,
                     rows: tuple = ROWS) -> tuple[list[Row], dict]:
    """Every row of ``rows`` (default: all of ``ROWS``) from the conditions ``conds``
    (``ConditionRuns``). Returns the rows and a dict describing what was used (reference and
    groups, windows)."""
    data = table_data(conds, windows)
    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        out = [row.judge(data) for row in rows]
    return out, data.info


# -- writing ---------------------------------------------------------------------------------
def _cell(text: str) -> str:
    """A Markdown table cell: | inside it (|γ6|, |p|) escaped."""
    return str(text).replace("|", "\\|")


CSV_FIELDS = ["key", "quantity", "paper", "source", "criterion", "condition", "mean", "std",
              "n", "flag", "detail"]


def write_table(rows: list[Row], info: dict, figdir) -> tuple[Path, Path]:
    """``FIGDIR/results_table.md`` and ``FIGDIR/results_table.csv``."""
    figdir = Path(figdir)
    figdir.mkdir(parents=True, exist_ok=True)
    md, csv_path = figdir / "results_table.md", figdir / "results_table.csv"
    w: Windows = info["windows"]
    scale = "" if w.length == REFERENCE_LENGTH else (
        f" These runs end at {w.length:g} hr, so every window is scaled by {w.length:g}/100.")
    lines = [
        ("| # | quantity | paper | source | cellsheet: mean ± std (n) | condition | criterion "
         "| flag |"),
        "|---|---|---|---|---|---|---|---|",
    ]
    for k, r in enumerate(rows, 1):
        ours = r.ours + (f"; {r.detail}" if r.detail else "")
        cells = [str(k), r.quantity, r.paper, r.source, ours, r.condition, r.criterion, r.flag]
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    agree = sum(r.flag == "agrees" for r in rows)
    differ = sum(r.flag == "differs" for r in rows)
    na = sum(r.flag == "n/a" for r in rows)
    head = [
        "<!-- written by `cellsheet figures` (cellsheet.analysis.comparison) -->",
        "",
        ("Mean ± standard deviation between runs (ddof = 1); n = runs, or pairs of runs with "
         "the same seed for rows that compare two conditions. Windows are those of a 100 hr "
         "run (profiles averaged over t ≥ 20 hr, steady speed 20–100 hr, early peak "
         f"0–20 hr, border fit t ≥ 10 hr).{scale} Bulk: bins with centre in x ∈ [0.1, 0.5]; "
         f"front: the last bin. Reference condition: {info.get('reference') or '—'}."),
        "",
        f"{agree} rows agree, {differ} differ, {na} not available.",
        "",
    ]
    md.write_text("\n".join(head + lines) + "\n", encoding="utf-8")
    with open(csv_path, "w", newline="", encoding="utf-8") as fh:
        wr = csv.writer(fh)
        wr.writerow(CSV_FIELDS)
        for r in rows:
            wr.writerow([r.key, r.quantity, r.paper, r.source, r.criterion, r.condition,
                         "" if not np.isfinite(r.mean) else repr(float(r.mean)),
                         "" if not np.isfinite(r.std) else repr(float(r.std)), r.n, r.flag,
                         r.detail])
    return md, csv_path


def _read_table(path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _ours_from_csv(r: dict) -> str:
    if not r["mean"]:
        return "—"
    mean = float(r["mean"])
    s = f"{mean:.3g}"
    if r["std"]:
        s += f" ± {float(r['std']):.2g}"
    return s + f" (n = {r['n']})"


def write_side_by_side(table_a, table_b, out, labels=("A", "B")) -> Path:
    """Two results tables (their CSV files) row by row: each row's value and flag under both,
    and whether the flag is the same (e.g. the same ensembles at Δt and at Δt/2)."""
    a, b = _read_table(table_a), _read_table(table_b)
    by_b = {r["key"]: r for r in b}
    la, lb = labels
    lines = [f"| # | quantity | criterion | {la} | flag | {lb} | flag | same flag |",
             "|---|---|---|---|---|---|---|---|"]
    changed = 0
    for k, r in enumerate(a, 1):
        o = by_b.get(r["key"])
        same = o is not None and o["flag"] == r["flag"]
        changed += not same
        cells = [str(k), r["quantity"], r["criterion"], _ours_from_csv(r), r["flag"],
                 _ours_from_csv(o) if o else "—", o["flag"] if o else "—",
                 "yes" if same else "**no**"]
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    agree_a = sum(r["flag"] == "agrees" for r in a)
    agree_b = sum(r["flag"] == "agrees" for r in b)
    head = ["<!-- written by `cellsheet figures --compare` (cellsheet.analysis.comparison) -->",
            "", f"{la}: {agree_a} of {len(a)} rows agree; {lb}: {agree_b} of {len(b)}; "
            f"{changed} flag{'s' * (changed != 1)} differ between the two.", ""]
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(head + lines) + "\n", encoding="utf-8")
    return out
