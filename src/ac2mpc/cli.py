"""The command line: parses, calls the library, prints. Bad input exits with status 2, a
plant that left the physically possible exits with status 3, an interrupt with 130."""

from __future__ import annotations

import argparse
import json
import math
import re
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

from ac2mpc import __version__
from ac2mpc.agents.policy import policy_base, policy_metadata
from ac2mpc.agents.recipes import RECIPES
from ac2mpc.agents.training import (
    CURVE_FILE,
    FINAL_POLICY,
    LATERAL_ROLLOUT,
    PAPER_ROLLOUT,
    SUMMARY_FILE,
    UNDERTRAINED_POLICY,
    TrainConfig,
    delivered_text,
    health_text,
    steps_to_fraction,
    train,
)
from ac2mpc.agents.update_kernel import PPO_UPDATES
from ac2mpc.control.bases import BASES, DEFAULT_BASE
from ac2mpc.control.mpc import MODES as MPC_MODES
from ac2mpc.control.mpc import QP_SOLVERS, MPCConfig
from ac2mpc.control.reference import MAX_SMOOTHING, ReferencePath
from ac2mpc.envs.observations import AGENTS, COMPENSATE
from ac2mpc.errors import DivergenceError, ParameterError, check_range
from ac2mpc.evaluation.executors import EXECUTORS, MAX_WORKERS, WorkerLost
from ac2mpc.evaluation.reproduce import ReproduceConfig, evaluate, reproduce
from ac2mpc.evaluation.runs import BASELINES, EVALUATED
from ac2mpc.evaluation.simulation import (
    CONTROLLERS,
    OFF_PATH_M,
    PLANTS,
    SHORTFALL_SPEED,
    SHORTFALL_WARNING,
    SimulationSetup,
    beyond_ends_warning,
    check_controller_inputs,
    check_path_start,
    course_warnings,
    end_warning,
    fallback_warning,
    flagged_runs,
    off_path_warning,
    profile_end_warning,
    shortfall_warning,
    simulate,
    slow_solve_warning,
    stall_warning,
    start_warnings,
)
from ac2mpc.files import claim_output
from ac2mpc.scenarios import resolve_path, resolve_profile, smoothed_spec
from ac2mpc.soil.params import RigidGround, SoilParams, resolve_terrain
from ac2mpc.soil.rig import wheel_test
from ac2mpc.vehicle.params import STEERING
from ac2mpc.vehicle.plant import CONTROL_PERIOD


def _terrain(spec: str):
    return resolve_terrain(spec)


def _finite(name: str, low: float | None = None, high: float | None = None, **kw):
    """An argparse type: a finite float inside the range, else a one-line error."""

    def parse(text: str) -> float:
        try:
            return check_range(name, float(text), low, high, **kw)
        except ValueError as exc:
            msg = (str(exc) if isinstance(exc, ParameterError)
                   else f"{name} = {text!r} is not a number")
            raise argparse.ArgumentTypeError(msg) from None

    lo = "-inf" if low is None else f"{low:g}"
    hi = "inf" if high is None else f"{high:g}"
    left = "(" if kw.get("low_open") or low is None else "["
    right = ")" if kw.get("high_open") or high is None else "]"
    unit = f" {kw['unit']}" if kw.get("unit") else ""
    parse.allowed = f"{left}{lo}, {hi}{right}{unit}"  # shown by --help
    return parse


