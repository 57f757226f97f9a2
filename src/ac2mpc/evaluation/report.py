"""Results tables, the summary report and the figures of a reproduction or evaluation."""

from __future__ import annotations

import csv
import math
import textwrap
from collections import defaultdict
from pathlib import Path

import numpy as np

from ac2mpc.agents.training import _read_curve
from ac2mpc.evaluation.runs import BASELINES, RUNS, TURN_IN_S
from ac2mpc.evaluation.simulation import (
    OFF_PATH_M,
    SHORTFALL_SPEED,
    SHORTFALL_WARNING,
    flagged_runs,
)
from ac2mpc.evaluation.statistics import (
    iqm_ci,
    iqm_difference_ci,
    mean_ci,
    paired_t_test,
    probability_of_improvement,
)
from ac2mpc.evaluation.trace import read_trace_csv
from ac2mpc.files import write_atomic
from ac2mpc.plotting import pyplot, save_figure

RESULT_COLUMNS = ["scenario", "controller", "seed", "v_rms_error_mps", "jerk_rms_mps3",
                  "max_lateral_error_m", "lateral_rms_after_m", "lateral_max_after_m",
                  "steer_rate_rms_radps", "mpc_fallbacks"]
NUMERIC = RESULT_COLUMNS[3:-1]
LABEL = {"mpc": "MPC", "offset-free-mpc": "OF-MPC", "pid": "PID", "ac": "AC",
         **{run: "AC²MPC" + {"mpc": "", "offset-free-mpc": "/OF", "pid": "/PID"}[base]
            + {"throttle": "", "both": " (both)", "steering": " (steering)"}[what]
            for run, (agent, base, what) in RUNS.items() if agent == "ac2mpc"},
         "u-ac": "u-AC", "u-ac2mpc": "u-AC²MPC", "custom": "custom"}
"""Row labels: OF-MPC is the offset-free MPC, AC²MPC/OF the compensator trained and run on it,
AC²MPC/PID on the PID; (both) / (steering): compensating the steering too / only."""

#: The paper's single runs (docs/method.md, The paper's published results): (dV_rms, jerk)
#: per scenario and controller.
PAPER = {
    "1A": {"mpc": (2.452, 2.835), "ac": (1.801, 4.593), "ac2mpc": (1.757, 1.014),
           "u-ac": (4.948, 0.47), "u-ac2mpc": (2.019, 1.04)},
    "1B": {"mpc": (2.140, 3.093), "ac": (1.862, 1.273), "ac2mpc": (1.720, 1.098),
           "u-ac": (3.314, 0.47), "u-ac2mpc": (1.666, 0.86)},
    "2A": {"mpc": (3.020, 2.996), "ac": (2.268, 3.947), "ac2mpc": (2.247, 1.218)},
    "2B": {"mpc": (2.497, 3.049), "ac": (2.004, 2.470), "ac2mpc": (1.988, 1.101)},
    "3A": {"mpc": (2.492, 2.918), "ac": (2.198, 4.662), "ac2mpc": (2.157, 1.285)},
    "3B": {"mpc": (1.998, 3.099), "ac": (1.901, 2.546), "ac2mpc": (1.933, 1.120)},
}


def write_results(rows: list[dict], path: Path) -> None:
    def write(fh) -> None:
        w = csv.writer(fh)
        w.writerow(RESULT_COLUMNS)
        for r in sorted(rows, key=lambda r: (r["scenario"], r["controller"], r["seed"])):
            w.writerow([r["scenario"], r["controller"], r["seed"],
                        *(f"{r[c]:.6g}" if r.get(c) is not None else "nan"
                          for c in NUMERIC), r["mpc_fallbacks"]])

    write_atomic(path, write)


def _by_cell(rows: list[dict], metric: str) -> dict[tuple[str, str], dict[int, float]]:
    cells: dict[tuple[str, str], dict[int, float]] = defaultdict(dict)
    for r in rows:
        cells[(r["scenario"], r["controller"])][r["seed"]] = r.get(metric)
    return cells


def _fmt(m: float, h: float) -> str:
    if math.isnan(m):
        return "—"
    # identical values (deterministic controllers) give a rounding-level width: no interval
    return f"{m:.3f}" if math.isnan(h) or h < 1e-9 else f"{m:.3f} ± {h:.3f}"


def metric_table(rows: list[dict], metric: str, controllers: list[str],
                 scenarios: list[str], paper_index: int | None) -> str:
    cells = _by_cell(rows, metric)
    head = "| scenario | " + " | ".join(LABEL[c] for c in controllers)
    sep = "|---|" + "---|" * len(controllers)
    if paper_index is not None:
        head += " | paper MPC / AC / AC²MPC"
        sep += "---|"
    lines = [head + " |", sep]
    for sc in scenarios:
        stats = {c: mean_ci(list(cells[(sc, c)].values())) for c in controllers}
        valid = {c: s[0] for c, s in stats.items() if not math.isnan(s[0])}
        best = min(valid, key=valid.get) if valid else None
        parts = []
        for c in controllers:
            text = _fmt(*stats[c])
            parts.append(f"**{text}**" if c == best else text)
        line = f"| {sc} | " + " | ".join(parts)
        if paper_index is not None:
            p = PAPER.get(sc, {})
            line += " | " + " / ".join(f"{p[c][paper_index]:.3f}" if c in p else "—"
                                       for c in ("mpc", "ac", "ac2mpc"))
        lines.append(line + " |")
    return "\n".join(lines)


