"""``ac2mpc reproduce``: the paper's study with seeds, and ``ac2mpc evaluate``.

Reproduction: the motivating cases C1-C3; AC, AC2MPC and AC2MPC on the offset-free MPC
trained with one recipe for K seeds (``first_seed`` onwards) on terrain-1 with constant
references (keeping the 2,000-step checkpoints); MPC, offset-free MPC, PID, AC, AC2MPC,
AC2MPC/OF, u-AC and u-AC2MPC evaluated on scenarios 1A-3B (every seed's policies);
``results.csv``, ``summary.md`` and figures. Each job writes its own files atomically and is
skipped when they exist: re-running resumes. The classical baselines are deterministic, so
they run once per scenario and their row is repeated for every seed.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ac2mpc.agents.policy import (
    check_policy_base_input,
    policy_base,
    policy_compensate,
    read_metadata,
)
from ac2mpc.agents.recipes import RECIPES
from ac2mpc.agents.training import (
    COLLAPSE_FRACTION,
    DEGRADED_FRACTION,
    FINAL_POLICY,
    HEALTH_FRACTION,
    HEALTH_WINDOW,
    LATERAL_STEPS_FACTOR,
    SUMMARY_FILE,
    UNDERTRAINED_POLICY,
    TrainConfig,
    _read_curve,
    curve_health,
    last_validation_ratio,
    steps_below,
    steps_to_fraction,
)
from ac2mpc.errors import ParameterError, settings_differences
from ac2mpc.evaluation.executors import check_workers, default_workers, make_executor
from ac2mpc.evaluation.report import (
    LABEL,
    base_claims_text,
    claims_text,
    evaluation_summary,
    findings_text,
    improvement_table,
    iqm_table,
    lateral_section,
    metric_table,
    plot_course,
    plot_motivating,
    plot_paths,
    plot_scenarios,
    plot_training,
    plot_undertrained,
    significance,
    write_results,
)
from ac2mpc.evaluation.runs import (
    BASELINES,
    CONTROLLER_POLICY,
    EVALUATED,
    LEARNED,
    REPRODUCED,
    REPRODUCED_RUNS,
    RUNS,
    eval_job,
    motivating_job,
    run_done,
    run_name,
    train_job,
    yardstick_job,
)
from ac2mpc.evaluation.simulation import check_path_start
from ac2mpc.files import claim_output, content_key, digest, write_atomic, write_json
from ac2mpc.scenarios import (
    COURSE_SCENARIOS,
    LATERAL_SCENARIOS,
    PAPER_SCENARIOS,
    SCENARIOS,
    resolve_path,
    resolve_profile,
)
from ac2mpc.soil.params import resolve_terrain, terrain_key
from ac2mpc.vehicle.plant import CONTROL_PERIOD

SUMMARY_CONTROLLERS = ["mpc", "offset-free-mpc", "pid", "ac", "ac2mpc", "ac2mpc-of",
                       "ac2mpc-both", "u-ac", "u-ac2mpc"]
WHERE_JOBS_RUN = ("workers", "executor")
"""The settings of a reproduction that say where its jobs run, not what they compute: a
folder's reproduction resumes with others."""


@dataclass(frozen=True)
class ReproduceConfig:
    seeds: int = 10
    first_seed: int = 0
    recipe: str = "robust"
    train_steps: int = 20000
    eval_seconds: float = 30.0
    path: str = "s-curve"
    workers: int = field(default_factory=default_workers)
    executor: str = "process"

    @classmethod
    def quick(cls, **kw) -> ReproduceConfig:
        """A small version that shows every output in under 3 minutes on 2 cores."""
        base = {"seeds": 2, "train_steps": 5000, "eval_seconds": 20.0}
        base.update(kw)
        return cls(**base)

    def __post_init__(self) -> None:
        if self.seeds < 1 or self.train_steps < 2000:
            raise ParameterError(f"seeds = {self.seeds} >= 1, train_steps = "
                                 f"{self.train_steps} >= 2000")
        check_workers(self.workers, self.executor)
        if not 0 <= self.first_seed <= 2**31 - self.seeds:
            raise ParameterError(f"first_seed = {self.first_seed} is outside the allowed "
                                 f"range [0, {2**31 - self.seeds}] (with seeds = "
                                 f"{self.seeds}, the last seed must be below 2^31)")
        if self.recipe not in RECIPES:
            raise ParameterError(f"recipe = {self.recipe!r}; choose one of "
                                 f"{', '.join(RECIPES)}")

    @property
    def seed_list(self) -> list[int]:
        return list(range(self.first_seed, self.first_seed + self.seeds))


def _progress(total: int, desc: str):
    try:
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit="job", dynamic_ncols=True)
    except ImportError:  # pragma: no cover
        return None