SMOOTH_PATH = _finite("--smooth-path", 0.0, MAX_SMOOTHING, low_open=True, unit="m")
SMOOTH_PATH_HELP = ("smooth --path along its arc length by a Gaussian of this standard "
                    "deviation, for logged paths (GPS) whose coordinate noise reads as "
                    "curvature; at most a quarter of the path's length [default: none]")


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows a default only where there is one (not for required options, flags, or
    options whose default the library decides)."""

    def _get_help_string(self, action):
        text = action.help or ""
        allowed = getattr(action.type, "allowed", None)
        if allowed and "allowed" not in text:
            text = f"{text}; allowed {allowed}" if text else f"allowed {allowed}"
        if action.required or action.default is None or action.default is False or not text:
            return text or None
        action_help, action.help = action.help, text
        try:
            return super()._get_help_string(action)
        finally:
            action.help = action_help


_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$",
                              re.IGNORECASE)


def _folder(name: str):
    """An argparse type: a folder name that is not empty."""

    def parse(text: str) -> str:
        if not text.strip():
            raise argparse.ArgumentTypeError(f"{name} = {text!r} is empty; name a folder")
        return text

    return parse


class _Parser(argparse.ArgumentParser):
    """Bad usage: one line on stderr and exit status 2, no usage dump; --help shows each
    option's default."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)
        # argparse takes only -1 and -1.5 for numbers, so "--slip -1e-3" or "--slip -inf"
        # would read as a missing value; no option here starts with a digit, ".", "i" or "n"
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def add_argument(self, *args, **kwargs):
        action = super().add_argument(*args, **kwargs)
        allowed = getattr(action.type, "allowed", None)
        if action.help is None and allowed:  # argparse shows nothing for help=None
            action.help = f"allowed {allowed}"
        return action

    def error(self, message: str):  # type: ignore[override]
        named = re.match(r"argument (\S+?)(?:/\S+)?: (.*)", message, re.DOTALL)
        if named:  # "argument --slip: --slip = 2 ..." -> the type's own message names it
            name, rest = named.groups()
            message = rest if rest.startswith(name) else f"{name}: {rest}"
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _path(args: argparse.Namespace) -> ReferencePath:
    """``--path``, smoothed by ``--smooth-path`` if given (its limits, which depend on the
    path, named as the option); ``args.path`` becomes the smoothed path's spec, for what
    resolves it again elsewhere (an evaluation's jobs)."""
    path = resolve_path(args.path)
    if args.smooth_path is None:
        return path
    smoothed = path.smoothed(args.smooth_path, name="--smooth-path")
    args.path = smoothed_spec(args.smooth_path, args.path)
    return smoothed


def cmd_simulate(args: argparse.Namespace) -> int:
    if args.plant == "vehicle" and args.terrain is None:
        raise ParameterError("--terrain is required with --plant vehicle")
    if args.plant == "kinematic" and args.terrain is not None:
        raise ParameterError("--terrain applies to --plant vehicle only: the kinematic plant "
                             "(the MPC's own model) has no ground")
    terrain = RigidGround() if args.terrain is None else _terrain(args.terrain)
    path = _path(args)
    setup = SimulationSetup(
        controller=args.controller, plant=args.plant, terrain=terrain,
        profile=resolve_profile(args.profile), path=path,
        duration=args.duration, seed=args.seed,
        open_loop={"throttle": args.throttle, "brake": args.brake, "steer": args.steer,
                   "start_s": args.start},
        mpc_options={k: v for k, v in (("mode", args.mpc_mode), ("qp_solver", args.qp_solver))
                     if v is not None}, policy=args.policy,
        model=args.model)
    if setup.mpc_options:
        uses_mpc = args.controller in ("mpc", "offset-free-mpc") or (
            args.controller == "ac2mpc" and args.policy is not None
            and policy_base(policy_metadata(args.policy, "ac2mpc")) != "pid")
        if not uses_mpc:
            raise ParameterError(
                "--mpc-mode/--qp-solver apply to the MPC and the controllers built on it "
                f"(mpc, offset-free-mpc, ac2mpc on an MPC base), not {args.controller}"
                + (" (an export runs the MPC it recorded)" if args.controller == "deployed"
                   else " on the PID" if args.controller == "ac2mpc" else ""))
        if args.controller == "ac2mpc":
            defaults = MPCConfig()
            changed = ", ".join(f"{k} {v} (trained with {getattr(defaults, k)})"
                                for k, v in setup.mpc_options.items()
                                if v != getattr(defaults, k))
            if changed:
                print(f"ac2mpc: warning: the compensator learned on the MPC's default "
                      f"settings and runs here around another one: {changed}",
                      file=sys.stderr)
    if args.controller != "open-loop" and (args.throttle or args.brake or args.steer):
        raise ParameterError("--throttle/--brake/--steer apply to --controller open-loop only")
    if args.policy is not None and args.controller not in ("ac", "ac2mpc"):
        raise ParameterError(f"--policy applies to --controller ac|ac2mpc only, not "
                             f"{args.controller}")
    if args.model is not None and args.controller != "deployed":
        raise ParameterError(f"--model applies to --controller deployed only, not "
                             f"{args.controller}")
    if args.controller != "open-loop":
        check_path_start(setup.path)
    check_controller_inputs(setup)  # a missing or foreign policy or model: before --out
    claim_output(args.out)  # before the run, not after it
    if args.controller != "open-loop":
        for warning in start_warnings(setup.path, setup.profile):
            print(f"ac2mpc: {warning}", file=sys.stderr)
    if args.plant == "vehicle":
        for warning in course_warnings(setup.terrain):
            print(f"ac2mpc: {warning}", file=sys.stderr)
    summary = simulate(setup, args.out)
    out = Path(args.out)
    tracking = args.controller != "open-loop"
    short = shortfall_warning(summary) if tracking else None
    for warning in (fallback_warning(summary), slow_solve_warning(summary, CONTROL_PERIOD),
                    end_warning(summary), profile_end_warning(summary) if tracking else None,
                    off_path_warning(summary) if tracking else None,
                    short,
                    stall_warning(summary) if tracking and short is None else None):
        if warning:
            print(f"ac2mpc: {warning}", file=sys.stderr)
    if args.json:
        print(json.dumps(summary))
    else:
        ground = summary["terrain"] if args.plant == "vehicle" else "no ground"
        print(f"{args.controller} on {args.plant} ({ground}): "
              f"{summary['sim_seconds']:.1f} s simulated in {summary['wall_seconds']:.2f} s; "
              f"final speed {summary['final_speed_mps']:.2f} m/s, gear {summary['final_gear']}, "
              f"distance {summary['distance_m']:.1f} m, speed RMS error "
              f"{summary['v_rms_error_mps']:.3f} m/s")
        print(f"wrote {out / 'trace.csv'}, {out / 'simulation.png'}, {out / 'summary.json'}")
    return 0