def _runs(cells, sc: str, c: str) -> list[float]:
    return [v for _, v in sorted(cells.get((sc, c), {}).items()) if v is not None]


def _interval(point: float, lo: float, hi: float, digits: int = 3) -> str:
    if math.isnan(lo):
        return f"{point:.{digits}f}"
    return f"{point:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def iqm_table(rows: list[dict], metric: str, controllers: list[str],
              scenarios: list[str], aggregate: bool = True) -> tuple[str, dict]:
    """IQM over seeds with its 95% bootstrap CI per scenario and over all scenarios
    (stratified; ``aggregate`` False: no such row); **bold**: lowest IQM per row. Returns
    (markdown, {(scenario or 'all', controller): (iqm, low, high)})."""
    cells = _by_cell(rows, metric)
    present = [c for c in controllers if all(_runs(cells, sc, c) for sc in scenarios)]
    data: dict[tuple[str, str], tuple[float, float, float]] = {}
    if not present:  # e.g. lateral metrics of runs too short to reach the turn-in
        return "(no runs with this metric)", data
    lines = ["| scenario | " + " | ".join(LABEL[c] for c in present) + " |",
             "|---|" + "---|" * len(present)]
    for sc in [*scenarios, "all"] if aggregate else scenarios:
        tasks = scenarios if sc == "all" else [sc]
        for c in present:
            data[(sc, c)] = iqm_ci([_runs(cells, t, c) for t in tasks])
        best = min(present, key=lambda c: data[(sc, c)][0])
        parts = [(f"**{_interval(*data[(sc, c)])}**" if c == best
                  else _interval(*data[(sc, c)])) for c in present]
        name = f"all {len(scenarios)} (stratified)" if sc == "all" else sc
        lines.append(f"| {name} | " + " | ".join(parts) + " |")
    return "\n".join(lines), data


def improvement_table(rows: list[dict], metric: str, ours: str, others: list[str],
                      scenarios: list[str], aggregate: bool = True) -> tuple[str, dict]:
    """For each other controller X: IQM(ours) - IQM(X) with its 95% CI and the probability
    of improvement P(ours < X) with its CI, per scenario and over all scenarios
    (``aggregate`` False: per scenario only). Returns
    (markdown, {(scenario or 'all', X): {'difference': (d, lo, hi), 'probability': (p, lo,
    hi)}})."""
    cells = _by_cell(rows, metric)
    others = [x for x in others if all(_runs(cells, sc, x) for sc in scenarios)]
    head = " | ".join(f"{LABEL[ours]} − {LABEL[x]} | P({LABEL[ours]} < {LABEL[x]})"
                      for x in others)
    lines = [f"| scenario | {head} |", "|---|" + "---|---|" * len(others)]
    data: dict[tuple[str, str], dict] = {}
    for sc in [*scenarios, "all"] if aggregate else scenarios:
        tasks = scenarios if sc == "all" else [sc]
        mine = [_runs(cells, t, ours) for t in tasks]
        parts = []
        for x in others:
            theirs = [_runs(cells, t, x) for t in tasks]
            d = iqm_difference_ci(mine, theirs)
            pr = probability_of_improvement(mine, theirs)
            data[(sc, x)] = {"difference": d, "probability": pr}
            parts += [_difference(d), _interval(*pr, digits=2)]
        name = f"all {len(scenarios)}" if sc == "all" else sc
        lines.append(f"| {name} | " + " | ".join(parts) + " |")
    return "\n".join(lines), data


def significance(rows: list[dict], scenarios: list[str]) -> tuple[str, list[dict]]:
    """Paired (by seed) t-tests of AC2MPC's dV_rms against MPC and against AC."""
    cells = _by_cell(rows, "v_rms_error_mps")
    lines = ["| scenario | AC²MPC − MPC [m/s] | p | AC²MPC − AC [m/s] | p |",
             "|---|---|---|---|---|"]
    findings = []
    for sc in scenarios:
        ours = cells.get((sc, "ac2mpc"), {})
        seeds = sorted(ours)
        out = {"scenario": sc}
        parts = []
        for other in ("mpc", "ac"):
            theirs = cells.get((sc, other), {})
            common = [s for s in seeds if s in theirs and ours[s] is not None
                      and theirs[s] is not None]
            d, p = paired_t_test([ours[s] for s in common], [theirs[s] for s in common])
            out[other] = (d, p)
            if math.isnan(d):
                parts.append("— | —")
            else:  # one pair: a difference, no test
                parts.append(f"{d:+.3f} | " + ("—" if math.isnan(p) else f"{p:.3g}"))
        lines.append(f"| {sc} | " + " | ".join(parts) + " |")
        findings.append(out)
    return "\n".join(lines), findings