TIME_SAVE_S = 30.0
"""[s] How often a running reproduction records its wall time so far in reproduce.json."""


def _run_all(executor, jobs, desc: str, on_result=None) -> list:
    """Run the jobs with a progress bar; ``on_result()`` after each finished one."""
    bar = _progress(len(jobs), desc)
    results = []
    try:
        for r in executor.run(jobs):
            results.append(r)
            if bar is not None:
                bar.update(1)
            if on_result is not None:
                on_result()
    finally:  # also on an interrupt: the bar's last line before any message
        if bar is not None:
            bar.close()
    return results


def _train_steps(run: str, cfg: ReproduceConfig) -> int:
    """Training steps of a run: the configured ones, times ``LATERAL_STEPS_FACTOR`` for the
    lateral modes (their networks learn the path errors slowly)."""
    return cfg.train_steps * (1 if RUNS[run][2] == "throttle" else LATERAL_STEPS_FACTOR)


def _path(sc, cfg: ReproduceConfig) -> str:
    """The scenario's own path where it has one (5A), else the reproduction's."""
    return sc.path if sc.path != "s-curve" else cfg.path


def reproduce(cfg: ReproduceConfig, out: str | Path) -> dict:
    """Run (or resume) the reproduction into ``out``, which this process holds meanwhile.
    The wall time reported is that of every session of the run together."""
    out = claim_output(out)
    t0 = time.perf_counter()
    stored = out / "reproduce.json"
    prev: dict = {}
    if stored.exists():
        try:
            prev = json.loads(stored.read_text())
        except json.JSONDecodeError as exc:
            raise ParameterError(f"{stored} is corrupt ({exc}); remove {out} to start "
                                 "again") from None
        # where the jobs run does not change what they compute: a resumption may use others
        ran = {k: v for k, v in (prev.get("config") or {}).items() if k not in WHERE_JOBS_RUN}
        asked = {k: v for k, v in asdict(cfg).items() if k not in WHERE_JOBS_RUN}
        if ran and ran != asked:
            diff, values = settings_differences(ran, asked)
            raise ParameterError(f"{out} holds a reproduction with other settings "
                                 f"({', '.join(diff)}): {values}; use a new --out or remove "
                                 "it")
    # time of earlier, interrupted sessions (a finished run re-run only rewrites the report)
    before = float(prev.get("wall_seconds", 0.0))
    finished_before = bool(prev.get("finished"))

    def spent() -> float:
        return before + (0.0 if finished_before else time.perf_counter() - t0)

    write_json(stored, {"config": asdict(cfg), "finished": finished_before,
                        "wall_seconds": before})
    last_saved = [time.perf_counter()]

    def save_time() -> None:
        """The time so far, every 30 s: a session that is killed (SIGKILL, a power cut)
        cannot write it when it stops, and its time would be lost from the total."""
        if not finished_before and time.perf_counter() - last_saved[0] > TIME_SAVE_S:
            write_json(stored, {"config": asdict(cfg), "finished": False,
                                "wall_seconds": spent()})
            last_saved[0] = time.perf_counter()

    train_dir, run_dir = out / "train", out / "runs"
    profiles = {"constant": "constant", "varying": "varying"}
    executor = make_executor(cfg.executor, cfg.workers)
    done = False
    try:
        # the lateral runs, trained longest, first: two workers then finish together
        runs = sorted(REPRODUCED_RUNS, key=lambda a: RUNS[a][2] == "throttle")
        phase1 = [(train_job, (a, s, _train_steps(a, cfg), str(train_dir / f"{a}_seed{s}"),
                               "terrain-1", cfg.recipe))
                  for a in runs for s in cfg.seed_list]
        phase1.append((yardstick_job, (str(out / "mpc_training_error.json"),)))
        phase1 += [(motivating_job, (c, cfg.eval_seconds, str(run_dir / "motivating" /
                                                                f"{c}.json")))
                   for c in ("C1", "C2", "C3")]
        phase1 += [(eval_job, (sc.name, c, 0, sc.terrain, profiles.get(sc.reference,
                                                                         sc.reference),
                               _path(sc, cfg), cfg.eval_seconds, None,
                               str(run_dir / sc.name / f"{c}_seed0.json")))
                   for sc in SCENARIOS.values() for c in BASELINES]
        res1 = _run_all(executor, phase1, "train + baselines", save_time)
        phase2 = [(eval_job, (sc.name, c, s, sc.terrain, profiles.get(sc.reference,
                                                                        sc.reference),
                              _path(sc, cfg), cfg.eval_seconds,
                              str(train_dir / f"{CONTROLLER_POLICY[c][0]}_seed{s}" /
                                  CONTROLLER_POLICY[c][1]),
                              str(run_dir / sc.name / f"{c}_seed{s}.json")))
                  for sc in SCENARIOS.values() for c in LEARNED if c in REPRODUCED
                  for s in cfg.seed_list]
        _check_policies_present(phase2)
        res2 = _run_all(executor, phase2, "evaluate agents", save_time)
        done = True
    finally:
        executor.close()
        if not done:  # interrupted: keep the time this session took
            write_json(stored, {"config": asdict(cfg), "finished": False,
                                "wall_seconds": spent()})
    rows = [r for r in res1 + res2 if isinstance(r, dict) and "scenario" in r]
    # deterministic baselines: one run, a row per seed
    rows = [r for r in rows if r["controller"] in LEARNED] + [
        {**r, "seed": s} for r in rows if r["controller"] not in LEARNED
        for s in cfg.seed_list]
    write_results(rows, out / "results.csv")
    motivating = {r["case"]: r for r in res1 if isinstance(r, dict) and "case" in r}
    training = [r for r in res1 if isinstance(r, dict) and "agent" in r]
    wall = spent()
    mpc_error = next(r["mpc_training_error_mps"] for r in res1
                     if isinstance(r, dict) and "mpc_training_error_mps" in r)
    write_summary(out, rows, motivating, training, cfg, wall, mpc_error)
    write_json(stored, {"config": asdict(cfg), "finished": True, "wall_seconds": wall})
    return {"rows": rows, "wall_seconds": wall, "motivating": motivating}