def cmd_wheel_test(args: argparse.Namespace) -> int:
    terrain = _terrain(args.terrain)
    if not isinstance(terrain, SoilParams):
        raise ParameterError(
            f"--terrain = {args.terrain!r}: the wheel rig needs a deformable soil "
            "(a preset terrain-1/2/3 or a .toml soil file)")
    r = wheel_test(terrain, args.load, args.slip, speed=args.speed, distance=args.distance)
    if args.json:
        print(json.dumps(r.to_dict()))
    else:
        rc = "n/a" if r.compaction_resistance_n is None else f"{r.compaction_resistance_n:.0f} N"
        print(f"{r.terrain}, load {r.load_n:.0f} N, slip {r.slip:.3f}: sinkage "
              f"{r.sinkage_m * 100:.2f} cm (Bekker rolling {r.bekker_rolling_sinkage_m * 100:.2f}"
              f" cm), drawbar pull {r.drawbar_pull_n:.0f} N, driving torque "
              f"{r.driving_torque_nm:.0f} N m, compaction resistance {rc} "
              f"(Bekker {r.bekker_compaction_resistance_n:.0f} N)")
    return 0


TRAIN_OPTIONS = {"learning_rate": "--learning-rate", "clip_range": "--clip-range",
                 "batch_size": "--batch-size", "rollout_steps": "--rollout-steps",
                 "n_epochs": "--epochs", "log_std_init": "--log-std-init", "envs": "--envs"}
"""``train``'s options by the :class:`TrainConfig` field each sets: its errors name the
option the user gave (or whose default is in effect), not the field."""


def _train_config(**fields) -> TrainConfig:
    try:
        return TrainConfig(**fields)
    except ParameterError as exc:
        names = re.compile(r"\b(" + "|".join(TRAIN_OPTIONS) + r")\b")
        raise ParameterError(names.sub(lambda m: TRAIN_OPTIONS[m.group(1)], str(exc))) \
            from None