def lowest_text(values: dict[str, float], digits: int = 3) -> str:
    """'PID (0.339)', or 'tied: MPC, PID (0.339)' where several rows share the lowest value
    exactly; where the next one differs only beyond ``digits`` decimals, as many more (up
    to 6) as tell them apart ('PID (0.3429)' against OF-MPC's 0.3433), as the table's bold
    does."""
    low = min(values.values())
    tied = [c for c, v in values.items() if v == low]
    names = ", ".join(LABEL[c] for c in tied)
    if len(tied) > 1:
        return f"tied: {names} ({low:.{digits}f})"
    rest = [v for v in values.values() if v != low]
    if rest:
        second = min(rest)
        while digits < 6 and f"{low:.{digits}f}" == f"{second:.{digits}f}":
            digits += 1
    return f"{names} ({low:.{digits}f})"


def _p_text(p: float) -> str:
    """A paired test's p-value as the findings give it (none with one seed: NaN)."""
    return "no test with one seed" if math.isnan(p) else f"p = {p:.2g}"


def findings_text(rows: list[dict], scenarios: list[str], tests: list[dict]) -> list[str]:
    """Plain statements of what the table shows, whatever it shows."""
    cells_v = _by_cell(rows, "v_rms_error_mps")
    cells_j = _by_cell(rows, "jerk_rms_mps3")
    out = []
    for sc, t in zip(scenarios, tests, strict=True):
        # every row of the scenario, the rows not in the paper too
        means = {c: float(np.mean(_runs(cells_v, sc, c))) for (t, c) in cells_v
                 if t == sc and _runs(cells_v, sc, c)}
        d_mpc, p_mpc = t["mpc"]
        d_ac, p_ac = t["ac"]
        rel = 100.0 * d_mpc / means["mpc"] if "mpc" in means else math.nan
        judged = ("" if math.isnan(p_mpc) else
                  f", {'significant' if p_mpc < 0.05 else 'not significant'} at 5%")
        s = (f"{sc}: lowest mean tracking error {lowest_text(means)} m/s. AC²MPC vs "
             f"MPC {rel:+.0f}% ({_p_text(p_mpc)}{judged}); vs AC "
             f"{d_ac:+.3f} m/s ({_p_text(p_ac)}).")
        jerk = {c: _runs(cells_j, sc, c) for c in ("ac", "ac2mpc")}
        if jerk["ac"] and jerk["ac2mpc"]:
            ratio = np.mean(jerk["ac2mpc"]) / np.mean(jerk["ac"])
            s += f" AC²MPC's jerk is {ratio:.2f} of AC's."
        out.append(s)
    return out


#: The paper's AC2MPC against its MPC, per scenario: -3% (3B) to -28%.
PAPER_CHANGE = {sc: 100 * (v["ac2mpc"][0] / v["mpc"][0] - 1) for sc, v in PAPER.items()}


def _ci_count(imp: dict, scenarios: list[str], other: str, below: bool) -> int | str:
    """Scenarios whose CI of the IQM difference lies wholly below 0 (``below``) or above
    it; '—' where one of them has no CI (a single run of a controller there)."""
    cis = [imp[(sc, other)]["difference"] for sc in scenarios if (sc, other) in imp]
    if any(math.isnan(d[1]) for d in cis):
        return "—"
    return sum(1 for d in cis if (d[2] < 0 if below else d[1] > 0))


def _difference(d: tuple[float, float, float]) -> str:
    """'+0.012 [+0.004, +0.020]', or '+0.012' without a CI; a difference and interval all
    below 0.0005 in size but not 0 in 5 decimals ('+0.00006 [+0.00004, +0.00008]', which
    3 decimals print as '+0.000 [+0.000, +0.000]' however far the CI lies from 0)."""
    finite = [abs(x) for x in d if not math.isnan(x)]
    # any value that 3 decimals would print as +-0.000 although it is not 0
    digits = 5 if any(0.0 < x < 5e-4 for x in finite) else 3
    if math.isnan(d[1]):
        return f"{d[0]:+.{digits}f}"
    return f"{d[0]:+.{digits}f} [{d[1]:+.{digits}f}, {d[2]:+.{digits}f}]"