def _check_policies_present(jobs: list) -> None:
    """Refuse, before evaluating, a run whose policy file is missing although its training
    finished (a deleted under-trained policy: only a training from step 0 makes it again,
    which this does not do on its own, so as not to replace a run's other outputs)."""
    for _, args in jobs:
        policy = Path(args[7])
        if not run_done(Path(args[8])) and not policy.exists():
            raise ParameterError(f"{policy} is missing from a finished training run; only a "
                                 f"training from step 0 makes it again: remove "
                                 f"{policy.parent} and re-run (the other runs are kept)")


def training_efficiency(train_dir: Path, mpc_error: float) -> list[dict]:
    """Per training run: agent, seed, steps to 90% of its own final reward (and that final
    reward, the mean of the last 20% of episodes), steps until its training speed error
    falls below ``mpc_error`` (the MPC's on the training references: a yardstick common to
    both agents), :func:`~ac2mpc.agents.training.curve_health`, and the last policy's
    validation score over the best (``last_validation_over_best``: the training-curve flags
    judge noisy training episodes, which on curved paths differ in difficulty; the
    validation runs the same episodes every time; None without validations)."""
    runs = []
    for d in train_dir.glob("*_seed*"):
        agent, seed = d.name.rsplit("_seed", 1)
        runs.append((agent, int(seed), d))
    out = []
    for agent, seed, d in sorted(runs):
        curve = _read_curve(d / "training_curve.csv")
        s90, final = steps_to_fraction(curve)
        summary = d / SUMMARY_FILE
        stored = json.loads(summary.read_text()) if summary.exists() else {}
        out.append({"agent": agent, "seed": seed, "steps_to_90": s90,
                    "final_reward_20pct": final, "steps_to_mpc": steps_below(curve, mpc_error),
                    "resumed_from": stored.get("resumed_from", 0), **curve_health(curve),
                    "last_validation_over_best": last_validation_ratio(stored),
                    "delivered_steps": stored.get("final_policy_steps"),
                    "lateral_worse_speeds": stored.get("lateral_worse_speeds"),
                    "lateral_speeds": stored.get("lateral_speeds"),
                    "stalled": stored.get("stalled")})
    return out


def lateral_counts(eff: list[dict], agent: str = "ac2mpc-both") -> str:
    """How many of ``agent``'s delivered policies are laterally worse than the base
    controller alone at some validation speed (the training summary's
    ``lateral_worse_speeds``), with the seeds."""
    runs = [e for e in eff if e["agent"] == agent]
    known = [e for e in runs if e.get("lateral_speeds")]
    if not known:
        return ("not recorded (no validation of the untrained compensator: a recipe that "
                "does not keep the best, such as paper, runs none; nor did runs from before "
                "the lateral validation errors)")
    worse = [e for e in known if e["lateral_worse_speeds"]]
    seeds = ", ".join(f"{e['seed']} ({e['lateral_worse_speeds']} of {e['lateral_speeds']})"
                      for e in worse)
    return (f"{len(worse)} of {len(known)}" + (f" (seeds {seeds})" if worse else "")
            + ("" if len(known) == len(runs) else f"; {len(runs) - len(known)} not recorded"))