def cmd_train(args: argparse.Namespace) -> int:
    resolve_terrain(args.terrain)  # fail early on a bad terrain
    overrides = {k: v for k, v in (("learning_rate", args.learning_rate),
                                   ("clip_range", args.clip_range),
                                   ("batch_size", args.batch_size),
                                   ("rollout_steps", args.rollout_steps),
                                   ("n_epochs", args.epochs),
                                   ("log_std_init", args.log_std_init)) if v is not None}
    cfg = _train_config(agent=args.controller, steps=args.steps, seed=args.seed,
                        recipe=args.recipe, base=args.base, compensate=args.compensate,
                        terrain=args.terrain, envs=args.envs, ppo_update=args.ppo_update,
                        tensorboard=args.tensorboard, progress_bar=not args.no_progress,
                        **overrides)
    r = train(cfg, args.out)
    s90, _ = steps_to_fraction(r.curve)
    out = Path(args.out)
    on = f" on {cfg.base}" if cfg.agent == "ac2mpc" else ""
    if cfg.compensate != "throttle":
        on += f", compensating {cfg.compensate}"
    done = r.already
    if done:
        what = "already trained"
    else:
        what = f"resumed from step {r.resumed_from}" if r.resumed_from else "trained"
        if r.resumed_from and r.resumed_from >= r.steps:  # stopped in its final writes
            what = "finished the outputs of a run already trained"
    whole = (f" (whole rollouts of {cfg.rollout_steps})" if r.steps != cfg.steps and not done
             else "")
    print(f"{args.controller}{on} (recipe {cfg.recipe}): {what} to {r.steps} steps{whole}, "
          f"{r.episodes} episodes in {r.wall_seconds:.1f} s; 90% of the final reward "
          + (f"at step {s90:.0f}" if math.isfinite(s90) else
             "not judged (too few episodes)" if r.episodes < 5 else "never reached"))
    print(f"{'holds' if done else 'wrote'} {out / UNDERTRAINED_POLICY}, {out / FINAL_POLICY}, "
          f"{out / CURVE_FILE}, {out / SUMMARY_FILE}, {out / 'training_curve.png'}")
    print(f"training {health_text(r.health)}")
    delivered = delivered_text(r.health, r.steps, cfg.agent, cfg.undertrained_steps)
    if delivered:
        print(delivered)
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from ac2mpc.agents.export import export_policy  # torch and onnxruntime: only here

    rec = export_policy(args.policy, args.out)
    out = Path(args.out)
    print(f"{rec['agent']} policy exported: {out / rec['policy_file']}, "
          f"{out / 'controller.json'}; ONNX and torch actions agree within "
          f"{rec['check']['max_action_difference']:.2g} on {rec['check']['observations']} "
          "observations")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    kw = {k: v for k, v in (("seeds", args.seeds), ("workers", args.workers),
                            ("executor", args.executor), ("recipe", args.recipe),
                            ("first_seed", args.first_seed)) if v is not None}
    cfg = ReproduceConfig.quick(**kw) if args.quick else ReproduceConfig(**kw)
    result = reproduce(cfg, args.out)
    out = Path(args.out)
    print(f"reproduction finished in {result['wall_seconds'] / 60:.1f} min: report "
          f"{out / 'summary.md'}, results {out / 'results.csv'}, figures {out / 'figures'}")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    path, profile = _path(args), resolve_profile(args.profile)
    controllers = (None if args.controllers is None
                   else [c.strip() for c in args.controllers.split(",") if c.strip()])
    check_path_start(path)  # before the warnings: a refusal is the only line
    for warning in (*start_warnings(path, profile),
                    *course_warnings(resolve_terrain(args.terrain))):
        print(f"ac2mpc: {warning}", file=sys.stderr)
    rows = evaluate(args.policies, args.terrain, args.profile, args.path, controllers,
                    args.duration, args.out, workers=args.workers)
    short, off = flagged_runs(rows, args.duration)
    if short:
        print(f"ac2mpc: warning: {len(short)} of {len(rows)} runs spent more than "
              f"{100 * SHORTFALL_WARNING:.0f}% of the time at full throttle "
              f"{SHORTFALL_SPEED:g} m/s or more below the reference ({', '.join(short[:4])}"
              f"{', ...' if len(short) > 4 else ''}): the vehicle cannot go that fast there, "
              "so their speed errors measure the vehicle, not the controllers",
              file=sys.stderr)
    if off:
        more = ", ..." if len(off) > 4 else ""
        print(f"ac2mpc: warning: {len(off)} of {len(rows)} runs left the path (largest lateral "
              f"error above {OFF_PATH_M:g} m: {', '.join(off[:4])}{more}): their speed errors "
              "are not those of following it", file=sys.stderr)
    beyond = beyond_ends_warning(rows, path.name, profile.name)
    if beyond:
        print(f"ac2mpc: {beyond}", file=sys.stderr)
    out = Path(args.out)
    print(f"{len(rows)} runs: {out / 'results.csv'}, {out / 'summary.md'}, "
          f"{out / 'figures' / 'custom.png'}")
    return 0