def claims_text(scenarios: list[str], iqm_v: dict, imp_v: dict, iqm_j: dict, imp_j: dict,
                efficiency: list[dict], resolution: int | None = None) -> list[str]:
    """The paper's claims (docs/method.md, The paper's published results), each checked
    against these results on the statistics of :func:`iqm_table` and
    :func:`improvement_table` (whatever they show). ``resolution``: the training steps
    between two points of a training curve where every environment ends an episode."""
    n = len(scenarios)

    def below(imp: dict, other: str) -> int | str:
        """Scenarios where the CI of IQM(AC2MPC) - IQM(other) lies wholly below 0; '—'
        where a scenario has no CI (a single run)."""
        return _ci_count(imp, scenarios, other, below=True)

    def p_all(imp: dict, other: str) -> str:
        return (_interval(*imp[("all", other)]["probability"], digits=2)
                if ("all", other) in imp else "—")

    def lowest(data: dict, among: tuple[str, ...], who: str) -> int:
        return sum(1 for sc in scenarios
                   if all((sc, c) in data for c in among)
                   and min(among, key=lambda c: data[(sc, c)][0]) == who)

    missing = [LABEL[c] for c in ("mpc", "ac", "ac2mpc")
               if not all((sc, c) in iqm_v and (sc, c) in iqm_j for sc in scenarios)]
    if missing:  # a partial results table (a reproduction always has them all)
        return [f"Not every scenario has runs of {', '.join(missing)}: the paper's claims are "
                "not checked."]
    change = [100 * (iqm_v[(sc, "ac2mpc")][0] / iqm_v[(sc, "mpc")][0] - 1) for sc in scenarios]
    paper = [PAPER_CHANGE[sc] for sc in scenarios if sc in PAPER_CHANGE]
    out = [
        f"Lowest IQM tracking error of MPC, AC and AC²MPC: AC²MPC in "
        f"{lowest(iqm_v, ('mpc', 'ac', 'ac2mpc'), 'ac2mpc')} of {n} scenarios (paper: almost "
        "all).",
        f"AC²MPC's IQM error against MPC's: {min(change):+.0f}% to {max(change):+.0f}% "
        f"(paper: {max(paper):+.0f}% to {min(paper):+.0f}%); the 95% CI of the difference "
        f"lies below 0 in {below(imp_v, 'mpc')} of {n}; over all scenarios P(AC²MPC < MPC) = "
        f"{p_all(imp_v, 'mpc')}.",
        f"Against AC: CI below 0 in {below(imp_v, 'ac')} of {n}, P(AC²MPC < AC) = "
        f"{p_all(imp_v, 'ac')}. Against PID (not in the paper): CI below 0 in "
        f"{below(imp_v, 'pid')} of {n}, P(AC²MPC < PID) = {p_all(imp_v, 'pid')}.",
        f"Jerk: AC²MPC's IQM below MPC's in "
        f"{sum(1 for sc in scenarios if iqm_j[(sc, 'ac2mpc')][0] < iqm_j[(sc, 'mpc')][0])} of "
        f"{n} scenarios (CI below 0 in {below(imp_j, 'mpc')}) and below AC's in "
        f"{sum(1 for sc in scenarios if iqm_j[(sc, 'ac2mpc')][0] < iqm_j[(sc, 'ac')][0])} of "
        f"{n} (CI below 0 in {below(imp_j, 'ac')}); paper: about half of AC's or less.",
    ]
    if all((sc, "u-ac2mpc") in iqm_v for sc in scenarios):
        under = sum(1 for sc in scenarios
                    if iqm_v[(sc, "u-ac2mpc")][0] < iqm_v[(sc, "mpc")][0])
        out.append(f"Under-trained (2,000 steps) AC²MPC: IQM below MPC's in {under} of {n} "
                   "scenarios (paper: it beats MPC even under-trained).")
    # a run with fewer episodes than the moving window is not judged (it has no window mean)
    eff = {a: [e for e in efficiency if e["agent"] == a and e.get("best_reward", 0.0) is not None]
           for a in ("ac", "ac2mpc")}
    if eff["ac"] and eff["ac2mpc"]:
        def median(a: str, key: str) -> tuple[float, int]:
            v = [e[key] for e in eff[a] if not math.isnan(e[key])]
            return (float(np.median(v)) if v else math.nan), len(v)

        def steps(x: float) -> str:
            return "never" if math.isnan(x) else f"{x:.0f}"  # no run got there

        (c90, _), (a90, _) = median("ac2mpc", "steps_to_90"), median("ac", "steps_to_90")
        (cm, kc), (am, ka) = median("ac2mpc", "steps_to_mpc"), median("ac", "steps_to_mpc")
        out.append(
            f"Data efficiency, median over the runs that got there: steps until the training "
            f"speed error falls below the MPC's on the training references: AC²MPC "
            f"{steps(cm)} (reached in {kc} of {len(eff['ac2mpc'])} runs), AC {steps(am)} ({ka} "
            f"of {len(eff['ac'])}); steps to 90% of each run's own final reward: AC²MPC "
            f"{steps(c90)}, AC {steps(a90)} (paper: under 5,000 against about 20,000). "
            + (f"Both are counted where training episodes end, all environments together: "
               f"every {resolution} steps." if resolution else ""))
    rows_all = tuple(dict.fromkeys(c for (sc, c) in iqm_v if sc != "all"
                                   and all((t, c) in iqm_v for t in scenarios)))
    wins = {c: lowest(iqm_v, rows_all, c) for c in rows_all}
    out.append("Lowest IQM tracking error of every row of the table (PID and the offset-free "
               "rows are not in the paper): "
               + ", ".join(f"{LABEL[c]} in {k} of {n} scenarios"
                           for c, k in sorted(wins.items(), key=lambda x: -x[1]) if k)
               + ".")
    return out


def base_claims_text(scenarios: list[str], iqm_v: dict, imp_of: dict,
                     imp_ofb: dict) -> list[str]:
    """What learning adds on a better base: the offset-free MPC against MPC and PID, and the
    compensator on it (AC2MPC/OF) against it, against PID and against AC2MPC on the MPC."""
    n = len(scenarios)
    if not all((sc, "offset-free-mpc") in iqm_v for sc in scenarios):
        return []
    out = []
    for other in ("mpc", "pid"):
        k = sum(1 for sc in scenarios if (sc, other) in iqm_v
                and iqm_v[(sc, "offset-free-mpc")][0] < iqm_v[(sc, other)][0])
        out.append(f"Offset-free MPC (not in the paper) below {LABEL[other]}'s tracking error "
                   f"in {k} of {n} scenarios.")
    if not all((sc, "ac2mpc-of") in iqm_v for sc in scenarios):
        return out
    for other in ("offset-free-mpc", "pid", "ac2mpc"):
        if ("all", other) not in imp_of:
            continue
        below = _ci_count(imp_of, scenarios, other, below=True)
        above = _ci_count(imp_of, scenarios, other, below=False)
        per = ", ".join(f"{sc} {imp_of[(sc, other)]['probability'][0]:.2f}" for sc in scenarios)
        d = imp_of[("all", other)]["difference"]
        out.append(
            f"The compensator on the offset-free MPC (AC²MPC/OF) against {LABEL[other]}: IQM "
            f"difference CI below 0 in {below} of {n} scenarios, above 0 in {above}; "
            f"P(AC²MPC/OF < {LABEL[other]}) per scenario {per}; over all "
            f"{_interval(*imp_of[('all', other)]['probability'], digits=2)}, IQM difference "
            f"{_difference(d)} m/s.")
    return out