def untrained_counts(eff: list[dict], agent: str) -> str:
    """'k of n (seeds ...)': how many of a compensator's runs deliver the policy validated
    before training (step 0, the base controller with a correction near 0) because no
    trained policy validated better; runs without the record (no kept best) not counted."""
    runs = [e for e in eff if e["agent"] == agent and e.get("delivered_steps") is not None]
    kept = [e["seed"] for e in runs if e["delivered_steps"] == 0]
    return f"{len(kept)} of {len(runs)}" + (
        f" (seed{'s' if len(kept) > 1 else ''} {', '.join(map(str, kept))})" if kept else "")


def health_counts(eff: list[dict], agent: str) -> str:
    """'collapsed k of n (seeds ...), degraded m of n (seeds ...)' for one agent, over its
    runs long enough to judge (the others are named apart)."""
    every = [e for e in eff if e["agent"] == agent]
    runs = [e for e in every if e["best_reward"] is not None]
    short = [e["seed"] for e in every if e["best_reward"] is None]

    def count(flag: str) -> str:
        bad = [e for e in runs if e[flag]]
        text = f"{flag} {len(bad)} of {len(runs)}"
        if not bad:
            return text
        detail = f"seed{'s' if len(bad) > 1 else ''} {', '.join(str(e['seed']) for e in bad)}"
        ratios = [e["last_validation_over_best"] for e in bad
                  if e.get("last_validation_over_best") is not None]
        if ratios:
            lo, hi = f"{100 * min(ratios):.0f}", f"{100 * max(ratios):.0f}"
            detail += f"; last policy's validation {lo if lo == hi else lo + '-' + hi}% of the best"
        return f"{text} ({detail})"

    text = f"{count('collapsed')}, {count('degraded')}"
    if any(e.get("stalled") for e in runs):
        text += f", {count('stalled')} (the delivered policy barely drives)"
    if short:
        text += (f"; not judged: seed{'s' if len(short) > 1 else ''} "
                 f"{', '.join(map(str, short))} (fewer episodes than the window)")
    return text


def health_windows(eff: list[dict]) -> str:
    """The moving-average windows the runs' collapse flags were judged on, per agent:
    '5 episodes for AC, AC²MPC; 15 for AC²MPC (both)'."""
    agents: dict[int, list[str]] = {}
    for e in eff:
        names = agents.setdefault(e["window_episodes"], [])
        if LABEL[e["agent"]] not in names:
            names.append(LABEL[e["agent"]])
    return "; ".join(f"{w} episodes for {', '.join(names)}" if k == 0
                     else f"{w} for {', '.join(names)}"
                     for k, (w, names) in enumerate(sorted(agents.items())))


def _num(x: float | None, digits: int = 0) -> str:
    return "—" if x is None or math.isnan(x) else f"{x:.{digits}f}"


def health_flag(e: dict) -> str:
    """A run's health in the training table: 'healthy', 'degraded', 'stalled', 'collapsed' (with 'no
    positive best' where its best moving-average reward is not positive, which the 80%
    rule cannot judge: it never tracked) or 'not judged' (fewer episodes than the
    window)."""
    if e["best_reward"] is None:
        return "not judged (too few episodes)"
    if e["collapsed"] and e.get("final_over_best") is None:
        return "collapsed (no positive best)"
    if e["collapsed"]:
        return "collapsed"
    # a delivered policy that barely drives, whatever its curve (a run that never moved)
    return "stalled" if e.get("stalled") else "degraded" if e["degraded"] else "healthy"


def _efficiency_row(e: dict) -> str:
    flag = health_flag(e)
    ratio = e.get("last_validation_over_best")
    shown = "—" if ratio is None else f"{100 * ratio:.0f}%"
    return (f"| {LABEL[e['agent']]} | {e['seed']} | {_num(e['steps_to_90'])} | "
            f"{_num(e['steps_to_mpc'])} | {_num(e['best_reward'], 1)} | "
            f"{_num(e['final_reward'], 1)} | {flag} | {shown} |")


FEW_SEEDS = 5
"""Below this many seeds the report says that its intervals are not to be relied on."""


def caveats(seeds: int, eff: list[dict]) -> list[str]:
    """What the reader must know before the tables: too few seeds for the bootstrap, and
    the runs flagged stalled (kept in every table: a vehicle that barely moves scores a
    speed error near its reference, and near-zero lateral error, jerk and steering)."""
    out = []
    if seeds < FEW_SEEDS:
        out.append(f"**With {seeds} seed{'s' if seeds > 1 else ''}, the intervals below are "
                   "not confidence intervals to rely on**: a percentile bootstrap of so few "
                   "runs spans little more than their range, and a probability of improvement "
                   "of 1.00 [1.00, 1.00] says only that every run was lower; the paired tests "
                   "say more here. The default reproduction uses 10 seeds.")
    stalled = [f"{LABEL[e['agent']]} seed {e['seed']}" for e in eff if e.get("stalled")]
    if stalled:
        out.append(f"**Stalled runs are in every table** ({', '.join(stalled)}: the delivered "
                   "policy barely drives, see the training runs): a vehicle that barely moves "
                   "scores a speed error near its reference and near-zero lateral error, jerk "
                   "and steering rate, so such a row can be the lowest of a lateral or jerk "
                   "table for the wrong reason.")
    return [line for text in out for line in (text, "")]