def _count(name: str, low: int = 1, high: int = 2**31 - 1):
    """An argparse type: an integer in [low, high], else a one-line error."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} = {text!r} is not an integer") from None
        if not low <= v <= high:
            raise argparse.ArgumentTypeError(f"{name} = {v} is outside the allowed range "
                                             f"[{low}, {high}]")
        return v

    parse.allowed = f"integers in [{low}, {high}]"
    return parse


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(
        prog="ac2mpc",
        description="Learning-compensated MPC of an off-road vehicle on deformable soil.")
    ap.add_argument("--version", action="version", version=f"ac2mpc {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sim = sub.add_parser("simulate", help="run a controller on the plant, write trace and figure")
    sim.add_argument("--controller", choices=CONTROLLERS,
                     default="open-loop")
    sim.add_argument("--policy", help="trained policy (.zip) for --controller ac|ac2mpc")
    sim.add_argument("--model", help="exported controller folder for --controller deployed")
    sim.add_argument("--plant", choices=PLANTS, default="vehicle",
                     help="the high-fidelity vehicle, or the MPC's own kinematic model (C1)")
    sim.add_argument("--profile", default="constant:3.0",
                     help="reference speed: constant:V | varying | FILE.csv (s_m,v_mps)")
    sim.add_argument("--path", default="straight",
                     help="straight | s-curve | tight-s-curve | FILE.csv (x_m,y_m) | "
                          "smoothed:SIGMA_M:PATH")
    sim.add_argument("--smooth-path", type=SMOOTH_PATH, default=None, metavar="SIGMA_M",
                     help=SMOOTH_PATH_HELP)
    sim.add_argument("--mpc-mode", choices=MPC_MODES, default=None,
                     help="one SQP iteration per step (rti, the default) or converged SQP")
    sim.add_argument("--qp-solver", choices=QP_SOLVERS, default=None,
                     help="the MPC's QP solver (default daqp)")
    sim.add_argument("--throttle", type=_finite("--throttle", 0.0, 1.0), default=0.0,
                     help="open loop: throttle pedal")
    sim.add_argument("--brake", type=_finite("--brake", 0.0, 1.0), default=0.0,
                     help="open loop: brake pedal")
    sim.add_argument("--steer", type=_finite("--steer", -STEERING.max_angle,
                                             STEERING.max_angle, unit="rad"), default=0.0,
                     help="steering angle to drive to [rad]")
    sim.add_argument("--start", type=_finite("--start", 0.0, None, unit="s"), default=0.0,
                     help="time at which the pedal is applied [s] (Chrono's runs: 0.5)")
    sim.add_argument("--terrain", help="terrain-1|terrain-2|terrain-3|rigid|mixed-course|"
                                       "FILE.toml (a soil or a course of [[segment]]s; "
                                       "--plant vehicle only, where it is required)")
    sim.add_argument("--duration", type=_finite("--duration", 0.0, 86400.0, low_open=True,
                                                unit="s"), required=True)
    sim.add_argument("--seed", type=_count("--seed", 0), default=0,
                     help="seed of the plant's random draws (its sensor noise, which this "
                          "command leaves off: runs are deterministic, whatever the seed)")
    sim.add_argument("--out", type=_folder("--out"), required=True, help="output folder")
    sim.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    sim.set_defaults(func=cmd_simulate)

    tr = sub.add_parser("train", help="train the AC or AC2MPC agent with PPO (resumable)")
    tr.add_argument("--controller", choices=AGENTS, required=True, help="the agent to train")
    tr.add_argument("--steps", type=_count("--steps"), required=True,
                    help="training steps (control steps of all environments together)")
    tr.add_argument("--seed", type=_count("--seed", 0), default=0, help="training seed")
    tr.add_argument("--recipe", choices=list(RECIPES), default="robust",
                    help="training recipe: robust, or the paper's exact settings")
    tr.add_argument("--base", choices=BASES, default=DEFAULT_BASE,
                    help="ac2mpc: the base controller whose throttle the agent corrects "
                         "(the paper: mpc)")
    tr.add_argument("--compensate", choices=COMPENSATE, default="throttle",
                    help="ac2mpc: what the agent corrects: the throttle (the paper), the "
                         "steering rate, or both (trains on curved paths, with 64x64 leaky "
                         "ReLU networks; give it about 60000 steps)")
    tr.add_argument("--out", type=_folder("--out"), required=True,
                    help="output folder (re-use it to resume)")
    tr.add_argument("--terrain", default="terrain-1", help="training terrain")
    tr.add_argument("--envs", type=_count("--envs"),
                    help="environments stepped together (the 300 rollout steps are shared "
                         "among them); default: the recipe's")
    tr.add_argument("--learning-rate", type=_finite("--learning-rate", 0.0, 1.0,
                                                    low_open=True),
                    help="learning rate at step 0; default: the recipe's (paper 0.01, robust "
                         "0.005)")
    tr.add_argument("--clip-range", type=_finite("--clip-range", 0.0, 1.0, low_open=True),
                    help="PPO clip range [default 0.2]")
    tr.add_argument("--batch-size", type=_count("--batch-size"),
                    help=f"minibatch [default {PAPER_ROLLOUT[1]}; {LATERAL_ROLLOUT[1]} with "
                    "--compensate steering|both]")
    tr.add_argument("--rollout-steps", type=_count("--rollout-steps"),
                    help="steps per rollout, all environments together [default "
                    f"{PAPER_ROLLOUT[0]}; {LATERAL_ROLLOUT[0]} with --compensate "
                    "steering|both]")
    tr.add_argument("--epochs", type=_count("--epochs"), help="epochs per update [default 10]")
    tr.add_argument("--log-std-init", type=_finite("--log-std-init", -5.0, 2.0),
                    help="initial log std of the policy's exploration noise [default -0.5]")
    tr.add_argument("--ppo-update", choices=PPO_UPDATES, default="kernel",
                    help="how each PPO update is computed: compiled (kernel) or SB3's own "
                         "arithmetic bit for bit (torch) [default kernel]")
    tr.add_argument("--tensorboard", help="write TensorBoard logs here (needs tensorboard)")
    tr.add_argument("--no-progress", action="store_true", help="no progress bar")
    tr.set_defaults(func=cmd_train)

    ex = sub.add_parser("export", help="export a trained policy to ONNX for deployment")
    ex.add_argument("--policy", required=True, help="trained policy (.zip)")
    ex.add_argument("--out", type=_folder("--out"), required=True,
                    help="output folder: policy.onnx, controller.json")
    ex.set_defaults(func=cmd_export)

    rp = sub.add_parser("reproduce", help="the paper's study over seeds: train, evaluate, "
                                          "report")
    rp.add_argument("--seeds", type=_count("--seeds"), help="training seeds [default 10]")
    rp.add_argument("--first-seed", type=_count("--first-seed", 0),
                    help="seeds first-seed .. first-seed + seeds - 1 [default 0]")
    rp.add_argument("--recipe", choices=list(RECIPES), help="training recipe [default robust]")
    rp.add_argument("--quick", action="store_true",
                    help="2 seeds, 5,000 training steps, 20 s runs: every output in minutes")
    rp.add_argument("--workers", type=_count("--workers", 1, MAX_WORKERS),
                    help="parallel jobs, at most the CPUs with --executor process [default "
                         "2, 1 on a one-CPU machine]; a resumption may use another count")
    rp.add_argument("--executor", choices=EXECUTORS, help="where jobs run [default process]")
    rp.add_argument("--out", type=_folder("--out"), required=True,
                    help="output folder (re-use it to resume)")
    rp.set_defaults(func=cmd_reproduce)

    ev = sub.add_parser("evaluate", help="evaluate controllers on your terrain and profile")
    ev.add_argument("--policies", required=True,
                    help="output folder of `ac2mpc reproduce` or `ac2mpc train`")
    ev.add_argument("--terrain", required=True,
                    help="terrain-1|terrain-2|terrain-3|rigid|mixed-course|FILE.toml (a soil "
                         "or a course)")
    ev.add_argument("--profile", default="constant:3.0",
                    help="reference speed: constant:V | varying | FILE.csv (s_m,v_mps)")
    ev.add_argument("--path", default="s-curve",
                    help="straight | s-curve | tight-s-curve | FILE.csv (x_m,y_m) | "
                         "smoothed:SIGMA_M:PATH")
    ev.add_argument("--smooth-path", type=SMOOTH_PATH, default=None, metavar="SIGMA_M",
                    help=SMOOTH_PATH_HELP)
    ev.add_argument("--controllers", help="comma-separated, of " + ",".join(EVALUATED)
                    + f" [default: {', '.join(BASELINES)} and every policy found under "
                      "--policies]")
    ev.add_argument("--duration", type=_finite("--duration", 0.0, 3600.0, low_open=True,
                                                unit="s"), default=30.0)
    ev.add_argument("--workers", type=_count("--workers", 1, MAX_WORKERS),
                    help="parallel runs, at most the CPUs [default 2, 1 on a one-CPU machine]")
    ev.add_argument("--out", type=_folder("--out"), required=True,
                    help="output folder (re-use it to resume, or to add controllers; other "
                         "settings are refused)")
    ev.set_defaults(func=cmd_evaluate)

    wt = sub.add_parser("wheel-test", help="single rigid wheel at fixed slip on a soil")
    wt.add_argument("--terrain", required=True, help="terrain-1|terrain-2|terrain-3|FILE.toml")
    wt.add_argument("--load", type=_finite("--load", 0.0, 1e6, low_open=True, unit="N"),
                    required=True, help="vertical load [N]")
    wt.add_argument("--slip", type=_finite("--slip", -1.0, 1.0), required=True,
                    help="slip: 1 - v/(omega r) when driving, omega r/v - 1 when braking "
                         "(-1: a locked wheel)")
    wt.add_argument("--speed", type=_finite("--speed", 0.0, 30.0, low_open=True, unit="m/s"),
                    default=1.0, help="peripheral speed of the wheel when driving [m/s]")
    wt.add_argument("--distance", type=_finite("--distance", 1.0, 1000.0, unit="m"),
                    default=6.0, help="length of the run [m]")
    wt.add_argument("--json", action="store_true", help="print the result as one JSON object")
    wt.set_defaults(func=cmd_wheel_test)
    return ap


RESUMABLE = ("train", "reproduce", "evaluate")
"""The commands that pick an interrupted run up where it stopped."""

EXTRA_OF = {"torch": "train", "stable_baselines3": "train", "onnxruntime": "deploy",
            "onnx": "export"}
"""The optional packages (pyproject.toml's extras) a command may need."""


def _terminate(signum, frame):
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate)  # SIGTERM stops like Ctrl-C
    try:
        args = parser.parse_args(argv)
        return int(args.func(args))
    except KeyboardInterrupt:
        command = next((a for a in (argv if argv is not None else sys.argv[1:])
                        if not a.startswith("-")), "")
        again = ("re-run the same command to resume" if command in RESUMABLE
                 else "re-run the same command to start it again")
        print(f"ac2mpc: interrupted; {again}", file=sys.stderr)
        return 130
    except ModuleNotFoundError as exc:
        extra = EXTRA_OF.get((exc.name or "").split(".")[0])
        if extra is None:
            raise
        print(f"ac2mpc: error: this needs {exc.name}: pip install 'ac2mpc[{extra}]'",
              file=sys.stderr)
        return 2
    except ParameterError as exc:
        print(f"ac2mpc: error: {exc}", file=sys.stderr)
        return 2
    except DivergenceError as exc:  # physics, not usage: its own exit status
        print(f"ac2mpc: error: {exc}", file=sys.stderr)
        return 3
    except WorkerLost as exc:
        print(f"ac2mpc: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        if exc.filename is None:  # not about a file the user named
            raise
        # a path the system refuses (a name over 255 bytes, a folder where a file is
        # expected, no permission): the path and the system's reason, as for bad input
        print(f"ac2mpc: error: {exc.filename!s}: {exc.strerror or exc}", file=sys.stderr)
        return 2


def entry() -> None:
    """The ``ac2mpc`` command: :func:`main`, then the process's exit with its status. Once
    ``main`` has returned its work is done and written, so an interrupt that comes while
    the interpreter shuts down (torch's and numba's exit handlers take a moment) is
    ignored: it once turned a finished training's status into 130 (SIGINT) or -15
    (SIGTERM), as if it had been cut short."""
    code = main()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    sys.exit(code)


if __name__ == "__main__":
    entry()