LATERAL_ROWS = ["mpc", "offset-free-mpc", "pid", "ac", "ac2mpc", "ac2mpc-of", "ac2mpc-both"]


def lateral_section(rows: list[dict], scenarios: list[str], harder: list[str]) -> list[str]:
    """Lateral tracking of every row: RMS and peak lateral error after the turn-in and the
    steering-rate RMS, per scenario and over the six (IQM [CI]); lateral compensation
    (AC2MPC (both)) against the MPC and AC2MPC (throttle); the harder lateral case."""
    lat, lat_d = iqm_table(rows, "lateral_rms_after_m", LATERAL_ROWS, scenarios)
    peak, _ = iqm_table(rows, "lateral_max_after_m", LATERAL_ROWS, scenarios)
    rate, rate_d = iqm_table(rows, "steer_rate_rms_radps", LATERAL_ROWS, scenarios)
    out = ["## Lateral tracking", "",
           "After the turn-in (from 10 s on): RMS and peak lateral error to the path; the "
           "steering-rate command's RMS over the run. IQM over seeds [95% CI].", "",
           "### Lateral RMS error after the turn-in [m]", "", lat, "",
           "### Peak lateral error after the turn-in [m]", "", peak, "",
           "### Steering-rate RMS [rad/s]", "", rate, ""]
    _, v_d = iqm_table(rows, "v_rms_error_mps", LATERAL_ROWS, scenarios)
    if all((sc, "ac2mpc-both") in lat_d and (sc, "mpc") in lat_d for sc in scenarios):
        half = sum(1 for sc in scenarios
                   if lat_d[(sc, "ac2mpc-both")][0] <= 0.5 * lat_d[(sc, "mpc")][0])
        speed = [v_d[(sc, "ac2mpc-both")][0] / v_d[(sc, "ac2mpc")][0] for sc in scenarios]
        steer = [rate_d[(sc, "ac2mpc-both")][0] / rate_d[(sc, "mpc")][0] for sc in scenarios]
        imp, _ = improvement_table(rows, "lateral_rms_after_m", "ac2mpc-both",
                                   ["mpc", "ac2mpc", "offset-free-mpc"], scenarios)
        out += [f"- AC²MPC (both): lateral RMS at most half the MPC's in {half} of "
                f"{len(scenarios)} scenarios; its δV_rms {min(speed):.2f}-{max(speed):.2f}× "
                f"AC²MPC (throttle)'s; its steering-rate RMS {min(steer):.2f}-{max(steer):.2f}× "
                "the MPC's.", "",
                "### AC²MPC (both) against the others on lateral RMS", "", imp, ""]
    if harder:
        hl, _ = iqm_table(rows, "lateral_rms_after_m", LATERAL_ROWS, harder)
        hp, _ = iqm_table(rows, "lateral_max_after_m", LATERAL_ROWS, harder)
        hv, _ = iqm_table(rows, "v_rms_error_mps", LATERAL_ROWS, harder)
        out += ["### The harder lateral case (5A: terrain-3, the tight S-curve, 4.5 m/s)", "",
                "Lateral RMS [m]:", "", hl, "", "Peak lateral error [m] (the training "
                "environments end an episode at 10 m):", "", hp, "", "δV_rms [m/s]:", "", hv,
                ""]
    return out