def _curve_resolution(cfg: ReproduceConfig) -> int:
    """Training steps between two points of a throttle agent's training curve: its
    environments, stepped together, end their episodes (of equal length) together."""
    train_cfg = TrainConfig("ac2mpc", cfg.train_steps, recipe=cfg.recipe)
    return train_cfg.envs * int(round(train_cfg.episode_seconds / CONTROL_PERIOD))


def write_summary(out: Path, rows: list[dict], motivating: dict, training: list[dict],
                  cfg: ReproduceConfig, wall: float, mpc_error: float) -> None:

    scenarios = list(PAPER_SCENARIOS)
    courses = list(COURSE_SCENARIOS)
    figures = out / "figures"
    for i in (1, 2, 3):
        plot_scenarios(out / "runs", [f"{i}A", f"{i}B"],
                       ["mpc", "offset-free-mpc", "pid", "ac", "ac2mpc", "ac2mpc-of"], figures,
                       f"fig{3 + i}_terrain-{i}", f"terrain-{i}: speed tracking and control "
                                                 "effort")
    plot_course(out / "runs", courses, ["mpc", "offset-free-mpc", "pid", "ac", "ac2mpc",
                                        "ac2mpc-of"], figures, "fig8_course",
                "Scenarios 4A/4B on the mixed course (terrain-1, terrain-2 climbing 10%, "
                "terrain-3 descending 10%, terrain-1): means over seeds, dashed: references")
    course_v, _ = iqm_table(rows, "v_rms_error_mps", SUMMARY_CONTROLLERS, courses)
    course_j, _ = iqm_table(rows, "jerk_rms_mps3", SUMMARY_CONTROLLERS, courses)
    course_imp, _ = improvement_table(rows, "v_rms_error_mps", "ac2mpc",
                                      ["mpc", "pid", "ac"], courses)
    course_imp_of, _ = improvement_table(rows, "v_rms_error_mps", "ac2mpc-of",
                                         ["offset-free-mpc", "pid"], courses)
    lateral_lines = lateral_section(rows, scenarios, list(LATERAL_SCENARIOS))
    plot_paths(out / "runs", ["1A", *LATERAL_SCENARIOS], ["mpc", "offset-free-mpc", "ac2mpc",
                                                          "ac2mpc-both"], figures,
               "fig9_lateral", "Paths driven (top, x-y) and lateral error against distance "
               "(bottom): the first seed of each row")
    plot_training(out / "train", figures)
    plot_undertrained(rows, figures)
    plot_motivating(out / "runs" / "motivating", figures)
    sig, tests = significance(rows, scenarios)
    eff = training_efficiency(out / "train", mpc_error)
    iqm_v, iqm_v_data = iqm_table(rows, "v_rms_error_mps", SUMMARY_CONTROLLERS, scenarios)
    iqm_j, iqm_j_data = iqm_table(rows, "jerk_rms_mps3", SUMMARY_CONTROLLERS, scenarios)
    imp_v, imp_v_data = improvement_table(rows, "v_rms_error_mps", "ac2mpc",
                                          ["mpc", "pid", "ac"], scenarios)
    imp_j, imp_j_data = improvement_table(rows, "jerk_rms_mps3", "ac2mpc", ["mpc", "pid", "ac"],
                                          scenarios)
    imp_of, imp_of_data = improvement_table(rows, "v_rms_error_mps", "ac2mpc-of",
                                            ["offset-free-mpc", "pid", "ac2mpc"], scenarios)
    imp_ofb, imp_ofb_data = improvement_table(rows, "v_rms_error_mps", "offset-free-mpc",
                                              ["mpc", "pid"], scenarios)
    seeds = (f"seed {cfg.first_seed}" if cfg.seeds == 1 else
             f"seeds {cfg.first_seed}-{cfg.first_seed + cfg.seeds - 1}")
    lines = [
        "# AC²MPC reproduction",
        "",
        f"Recipe **{cfg.recipe}**; {seeds}; {cfg.train_steps} training steps per "
        f"agent ({cfg.train_steps * LATERAL_STEPS_FACTOR} for AC²MPC (both)) on terrain-1 with "
        f"constant references (curved paths for (both)); {cfg.eval_seconds:g} s evaluation runs "
        f"from rest on the {cfg.path} path; wall time {wall / 60:.1f} min with {cfg.workers} "
        f"workers ({cfg.executor}). The classical rows (MPC, OF-MPC, PID) are deterministic "
        "(one value per scenario). "
        "Paper: its single runs in its own simulator, with faster references (see "
        "`ac2mpc.scenarios` for ours: 3.0 m/s constant, 1.5-3.5 m/s varying).",
        "",
        *caveats(cfg.seeds, eff),
        "## The paper's claims against these results",
        "",
        *[f"- {s}" for s in claims_text(scenarios, iqm_v_data, imp_v_data, iqm_j_data,
                                        imp_j_data, eff, _curve_resolution(cfg))],
        *[f"- {s}" for s in base_claims_text(scenarios, iqm_v_data, imp_of_data,
                                             imp_ofb_data)],
        "",
        "## Across seeds (Agarwal et al. 2021)",
        "",
        "Interquartile mean (IQM: the mean of the seeds left when a quarter is cut at each "
        "end, rliable's; the middle 6 of 10, and of 3 or fewer seeds their mean) with its 95% "
        "percentile bootstrap confidence interval; over all scenarios the bootstrap is "
        "stratified (seeds resampled within each scenario). **Bold**: lowest IQM per row.",
        "",
        "### Speed tracking error δV_rms [m/s], IQM [95% CI]",
        "",
        iqm_v,
        "",
        "### AC²MPC against the others on δV_rms: IQM difference [95% CI] and probability "
        "of improvement P(AC²MPC < X) [95% CI]",
        "",
        imp_v,
        "",
        "### The compensator on the offset-free MPC (AC²MPC/OF) on δV_rms: IQM difference "
        "[95% CI] and P(AC²MPC/OF < X) [95% CI]",
        "",
        imp_of,
        "",
        "### The offset-free MPC against the MPC and the PID on δV_rms (deterministic: one run "
        "each, so P is 0 or 1)",
        "",
        imp_ofb,
        "",
        "### RMS jerk [m/s³], IQM [95% CI]",
        "",
        "Jerk: first difference of the per-control-step mean acceleration (10 Hz), no filter.",
        "",
        iqm_j,
        "",
        "### AC²MPC against the others on jerk",
        "",
        imp_j,
        "",
        "## Terrain that changes under the wheels: scenarios 4A and 4B",
        "",
        "The mixed course (`mixed-course`: terrain-1, then terrain-2 climbing 10% for 20 m, "
        "then terrain-3 descending 10%, then terrain-1), constant 3.0 m/s (4A) and the "
        "varying profile (4B) on the S-curve; every agent trained on flat terrain-1 only. "
        "Not part of the paper's six (the statistics above are over 1A-3B only).",
        "",
        "### δV_rms [m/s], IQM [95% CI]",
        "",
        course_v,
        "",
        "### RMS jerk [m/s³], IQM [95% CI]",
        "",
        course_j,
        "",
        "### AC²MPC and AC²MPC/OF against the others on δV_rms",
        "",
        course_imp,
        "",
        course_imp_of,
        "",
        *lateral_lines,
        "## Means (Student t)",
        "",
        "Cells: mean ± 95% confidence interval over seeds; **bold**: lowest mean per scenario.",
        "",
        "### Speed tracking error δV_rms [m/s]",
        "",
        metric_table(rows, "v_rms_error_mps", SUMMARY_CONTROLLERS, scenarios, 0),
        "",
        "### RMS jerk [m/s³]",
        "",
        metric_table(rows, "jerk_rms_mps3", SUMMARY_CONTROLLERS, scenarios, 1),
        "",
        "### Significance (paired by seed, two-sided t-test on δV_rms)",
        "",
        sig,
        "",
        "### What the means show, per scenario",
        "",
        *[f"- {s}" for s in findings_text(rows, scenarios, tests)],
        "",
        "## Training runs",
        "",
        f"Steps to 90%: until the {HEALTH_WINDOW}-episode mean reward first reaches 90% of "
        "the run's own final reward (mean of the last 20% of episodes). Steps to MPC: until "
        f"the {HEALTH_WINDOW}-episode mean training speed error first falls below the MPC's "
        f"own on the training references, {mpc_error:.3f} m/s (the same yardstick for both "
        "agents; — never). Best and final: the moving-average reward over "
        f"{HEALTH_FRACTION:.0%} of the run's episodes (at least {HEALTH_WINDOW}; here "
        f"{health_windows(eff)}), best over the run and at its end; "
        f"collapsed: final < {COLLAPSE_FRACTION:.0%} of best (or no positive best: a run "
        "that never tracked), "
        f"degraded: < {DEGRADED_FRACTION:.0%}. Last validation: the last policy's score on "
        "the fixed validation episodes over the best validated one's (the training episodes "
        "differ from one another, most of all on the lateral mode's curved paths; the "
        "validation episodes do not).",
        "",
        "| agent | seed | steps to 90% | steps to MPC | best | final | health | last "
        "validation / best |",
        "|---|---|---|---|---|---|---|---|",
        *[_efficiency_row(e) for e in eff],
        "",
        f"AC²MPC: {health_counts(eff, 'ac2mpc')}. AC: {health_counts(eff, 'ac')}. "
        f"AC²MPC/OF: {health_counts(eff, 'ac2mpc-of')}. "
        f"AC²MPC (both): {health_counts(eff, 'ac2mpc-both')}.",
        "",
        "Compensators delivering their untrained policy (the one validated before "
        "training, a correction near 0: no trained policy validated better): AC²MPC "
        f"{untrained_counts(eff, 'ac2mpc')}, AC²MPC/OF {untrained_counts(eff, 'ac2mpc-of')}, "
        f"AC²MPC (both) {untrained_counts(eff, 'ac2mpc-both')}.",
        "",
        "AC²MPC (both) policies whose lateral RMS on a validation episode is above the "
        "untrained compensator's (the MPC alone) at some of the validation speeds: "
        f"{lateral_counts(eff)}. The validation score can be the best while one speed "
        "leaves the path.",
        "",
        "Resumed training runs (an interrupted run resumes from its last checkpoint; its "
        "random streams restart, so it is not bit-identical to an uninterrupted one): "
        + (", ".join(f"{LABEL[e['agent']]} seed {e['seed']} from step {e['resumed_from']}"
                     for e in eff if e["resumed_from"]) or "none") + ".",
        "",
        "## Motivating cases (MPC, constant 3.0 m/s, straight path)",
        "",
        "| case | δV_rms [m/s] | jerk [m/s³] |",
        "|---|---|---|",
        *[f"| {c} ({m['plant']}, {m['terrain']}) | {m['v_rms_error_mps']:.3f} | "
          f"{m['jerk_rms_mps3']:.3f} |" for c, m in sorted(motivating.items())],
        "",
        "Figures: `figures/fig3_motivating.png`, `figures/fig4..6_terrain-*.png` (speed "
        "tracking and control effort, each controller against its own reference), "
        "`figures/fig7a_training.png`, `figures/fig7b_undertrained.png`, "
        "`figures/fig8_course.png` (4A/4B against distance, with the ground), "
        "`figures/fig9_lateral.png` (paths driven and lateral error). Per-run traces: "
        "`runs/<scenario>/*.csv`.",
        "",
    ]
    write_atomic(out / "summary.md", lambda fh: fh.write("\n".join(lines)))


