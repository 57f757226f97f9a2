"""``ac2mpc reproduce``: the paper's study with seeds, and ``ac2mpc evaluate``.

Reproduction: the motivating cases C1-C3; AC and AC2MPC trained for K seeds on terrain-1
with constant references (keeping the 2,000-step checkpoints); MPC, PID, AC, AC2MPC, u-AC and
u-AC2MPC evaluated on scenarios 1A-3B (every seed's policies); ``results.csv``,
``summary.md`` and figures. Each job writes its own files atomically and is skipped when
they exist: re-running resumes. MPC and PID are deterministic, so they run once per scenario
and their row is repeated for every seed.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from ac2mpc.errors import ParameterError
from ac2mpc.evaluation.files import write_atomic, write_json
from ac2mpc.evaluation.runs import (
    CONTROLLER_POLICY,
    CONTROLLERS,
    LEARNED,
    eval_job,
    motivating_job,
    train_job,
)

SUMMARY_CONTROLLERS = ["mpc", "pid", "ac", "ac2mpc", "u-ac", "u-ac2mpc"]


@dataclass(frozen=True)
class ReproduceConfig:
    seeds: int = 5
    train_steps: int = 20000
    eval_seconds: float = 30.0
    path: str = "s-curve"
    workers: int = 2
    executor: str = "process"

    @classmethod
    def quick(cls, **kw) -> ReproduceConfig:
        """A small version that shows every output in under 3 minutes on 2 cores."""
        base = {"seeds": 2, "train_steps": 5000, "eval_seconds": 20.0}
        base.update(kw)
        return cls(**base)

    def __post_init__(self) -> None:
        if self.seeds < 1 or self.train_steps < 2000 or self.workers < 1:
            raise ParameterError(f"seeds = {self.seeds} >= 1, train_steps = "
                                 f"{self.train_steps} >= 2000, workers = {self.workers} >= 1")


def _progress(total: int, desc: str):
    try:
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit="job", dynamic_ncols=True)
    except ImportError:  # pragma: no cover
        return None


def _run_all(executor, jobs, desc: str) -> list:
    bar = _progress(len(jobs), desc)
    results = []
    for r in executor.run(jobs):
        results.append(r)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return results


def reproduce(cfg: ReproduceConfig, out: str | Path) -> dict:
    from ac2mpc.evaluation.executors import make_executor
    from ac2mpc.evaluation.report import write_results
    from ac2mpc.scenarios import SCENARIOS

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    stored = out / "reproduce.json"
    if stored.exists():
        prev = json.loads(stored.read_text()).get("config")
        if prev and prev != asdict(cfg):
            raise ParameterError(f"{out} holds a reproduction with other settings; use a new "
                                 "--out or remove it")
    write_json(stored, {"config": asdict(cfg), "finished": False})
    train_dir, run_dir = out / "train", out / "runs"
    profiles = {"constant": "constant", "varying": "varying"}
    executor = make_executor(cfg.executor, cfg.workers)
    try:
        phase1 = [(train_job, (a, s, cfg.train_steps, str(train_dir / f"{a}_seed{s}")))
                  for s in range(cfg.seeds) for a in ("ac2mpc", "ac")]
        phase1 += [(motivating_job, (c, cfg.eval_seconds, str(run_dir / "motivating" /
                                                                f"{c}.json")))
                   for c in ("C1", "C2", "C3")]
        phase1 += [(eval_job, (sc.name, c, 0, sc.terrain, profiles[sc.reference], cfg.path,
                               cfg.eval_seconds, None, str(run_dir / sc.name / f"{c}_seed0.json")))
                   for sc in SCENARIOS.values() for c in ("mpc", "pid")]
        res1 = _run_all(executor, phase1, "train + baselines")
        phase2 = [(eval_job, (sc.name, c, s, sc.terrain, profiles[sc.reference], cfg.path,
                              cfg.eval_seconds,
                              str(train_dir / f"{c.removeprefix('u-')}_seed{s}" /
                                  CONTROLLER_POLICY[c]),
                              str(run_dir / sc.name / f"{c}_seed{s}.json")))
                  for sc in SCENARIOS.values() for c in LEARNED for s in range(cfg.seeds)]
        res2 = _run_all(executor, phase2, "evaluate agents")
    finally:
        executor.close()
    rows = [r for r in res1 + res2 if isinstance(r, dict) and "scenario" in r]
    # deterministic baselines: one run, a row per seed
    rows = [r for r in rows if r["controller"] in LEARNED] + [
        {**r, "seed": s} for r in rows if r["controller"] not in LEARNED
        for s in range(cfg.seeds)]
    write_results(rows, out / "results.csv")
    motivating = {r["case"]: r for r in res1 if isinstance(r, dict) and "case" in r}
    training = [r for r in res1 if isinstance(r, dict) and "agent" in r]
    wall = time.perf_counter() - t0
    write_summary(out, rows, motivating, training, cfg, wall)
    write_json(stored, {"config": asdict(cfg), "finished": True, "wall_seconds": wall})
    return {"rows": rows, "wall_seconds": wall, "motivating": motivating}


def training_efficiency(train_dir: Path) -> list[tuple[str, int, float, float, float]]:
    """(agent, seed, steps to 90% of the final reward, final reward, best 5-episode mean
    reward) of each training run."""
    from ac2mpc.agents.training import _read_curve, best_reward, steps_to_fraction

    out = []
    for d in sorted(train_dir.glob("*_seed*")):
        agent, seed = d.name.rsplit("_seed", 1)
        curve = _read_curve(d / "training_curve.csv")
        s90, final = steps_to_fraction(curve)
        out.append((agent, int(seed), s90, final, best_reward(curve)))
    return out


COLLAPSE_FRACTION = 0.5
"""A run whose final reward is below this fraction of its best 5-episode mean collapsed
late in training (PPO at the paper's learning rate can fall into a policy whose mean lies far
outside the action bounds; see benchmarks/policy_saturation.py)."""


def _collapsed(eff: list[tuple[str, int, float, float, float]], agent: str) -> str:
    runs = [(s, f, b) for a, s, _, f, b in eff if a == agent]
    bad = [s for s, f, b in runs if f < COLLAPSE_FRACTION * b]
    seeds = f" (seed{'s' if len(bad) > 1 else ''} {', '.join(map(str, bad))})" if bad else ""
    return f"{len(bad)} of {len(runs)}{seeds}"


def write_summary(out: Path, rows: list[dict], motivating: dict, training: list[dict],
                  cfg: ReproduceConfig, wall: float) -> None:
    from ac2mpc.evaluation.report import (
        claims_text,
        findings_text,
        metric_table,
        plot_motivating,
        plot_scenarios,
        plot_training,
        plot_undertrained,
        significance,
    )
    from ac2mpc.scenarios import SCENARIOS

    scenarios = list(SCENARIOS)
    figures = out / "figures"
    for i in (1, 2, 3):
        plot_scenarios(out / "runs", [f"{i}A", f"{i}B"], ["mpc", "ac", "ac2mpc"], figures,
                       f"fig{3 + i}_terrain-{i}", f"terrain-{i}: speed tracking and control "
                                                 "effort")
    plot_training(out / "train", figures)
    plot_undertrained(rows, figures)
    plot_motivating(out / "runs" / "motivating", figures)
    sig, tests = significance(rows, scenarios)
    eff = training_efficiency(out / "train")
    lines = [
        "# AC²MPC reproduction",
        "",
        f"{cfg.seeds} seeds; {cfg.train_steps} training steps per agent on terrain-1 with "
        f"constant references; {cfg.eval_seconds:g} s evaluation runs from rest on the "
        f"{cfg.path} path; wall time {wall / 60:.1f} min with {cfg.workers} workers "
        f"({cfg.executor}). Cells: mean ± 95% confidence interval over seeds (Student t); "
        "**bold**: lowest mean per scenario. MPC and PID are deterministic (one value). "
        "Paper: its single runs in its own simulator, with faster references (see "
        "`ac2mpc.scenarios` for ours: 3.0 m/s constant, 1.5-3.5 m/s varying).",
        "",
        "## Speed tracking error δV_rms [m/s]",
        "",
        metric_table(rows, "v_rms_error_mps", SUMMARY_CONTROLLERS, scenarios, 0),
        "",
        "## RMS jerk [m/s³]",
        "",
        "Jerk: first difference of the per-control-step mean acceleration (10 Hz), no filter.",
        "",
        metric_table(rows, "jerk_rms_mps3", SUMMARY_CONTROLLERS, scenarios, 1),
        "",
        "## Significance (paired by seed, two-sided t-test on δV_rms)",
        "",
        sig,
        "",
        "## The paper's claims against these results",
        "",
        *[f"- {s}" for s in claims_text(rows, scenarios, tests, eff)],
        "",
        "## What the tables show, per scenario",
        "",
        *[f"- {s}" for s in findings_text(rows, scenarios, tests)],
        "",
        "## Data efficiency (training steps to 90% of each run's final episode reward)",
        "",
        "| agent | seed | steps to 90% | final episode reward | best (5-episode mean) |",
        "|---|---|---|---|---|",
        *[f"| {a} | {s} | {s90:.0f} | {f:.1f} | {b:.1f} |" for a, s, s90, f, b in eff],
        "",
        f"Collapsed late in training (final reward below {COLLAPSE_FRACTION:.0%} of the best "
        f"5-episode mean): AC²MPC {_collapsed(eff, 'ac2mpc')}; AC {_collapsed(eff, 'ac')}.",
        "",
        "## Motivating cases (MPC, constant 3.0 m/s, straight path)",
        "",
        "| case | δV_rms [m/s] | jerk [m/s³] |",
        "|---|---|---|",
        *[f"| {c} ({m['plant']}, {m['terrain']}) | {m['v_rms_error_mps']:.3f} | "
          f"{m['jerk_rms_mps3']:.3f} |" for c, m in sorted(motivating.items())],
        "",
        "Figures: `figures/fig3_motivating.png`, `figures/fig4..6_terrain-*.png` (speed "
        "tracking and control effort), `figures/fig7a_training.png`, "
        "`figures/fig7b_undertrained.png`. Per-run traces: `runs/<scenario>/*.csv`.",
        "",
    ]
    write_atomic(out / "summary.md", lambda fh: fh.write("\n".join(lines)))


def find_policies(folder: Path) -> dict[str, dict[int, Path]]:
    """Policies under ``folder``: a ``train`` output or a ``reproduce`` output."""
    from ac2mpc.agents.policy import read_metadata

    found: dict[str, dict[int, Path]] = {}
    for final in sorted(Path(folder).rglob("policy_final.zip")):
        meta = read_metadata(final)
        for name, file in ((meta["mode"], "policy_final.zip"),
                           (f"u-{meta['mode']}", "policy_2000.zip")):
            p = final.parent / file
            if p.exists():
                found.setdefault(name, {})[int(meta.get("seed", 0))] = p
    if not found:
        raise ParameterError(f"no trained policies (policy_final.zip) under {str(folder)!r}")
    return found


def evaluate(policies: str | Path, terrain: str, profile: str, path: str,
             controllers: list[str], seconds: float, out: str | Path,
             workers: int = 2) -> list[dict]:
    """Evaluate controllers on a user's terrain and profile (scenario ``custom``)."""
    from ac2mpc.evaluation.executors import make_executor
    from ac2mpc.evaluation.report import metric_table, plot_scenarios, write_results
    from ac2mpc.scenarios import resolve_path, resolve_profile
    from ac2mpc.soil.params import resolve_terrain

    resolve_terrain(terrain)
    resolve_profile(profile)
    resolve_path(path)
    for c in controllers:
        if c not in CONTROLLERS:
            raise ParameterError(f"controller {c!r}; choose from {', '.join(CONTROLLERS)}")
    out = Path(out)
    found = find_policies(Path(policies)) if any(c in LEARNED for c in controllers) else {}
    jobs = []
    for c in controllers:
        if c in LEARNED:
            if c not in found:
                raise ParameterError(f"no {c} policies under {str(policies)!r}")
            for seed, p in sorted(found[c].items()):
                jobs.append((eval_job, ("custom", c, seed, terrain, profile, path, seconds,
                                        str(p), str(out / "runs" / "custom" /
                                                    f"{c}_seed{seed}.json"))))
        else:
            jobs.append((eval_job, ("custom", c, 0, terrain, profile, path, seconds, None,
                                    str(out / "runs" / "custom" / f"{c}_seed0.json"))))
    executor = make_executor("process", workers)
    try:
        rows = _run_all(executor, jobs, "evaluate")
    finally:
        executor.close()
    write_results(rows, out / "results.csv")
    plot_scenarios(out / "runs", ["custom"], [c for c in controllers], out / "figures",
                   "custom", f"{terrain}, {profile}")
    table = metric_table(rows, "v_rms_error_mps", controllers, ["custom"], None)
    jerk = metric_table(rows, "jerk_rms_mps3", controllers, ["custom"], None)
    write_atomic(out / "summary.md", lambda fh: fh.write(
        f"# Evaluation on {terrain}, profile {profile}, path {path}\n\n## δV_rms [m/s]\n\n"
        f"{table}\n\n## RMS jerk [m/s³]\n\n{jerk}\n"))
    return rows


__all__ = ["ReproduceConfig", "evaluate", "reproduce"]