def evaluation_summary(rows: list[dict], controllers: list[str], title: str,
                       seconds: float) -> str:
    """The ``summary.md`` of ``ac2mpc evaluate`` (scenario ``custom``): per controller the
    mean ± 95% t-interval and the IQM [95% bootstrap CI] over its seeds of the speed error,
    the jerk and the lateral tracking; each learned row against each classical one present
    (IQM difference and probability of improvement, as in the reproduction's report); and
    the runs whose speed error measures the vehicle rather than the controller."""
    sc = ["custom"]
    seeds = {c: sorted(r["seed"] for r in rows if r["controller"] == c) for c in controllers}
    learned = [c for c in controllers if c not in BASELINES]
    lines = [f"# {title}", "", f"{seconds:g} s from rest. Classical rows are deterministic "
             "(one run); learned rows are one run per training seed (" + "; ".join(
                 f"{LABEL[c]}: {_seed_text(seeds[c])}" for c in learned) + ")."
             if learned else f"{seconds:g} s from rest; every row is deterministic (one run).",
             ""]

    def section(heading: str, metric: str) -> list[str]:
        iqm, _ = iqm_table(rows, metric, controllers, sc, aggregate=False)
        return [f"## {heading}", "", "Mean ± 95% t-interval over seeds:", "",
                metric_table(rows, metric, controllers, sc, None), "",
                "IQM [95% bootstrap CI] over seeds:", "", iqm, ""]

    lines += section("δV_rms [m/s]", "v_rms_error_mps")
    lines += section("RMS jerk [m/s³]", "jerk_rms_mps3")
    lines += section("Peak lateral error over the run [m]", "max_lateral_error_m")
    if seconds > TURN_IN_S:
        lines += section(f"Lateral RMS error from {TURN_IN_S:g} s on [m]",
                         "lateral_rms_after_m")
    else:
        lines += [f"(No lateral RMS from {TURN_IN_S:g} s on: the runs are {seconds:g} s.)", ""]
    lines += section("Steering-rate RMS [rad/s]", "steer_rate_rms_radps")
    classical = [c for c in controllers if c in BASELINES]
    if learned and classical:
        lines += ["## Learned rows against the classical ones", "",
                  "IQM difference [95% CI] (below 0: the learned row is lower) and the "
                  "probability of improvement P(X < Y) [95% CI] over runs.", ""]
        compared = [("v_rms_error_mps", "δV_rms [m/s]"), ("jerk_rms_mps3", "RMS jerk [m/s³]")]
        if seconds > TURN_IN_S:
            compared.append(("lateral_rms_after_m", f"lateral RMS from {TURN_IN_S:g} s on [m]"))
        for metric, name in compared:
            for c in learned:
                # a deterministic row's one run stands for each seed (as in the
                # reproduction), so that the bootstrap resamples the learned row's runs
                mine = [r for r in rows if r["controller"] == c]
                if any(r.get(metric) is None for r in mine):  # e.g. runs of an old version
                    continue
                paired = mine + [{**r, "seed": s} for r in rows if r["controller"] in classical
                                 for s in seeds[c]]
                table, _ = improvement_table(paired, metric, c, classical, sc,
                                             aggregate=False)
                lines += [f"### {LABEL[c]}, {name}", "", table, ""]
    short, off = flagged_runs(rows, seconds, LABEL.__getitem__)
    if short or off:
        lines += ["## Warnings", ""]
    if short:
        lines += [f"- {len(short)} of {len(rows)} runs spent more than "
                  f"{100 * SHORTFALL_WARNING:.0f}% of the time at full throttle "
                  f"{SHORTFALL_SPEED:g} m/s or more below the reference: {', '.join(short)}. "
                  "The vehicle cannot go that fast there, so their speed errors measure the "
                  "vehicle, not the controllers."]
    if off:
        lines += [f"- {len(off)} of {len(rows)} runs left the path (largest lateral error "
                  f"above {OFF_PATH_M:g} m): {', '.join(off)}. Their speed errors are not "
                  "those of following it, whatever the tables above rank."]
    return "\n".join(lines) + "\n"


def _seed_text(seeds: list[int]) -> str:
    if len(seeds) == 1:
        return f"seed {seeds[0]}"
    if seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{len(seeds)} seeds, {seeds[0]}-{seeds[-1]}"
    return f"{len(seeds)} seeds, " + ", ".join(map(str, seeds))


def _run_seed(path: Path) -> int:
    """The seed of a run file ``{controller}_seed{N}.csv``."""
    return int(path.stem.rsplit("_seed", 1)[1])


def _seed_files(run_dir: Path, scenario: str, controller: str) -> list[Path]:
    """One controller's run files in one scenario, in seed order (as numbers: 400 before
    1000)."""
    return sorted((run_dir / scenario).glob(f"{controller}_seed*.csv"), key=_run_seed)


def path_series(run_dir: Path, scenario: str,
                controllers: list[str]) -> dict[str, dict[str, np.ndarray | int]]:
    """What :func:`plot_paths` draws for one scenario: per controller with a run, its first
    seed's (the lowest, whatever the seed set: ``reproduce --first-seed``) seed, driven x-y
    path, distance travelled and lateral error."""
    series: dict[str, dict[str, np.ndarray | int]] = {}
    for c in controllers:
        files = _seed_files(run_dir, scenario, c)
        if not files:
            continue
        first = files[0]
        tr = read_trace_csv(first)
        series[c] = {"seed": _run_seed(first), "x": tr["x_m"], "y": tr["y_m"],
                     "distance": _distance_travelled(tr), "lateral": tr["lateral_error_m"]}
    return series


def plot_paths(run_dir: Path, scenarios: list[str], controllers: list[str], out: Path,
               name: str, title: str) -> Path:
    """The paths driven (x-y) and the lateral error against the distance travelled, the
    first seed of each controller (:func:`path_series`), per scenario."""
    plt = pyplot()
    fig, axes = plt.subplots(2, len(scenarios), figsize=(7 * len(scenarios), 7),
                             squeeze=False)
    for j, sc in enumerate(scenarios):
        for c, d in path_series(run_dir, sc, controllers).items():
            axes[0, j].plot(d["x"], d["y"], color=COLOURS[c], lw=1,
                            label=f"{LABEL[c]} (seed {d['seed']})")
            axes[1, j].plot(d["distance"], d["lateral"], color=COLOURS[c], lw=1)
        axes[0, j].set_title(f"scenario {sc}")
        axes[0, j].set_xlabel("x [m]")
        axes[0, j].set_ylabel("y [m]")
        axes[1, j].set_xlabel("distance travelled [m]")
        axes[1, j].set_ylabel("lateral error [m]")
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
        axes[0, j].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, out / f"{name}.png")