def find_policies(folder: Path) -> dict[str, dict[int, Path]]:
    """Policies under ``folder``: a ``train`` output or a ``reproduce`` output."""
    found: dict[str, dict[int, Path]] = {}
    for final in sorted(Path(folder).rglob(FINAL_POLICY)):
        meta = read_metadata(final)
        check_policy_base_input(meta, final)  # a run file made with it would be reused
        run = run_name(meta["agent"], policy_base(meta), policy_compensate(meta))
        files = [(run, FINAL_POLICY)]
        under = final.parent / UNDERTRAINED_POLICY
        if run in ("ac", "ac2mpc") and under.exists():
            early = read_metadata(under)
            # what a run keeps whatever the spelling of its terrain file or the version that
            # resumed it (a field one of them lacks is not compared)
            for key in ("agent", "seed", "recipe", "base"):
                if key in early and key in meta and early[key] != meta[key]:
                    raise ParameterError(
                        f"{str(under)!r} is not from the training of {str(final)!r} beside it "
                        f"({key} {early.get(key)!r} against {meta.get(key)!r}): keep each "
                        "run's files in its own folder")
            # a run no longer than the under-trained policy's steps has none of its own:
            # that file is the run's last policy (its rows would repeat the run's)
            if early.get("steps", 0) < meta.get("trained_steps", meta.get("steps", 0)):
                files.append((f"u-{run}", UNDERTRAINED_POLICY))
        for name, file in files:
            p = final.parent / file
            if p.exists():
                seed = int(meta.get("seed", 0))
                other = found.setdefault(name, {}).get(seed)
                if other is not None:  # one row per run and seed: which one would be luck
                    raise ParameterError(f"two {name} policies of seed {seed} under "
                                         f"{str(folder)!r}: {str(other)!r} and {str(p)!r}; "
                                         "evaluate them from separate folders")
                found[name][seed] = p
    if not found:
        raise ParameterError(f"no trained policies (policy_final.zip) under {str(folder)!r}")
    return found


EVALUATION_FILE = "evaluation.json"
"""The settings an evaluation's run files were made with (its runs are reused on a re-run,
so a folder takes further controllers, never other settings)."""


def _evaluation_settings(terrain: str, profile: str, path: str, seconds: float) -> dict:
    """What the runs depend on, by content: a terrain file's bytes (a preset's name), the
    profile's and the path's points (so ``constant:3`` is ``constant:3.0`` and a copied file
    is the same file), and the duration. Resolving them refuses bad ones."""
    resolve_terrain(terrain)
    prof, route = resolve_profile(profile), resolve_path(path)
    check_path_start(route)
    return {"terrain": terrain_key(terrain),
            "profile": digest(prof.s.tobytes() + prof.v.tobytes()),
            "path": digest(route.points.tobytes()), "seconds": float(seconds)}


def _check_evaluation_settings(out: Path, settings: dict, policies: dict[str, str]) -> None:
    """Refuse a folder whose runs were made with other settings or other policy files (by
    their hashes, per run); record the settings and every run's policy."""
    stored = out / EVALUATION_FILE
    prev: dict = {}
    if stored.exists():
        try:
            prev = json.loads(stored.read_text())
        except json.JSONDecodeError:
            prev = None  # type: ignore[assignment]
        if not isinstance(prev, dict) or not isinstance(prev.get("policies", {}), dict):
            raise ParameterError(f"{stored} is corrupt; remove {out} to start again")
        diff, values = settings_differences({k: prev.get(k) for k in settings}, settings)
        if diff:
            raise ParameterError(f"{out} holds an evaluation with other settings "
                                 f"({', '.join(diff)}): {values}; use a new --out or remove "
                                 "it")
    elif (out / "runs").exists():
        raise ParameterError(f"{out} holds runs without {EVALUATION_FILE} (an older version's): "
                             "use a new --out or remove it")
    known = prev.get("policies", {})
    changed = sorted(k for k in policies if k in known and known[k] != policies[k])
    if changed:
        raise ParameterError(f"{out} holds runs of other policy files ({', '.join(changed)}); "
                             "use a new --out or remove it")
    write_json(stored, {**settings, "policies": {**known, **policies}})