def _seed_traces(run_dir: Path, scenario: str, controller: str) -> list[dict[str, np.ndarray]]:
    """Every seed's trace of one controller in one scenario, in seed order."""
    return [read_trace_csv(p) for p in _seed_files(run_dir, scenario, controller)]


def _distance_travelled(trace: dict[str, np.ndarray]) -> np.ndarray:
    """[m] The distance along the driven x-y path at each sample of a trace."""
    return np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(trace["x_m"]),
                                                     np.diff(trace["y_m"])))])


def _grid(traces: list[dict[str, np.ndarray]], column: str):
    t = traces[0]["t_s"]
    values = np.array([np.interp(t, tr["t_s"], tr[column]) for tr in traces])
    return t, values


def scenario_series(run_dir: Path, scenario: str,
                    controllers: list[str]) -> dict[str, dict[str, np.ndarray]]:
    """What :func:`plot_scenarios` draws for one scenario: per controller, on the time grid
    of its first seed's trace, its speed, command and *its own* reference speed (seeds x
    time). The speed profiles are position-based, so each controller (and each seed) was
    asked for the speed at the distance it had reached: one reference drawn for all would be
    wrong for every controller but one."""
    out = {}
    for c in controllers:
        traces = _seed_traces(run_dir, scenario, c)
        if not traces:
            continue
        t, speed = _grid(traces, "speed_mps")
        out[c] = {"t": t, "speed": speed, "command": _grid(traces, "command")[1],
                  "reference": _grid(traces, "v_ref_mps")[1]}
    return out


COLOURS = {"mpc": "tab:blue", "offset-free-mpc": "tab:cyan", "pid": "tab:gray",
           "ac": "tab:orange", "ac2mpc": "tab:green", "ac2mpc-of": "tab:purple",
           "ac2mpc-pid": "tab:brown", "ac2mpc-both": "tab:pink",
           "ac2mpc-steering": "tab:pink", "u-ac": "tab:red", "u-ac2mpc": "tab:olive",
           "ac2mpc-of-both": "indigo", "ac2mpc-of-steering": "indigo",
           "ac2mpc-pid-both": "sienna", "ac2mpc-pid-steering": "sienna", "custom": "black"}


def course_series(run_dir: Path, scenario: str, controllers: list[str],
                  step: float = 0.5) -> dict[str, dict[str, np.ndarray]]:
    """What :func:`plot_course` draws: per controller, on a grid of distance travelled
    (``step`` apart, up to the shortest run), speed, command, its own reference and the
    ground height (seeds x distance)."""
    out = {}
    for c in controllers:
        traces = _seed_traces(run_dir, scenario, c)
        if not traces:
            continue
        dists = [_distance_travelled(tr) for tr in traces]
        top = min(d[-1] for d in dists)
        grid = np.arange(0.0, top, step)

        def on_grid(column: str, dists=dists, traces=traces, grid=grid) -> np.ndarray:
            return np.array([np.interp(grid, d, tr[column])
                             for d, tr in zip(dists, traces, strict=True)])

        out[c] = {"distance": grid, "speed": on_grid("speed_mps"),
                  "command": on_grid("command"), "reference": on_grid("v_ref_mps"),
                  "height": on_grid("ground_height_m")}
    return out


def plot_course(run_dir: Path, scenarios: list[str], controllers: list[str], out: Path,
                name: str, title: str) -> Path:
    """Speed (each controller against its own reference, dashed), command and the ground's
    height against the distance travelled, per course scenario (means over seeds)."""
    plt = pyplot()
    fig, axes = plt.subplots(3, len(scenarios), figsize=(6 * len(scenarios), 9), sharex=True,
                             squeeze=False, gridspec_kw={"height_ratios": [3, 2, 1]})
    for j, sc in enumerate(scenarios):
        series = course_series(run_dir, sc, controllers)
        for c, d in series.items():
            axes[0, j].plot(d["distance"], d["reference"].mean(axis=0), "--", color=COLOURS[c],
                            lw=1)
            axes[0, j].plot(d["distance"], d["speed"].mean(axis=0), color=COLOURS[c], lw=1.2,
                            label=LABEL[c])
            axes[1, j].plot(d["distance"], d["command"].mean(axis=0), color=COLOURS[c], lw=1)
        if series:
            d = next(iter(series.values()))
            axes[2, j].fill_between(d["distance"], d["height"][0], d["height"][0].min() - 0.5,
                                    color="tab:brown", alpha=0.4)
        axes[0, j].set_title(f"scenario {sc}")
        axes[0, j].set_ylabel("speed [m/s]")
        axes[1, j].set_ylabel("command [-]")
        axes[2, j].set_ylabel("ground height [m]")
        axes[2, j].set_xlabel("distance travelled [m]")
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
        axes[0, j].legend(loc="lower right", fontsize=7, ncol=2)
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, out / f"{name}.png")