def evaluate(policies: str | Path, terrain: str, profile: str, path: str,
             controllers: list[str] | None, seconds: float, out: str | Path,
             workers: int | None = None) -> list[dict]:
    """Evaluate controllers on a user's terrain and profile (scenario ``custom``).
    ``controllers`` None: MPC, PID and every learned controller found under ``policies``."""
    settings = _evaluation_settings(terrain, profile, path, seconds)  # checks them, once
    found = None
    if controllers is None:
        found = find_policies(Path(policies))
        controllers = [*BASELINES, *(c for c in LEARNED if c in found)]
    for c in controllers:
        if c not in EVALUATED:
            raise ParameterError(f"controller {c!r}; choose from {', '.join(EVALUATED)}")
    if not controllers:
        raise ParameterError(f"controllers: none given; choose from {', '.join(EVALUATED)}")
    twice = sorted({c for c in controllers if controllers.count(c) > 1})
    if twice:
        raise ParameterError(f"controllers: {', '.join(twice)} given more than once")
    if found is None:  # not looked for yet
        found = find_policies(Path(policies)) if any(c in LEARNED for c in controllers) else {}
    missing = [c for c in controllers if c in LEARNED and c not in found]
    if missing:
        why = (" (a run of at most its under-trained policy's steps has none beside its final "
               "one)" if missing[0].startswith("u-") else "")
        raise ParameterError(f"no {missing[0]} policies under {str(policies)!r}{why}")
    workers = default_workers() if workers is None else check_workers(workers)
    out = claim_output(out)  # after every check of the input
    jobs = []
    used: dict[str, str] = {}
    for c in controllers:
        if c in LEARNED:
            for seed, p in sorted(found[c].items()):
                used[f"{c}_seed{seed}"] = content_key(str(p))
                jobs.append((eval_job, ("custom", c, seed, terrain, profile, path, seconds,
                                        str(p), str(out / "runs" / "custom" /
                                                    f"{c}_seed{seed}.json"))))
        else:
            jobs.append((eval_job, ("custom", c, 0, terrain, profile, path, seconds, None,
                                    str(out / "runs" / "custom" / f"{c}_seed0.json"))))
    _check_evaluation_settings(out, settings, used)
    executor = make_executor("process", workers)
    try:
        rows = _run_all(executor, jobs, "evaluate")
    finally:
        executor.close()
    write_results(rows, out / "results.csv")
    plot_scenarios(out / "runs", ["custom"], [c for c in controllers], out / "figures",
                   "custom", f"{terrain}, {profile}")
    text = evaluation_summary(rows, controllers,
                              f"Evaluation on {terrain}, profile {profile}, path {path}", seconds)
    write_atomic(out / "summary.md", lambda fh: fh.write(text))
    return rows


__all__ = ["ReproduceConfig", "evaluate", "reproduce"]