def plot_scenarios(run_dir: Path, scenarios: list[str], controllers: list[str],
                   out: Path, name: str, title: str) -> Path:
    """Speed tracking (top, each controller against its own reference, dashed) and control
    effort (bottom) per scenario; lines are means over seeds, bands min-max."""
    colours = COLOURS
    plt = pyplot()
    fig, axes = plt.subplots(2, len(scenarios), figsize=(6 * len(scenarios), 7), sharex=True,
                             squeeze=False)
    for j, sc in enumerate(scenarios):
        for c, series in scenario_series(run_dir, sc, controllers).items():
            t = series["t"]
            axes[0, j].plot(t, series["reference"].mean(axis=0), "--", color=colours[c], lw=1,
                            label=f"{LABEL[c]} reference")
            for row, values in ((0, series["speed"]), (1, series["command"])):
                ax = axes[row, j]
                ax.plot(t, values.mean(axis=0), color=colours[c], lw=1.2, label=LABEL[c])
                if len(values) > 1:
                    ax.fill_between(t, values.min(axis=0), values.max(axis=0),
                                    color=colours[c], alpha=0.2)
        axes[0, j].set_title(f"scenario {sc}")
        axes[0, j].set_ylabel("speed [m/s]")
        axes[1, j].set_ylabel("throttle/brake command [-]")
        axes[1, j].set_xlabel("time [s]")
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
        axes[0, j].legend(loc="lower right", fontsize=7, ncol=2)
    # wrapped to the figure's width (one scenario's figure clipped it)
    fig.suptitle(textwrap.fill(title + " (lines: mean over seeds; bands: min-max; dashed: each "
                               "controller's own position-based reference, the mean over its "
                               "seeds)", width=75 * len(scenarios)), fontsize=10)
    fig.tight_layout()
    return save_figure(fig, out / f"{name}.png")


def plot_training(train_dir: Path, out: Path, bin_steps: int = 1000) -> Path:
    """Episode reward against training steps, mean over seeds with a min-max band (7a);
    bins of ``bin_steps`` that no seed finished an episode in are left out (with several
    environments per rollout, episodes end in groups)."""
    fig, ax = pyplot().subplots(figsize=(8, 4.5))
    for agent, colour in (("ac", "tab:orange"), ("ac2mpc", "tab:green")):
        curves = [np.array(_read_curve(p / "training_curve.csv"))
                  for p in sorted(train_dir.glob(f"{agent}_seed*"))]
        curves = [c for c in curves if len(c)]
        if not curves:
            continue
        top = min(c[-1, 1] for c in curves)
        edges = np.arange(0, top + bin_steps, bin_steps)
        binned = []
        for c in curves:
            idx = np.digitize(c[:, 1], edges)
            binned.append([c[idx == k, 2].mean() if np.any(idx == k) else np.nan
                           for k in range(1, len(edges))])
        b = np.array(binned)
        mid = 0.5 * (edges[1:] + edges[:-1])
        some = ~np.all(np.isnan(b), axis=0)
        b, mid = b[:, some], mid[some]
        ax.plot(mid, np.nanmean(b, axis=0), color=colour, label=LABEL[agent])
        ax.fill_between(mid, np.nanmin(b, axis=0), np.nanmax(b, axis=0), color=colour,
                        alpha=0.2)
    ax.set_xlabel("training steps")
    ax.set_ylabel("episode reward")
    ax.set_title("Training on terrain-1 (mean over seeds, min-max band)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return save_figure(fig, out / "fig7a_training.png")


def plot_undertrained(rows: list[dict], out: Path, scenarios=("1A", "1B")) -> Path:
    """dV_rms of the under-trained (2,000 steps) against the trained agents and MPC (7b)."""
    cells = _by_cell(rows, "v_rms_error_mps")
    controllers = ["mpc", "u-ac", "u-ac2mpc", "ac", "ac2mpc"]
    fig, ax = pyplot().subplots(figsize=(8, 4.5))
    width = 0.15
    for k, c in enumerate(controllers):
        stats = [mean_ci(list(cells[(sc, c)].values())) for sc in scenarios]
        x = np.arange(len(scenarios)) + (k - 2) * width
        ax.bar(x, [s[0] for s in stats], width, yerr=[0 if math.isnan(s[1]) else s[1]
                                                      for s in stats],
               label=LABEL[c], capsize=3)
    ax.set_xticks(np.arange(len(scenarios)), scenarios)
    ax.set_ylabel("speed RMS error [m/s]")
    ax.set_title("Under-trained (2,000 steps) against trained agents (95% CI)")
    ax.legend()
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    return save_figure(fig, out / "fig7b_undertrained.png")


def plot_motivating(run_dir: Path, out: Path) -> Path:
    fig, axes = pyplot().subplots(1, 3, figsize=(15, 4), sharey=True)
    names = {"C1": "C1: MPC on its own model", "C2": "C2: vehicle, rigid ground",
             "C3": "C3: vehicle, terrain-1"}
    for ax, case in zip(axes, ("C1", "C2", "C3"), strict=True):
        f = run_dir / f"{case}.csv"
        if f.exists():
            tr = read_trace_csv(f)
            ax.plot(tr["t_s"], tr["v_ref_mps"], "k--", lw=1, label="reference")
            ax.plot(tr["t_s"], tr["speed_mps"], label="speed")
        ax.set_title(names[case])
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("speed [m/s]")
    axes[0].legend()
    fig.tight_layout()
    return save_figure(fig, out / "fig3_motivating.png")
