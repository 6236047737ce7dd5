"""pixelpilot's command line: a thin layer over the library.

    pixelpilot train    [--config FILE] [--set KEY=VALUE ...] [--out DIR | --resume DIR]
    pixelpilot evaluate --run DIR [--episodes N] [--seed N] [--epsilon E]
    pixelpilot run      TASK [--out DIR] [--config FILE] [--set KEY=VALUE ...]
    pixelpilot attack   --run DIR --out DIR [--attack SPEC ...] [--episodes N] [--defense detector]
                        [--compare VANILLA_RUN_OR_ATTACK_OUT]
    pixelpilot defend   --run DIR --defense SPEC [--defense SPEC] --out DIR [--set defense.KEY=VALUE]
    pixelpilot export   --run DIR --out FILE.onnx
    pixelpilot serve    --model FILE.onnx [--source 0] [--send udp://HOST:PORT|dali://HOST:PORT|mavlink+udp://HOST:PORT]
    pixelpilot sweep    (--config FILE | --task NAME) --grid KEY=[V1,V2] [--seeds 0-4] --out DIR
                        [--scheduler none|asha|median] [--address HOST:PORT]
    pixelpilot detect   train|eval --out DIR [--fold K] [--config FILE] [--set task.detector.KEY=VALUE ...]
    pixelpilot envs

Errors the user can fix print one line and exit with status 2.
"""

from __future__ import annotations

import argparse
import errno
import json
import os
import signal
import sys
from pathlib import Path

import pixelpilot.core.gl  # noqa: F401  (before any task imports mujoco: the offscreen GL backend)
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.streams import ensure_standard_streams
from pixelpilot.core.trust import ALLOW_VAR, trust_all_code
from pixelpilot.robustness.grid import AttackGrid
from pixelpilot.sweeps import SweepOptions, run_sweep
from pixelpilot.tasks import commands
from pixelpilot.tasks.registry import TaskOptions, cli_overrides, task_summaries
from pixelpilot.tasks.runner import run_task


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, help="YAML config file")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value, e.g. --set agent.gamma=0.98 (repeatable)")
    p.add_argument("--seed", type=int, help="same as --set train.seed=N")
    p.add_argument("--device", choices=["auto", "cpu", "cuda"], help="same as --set train.device=...")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _trust(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trust-code", action="store_true",
                   help=f"let the run's config import code outside pixelpilot and gymnasium (network.name or env.id "
                        f"'module:...'); or allow single modules with {ALLOW_VAR}=mod1,mod2 (see docs/trust.md)")


def _overrides(args) -> list[str]:
    return cli_overrides(args.overrides, args.seed, args.device)


def _add_train(sub) -> None:
    p = sub.add_parser("train", help="train a DQN agent from a config")
    _common(p)
    p.add_argument("--out", type=Path, help="run folder (default runs/<config name>)")
    p.add_argument("--resume", type=Path, metavar="DIR", help="continue a killed run from its last checkpoint")
    _trust(p)


def _add_evaluate(sub) -> None:
    p = sub.add_parser("evaluate", help="evaluate a trained run; writes metrics.json into the run")
    p.add_argument("--run", type=Path, required=True, metavar="DIR")
    p.add_argument("--episodes", type=int)
    p.add_argument("--seed", type=int)
    p.add_argument("--epsilon", type=float)
    p.add_argument("--checkpoint", choices=["latest", "best"], default="latest",
                   help="best: the weights of the best periodic evaluation (eval.interval > 0)")
    p.add_argument("--device", choices=["auto", "cpu", "cuda"], default="cpu")
    p.add_argument("--force", action="store_true", help="replace a metrics.json in the run that evaluate did not write")
    p.add_argument("--video", type=int, metavar="N", help="also write the first N episodes as H.264 MP4s (and GIFs) "
                   "into RUN/videos: the sensors, the world's view, the action, the reward, the metrics")
    _trust(p)


def _add_run(sub) -> None:
    tasks = "\n".join(f"  {name:20s}{line}" for name, line in sorted(task_summaries().items()))
    p = sub.add_parser("run", help="run a task end to end: train, evaluate, report",
                       description="Run a task end to end: load and check its config, train into OUT/run (or "
                       "resume it: rerun the same command after a kill; a finished run is only re-evaluated), pick "
                       "the checkpoint, evaluate, write OUT/metrics.json and OUT/report.md.",
                       epilog=f"tasks:\n{tasks}", formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("task", help="one of the tasks listed below")
    _common(p)
    p.add_argument("--out", type=Path, help="output folder (default runs/<task>)")
    p.add_argument("--dream", action="store_true", help="(navigation) train with dream worlds too")
    p.add_argument("--force", action="store_true", help="write into an --out folder this task did not make")


def _add_attack(sub) -> None:
    p = sub.add_parser("attack", help="evaluate a trained run under attacks (paper 004); writes metrics.json, "
                       "report.md and figures into --out")
    p.add_argument("--run", type=Path, required=True, metavar="DIR")
    p.add_argument("--attack", dest="attacks", action="append", default=[], metavar="SPEC",
                   help="e.g. dos:schedule=duty,duty=0.5 or pgd:eps=4/255,steps=10 (repeatable; "
                        "none: the default grid, see pixelpilot.robustness.spec)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument("--episodes", type=int, help="episodes per attack (default 10), seeds seed..seed+N-1")
    p.add_argument("--seed", type=int, help="first episode seed (default: the run's eval.seed)")
    p.add_argument("--checkpoint", choices=["latest", "best"], help="default: best if the run has one")
    p.add_argument("--defense", metavar="SPEC", help="detector[:fallback=hold|K]: replay/freeze detector")
    p.add_argument("--no-sensor-table", action="store_true", help="skip the per-sensor DoS/replay grid")
    p.add_argument("--device", choices=["auto", "cpu", "cuda"], default="cpu")
    p.add_argument("--env", dest="env_overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a kwarg of the run's evaluation env (repeatable), e.g. aeb=false: a driving run "
                        "attacked without the car's emergency braking, as the driving task's study does")
    p.add_argument("--compare", type=Path, metavar="DIR",
                   help="a vanilla run (or its attack --out folder): run the same grid on it too and write "
                        "OUT/comparison.md (vanilla vs this run: %% of clean kept, the 80%% goal)")
    p.add_argument("--force", action="store_true", help="write into an --out folder that attack did not make")
    p.add_argument("--video", type=int, metavar="N", help="also write OUT/videos: clean beside attacked on the first N "
                   "seeds (each --attack given, or the default grid's 3 most damaging), GIFs in report.md")
    _trust(p)


def _add_defend(sub) -> None:
    p = sub.add_parser("defend", help="retrain a defended copy of a run (same config and budget + a training "
                       "defense), comparable with it under pixelpilot attack")
    p.add_argument("--run", type=Path, required=True, metavar="DIR", help="the vanilla run")
    p.add_argument("--defense", dest="defenses", action="append", default=[], metavar="SPEC",
                   help="augment[:dos,noise,occlude,freeze,pixel,dos_hold] or "
                        "adversarial[:eps=4/255,steps=3,fraction=0.5,alpha=A,start_step=N] (repeatable)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="defense.KEY=VALUE",
                   help="e.g. --set 'defense.augment=[\"noise:std=16\"]' (only defense.* keys)")
    _trust(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_export(sub) -> None:
    p = sub.add_parser("export", help="write a run's greedy Q-network for the field (ONNX, with its observation "
                       "spec and action names as metadata)")
    p.add_argument("--run", type=Path, required=True, metavar="DIR")
    p.add_argument("--format", default="onnx", choices=["onnx"])
    p.add_argument("--out", type=Path, required=True, metavar="FILE.onnx")
    p.add_argument("--checkpoint", choices=["latest", "best"], help="default: best if the run has one")
    p.add_argument("--force", action="store_true", help="replace an existing --out file")
    _trust(p)


def _add_serve(sub) -> None:
    p = sub.add_parser("serve", help="drive an exported model from a camera or a video file (onnxruntime); "
                       "prints one action per frame")
    p.add_argument("--model", type=Path, required=True, metavar="FILE.onnx")
    p.add_argument("--source", default="0", help="camera index (0) or a video file")
    p.add_argument("--max-frames", type=int, help="stop after N frames (default: until the source ends)")
    p.add_argument("--send", metavar="udp://HOST:PORT", help="also send each decision to a rig "
                   "(udp://HOST:PORT: one JSON datagram each; tcp://HOST:PORT: one line each on a stream; "
                   "dali://HOST:PORT: the lamps' DAPC levels via a daliserver bridge; mavlink+udp://HOST:PORT: "
                   "body-frame setpoints to a guided vehicle; see docs/rigs.md)")
    p.add_argument("--lamps", metavar="A,B", help="dali://: the two lamps' short addresses 0-63 or groups g0-g15")


def _add_sweep(sub) -> None:
    p = sub.add_parser("sweep", help="a grid of settings x seeds on Ray Tune; every trial a run folder, a table and "
                       "plot of the final metric per setting with 95%% CIs over seeds")
    p.add_argument("--config", type=Path, help="a run config (trained as pixelpilot train does); with --task, "
                   "replaces the task's config")
    p.add_argument("--task", help="sweep what a task trains (any task of `pixelpilot run --help`), each trial scored "
                   "by the task's own evaluation and metric; no report")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=[V1,V2,...]",
                   help="values of a config key (repeatable: the settings are the product); or the config's sweep: grid")
    p.add_argument("--seeds", help="0-4, 0,3,7 or 2 (default: the sweep: section's, else 0)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="the sweep's folder; rerun to resume")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value for every trial (repeatable)")
    p.add_argument("--scheduler", choices=["none", "asha", "median"], help="stop weak trials early (default none)")
    p.add_argument("--address", help="a Ray cluster (HOST:PORT, ray://HOST:10001 or auto); default: Ray on this machine")
    p.add_argument("--cpus-per-trial", type=float, help="CPUs Ray reserves per trial (default 1)")
    p.add_argument("--metric", help="the table's number from each trial's metrics.json (default mean_return, or "
                   "the task's headline number with --task, e.g. in_zone_fraction)")
    p.add_argument("--quiet", action="store_true", help="no Tune progress tables")


def _add_detect(sub) -> None:
    p = sub.add_parser("detect", help="train or evaluate the robot's detector (paper 003) on one fold of the robot "
                       "task's rendered data; writes metrics.json (mAP@0.5, recall@0.5, precision, FPS)")
    p.add_argument("action", choices=["train", "eval"])
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument("--fold", type=int, default=0, help="the held-out fold (default 0)")
    p.add_argument("--config", type=Path, help="YAML config file (default: the robot task's)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value, e.g. --set task.detector.iterations=200 (repeatable)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pixelpilot", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for add in (_add_train, _add_evaluate, _add_run, _add_attack, _add_defend, _add_export, _add_serve, _add_sweep,
                _add_detect):
        add(sub)
    sub.add_parser("envs", help="list pixelpilot's registered environments")
    return parser


def cmd_train(args) -> int:
    result = commands.train_command(args.config, _overrides(args), args.out, args.resume, args.quiet)
    print(json.dumps({"run_dir": str(result.run_dir), "env_steps": result.env_steps,
                      "wall_clock_s": round(result.wall_clock_s, 2)}))
    return 0


def cmd_evaluate(args) -> int:
    print(json.dumps(commands.evaluate_command(args.run, args.episodes, args.seed, args.epsilon, args.device,
                                               args.checkpoint, force=args.force, video=args.video)))
    return 0


def cmd_run(args) -> int:
    out = args.out or Path("runs") / args.task
    opts = TaskOptions(out=out, config=args.config, overrides=list(args.overrides), seed=args.seed,
                       device=args.device, quiet=args.quiet, extra={"dream": args.dream})
    metrics = run_task(args.task, opts, force=args.force)
    print(f"wrote {out}/metrics.json and {out}/report.md")
    headline = {k: v for k, v in metrics.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
    print(json.dumps(dict(list(headline.items())[:12])))
    return 0


def cmd_attack(args) -> int:
    grid = AttackGrid(specs=list(args.attacks), episodes=args.episodes, seed=args.seed, checkpoint=args.checkpoint,
                      defense=args.defense, per_sensor=not args.no_sensor_table, device=args.device,
                      video=commands.check_video(args.video))
    if args.compare is not None:
        if args.env_overrides:
            raise PixelpilotError("--env with --compare: the vanilla grid may be a saved one without it; "
                                  "pass --env without --compare")
        summary = commands.attack_compare_command(args.run, args.compare, args.out, grid, force=args.force)
        print(f"wrote {args.out}/metrics.json, {args.out}/report.md and {args.out}/comparison.md")
    else:
        summary = commands.attack_command(args.run, args.out, grid, force=args.force, env_overrides=args.env_overrides)
        print(f"wrote {args.out}/metrics.json and {args.out}/report.md")
    print(json.dumps(summary))
    return 0


def cmd_defend(args) -> int:
    result = commands.defend_command(args.run, args.defenses, args.out, overrides=args.overrides, quiet=args.quiet)
    print(json.dumps({"run_dir": str(result.run_dir), "env_steps": result.env_steps,
                      "wall_clock_s": round(result.wall_clock_s, 2)}))
    return 0


def cmd_export(args) -> int:
    print(json.dumps(commands.export_command(args.run, args.format, args.out, args.checkpoint, args.force)))
    return 0


def cmd_serve(args) -> int:
    commands.serve_command(args.model, args.source, args.max_frames, args.send, args.lamps)
    return 0


def cmd_sweep(args) -> int:
    summary = run_sweep(SweepOptions(out=args.out, config=args.config, task=args.task, grid=args.grid, seeds=args.seeds,
                                     overrides=args.overrides, scheduler=args.scheduler, address=args.address,
                                     cpus_per_trial=args.cpus_per_trial, quiet=args.quiet, metric=args.metric))
    print(f"wrote {args.out}/results.md, results.csv, results.json and final_metric.png")
    print(json.dumps(summary))
    if summary["errored"]:
        print(f"pixelpilot: {summary['errored']} trial(s) failed (first: {summary['first_error']}); fix it and rerun "
              "the same command to run them again", file=sys.stderr)
        return 1
    if summary["scheduler"] == "none" and summary["finished"] < summary["trials"]:  # e.g. Ctrl-C: Tune stops
        print(f"pixelpilot: {summary['trials'] - summary['finished']} of {summary['trials']} trials did not finish "
              "(interrupted); rerun the same command to resume them", file=sys.stderr)
        return 130
    return 0


def cmd_detect(args) -> int:
    opts = TaskOptions(out=args.out, config=args.config, overrides=list(args.overrides), quiet=args.quiet)
    metrics = commands.detect_command(args.action, opts, args.fold)
    print(f"wrote {args.out}/metrics.json")
    print(json.dumps({k: metrics[k] for k in ("map50", "recall50", "precision50", "fps_1_thread", "fps_2_threads")}))
    return 0


def cmd_envs(args) -> int:
    for env_id, entry, vec in commands.list_envs():
        print(f"{env_id:32s} {entry}{'  (native batch)' if vec else ''}")
    return 0


def _standard_streams() -> None:
    """Closed descriptors got /dev/null when pixelpilot was imported (pixelpilot.core.streams); here the
    rest of what the machine may do to a command line tool."""
    ensure_standard_streams()
    # a file-size limit (ulimit -f) kills the process with SIGXFSZ by default: get EFBIG (a one-line error) instead
    if hasattr(signal, "SIGXFSZ"):
        try:
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        except ValueError:  # not the main thread (main() called from a library's worker)
            pass


def _check_paths(args) -> None:
    """Paths that are not UTF-8 (bytes from another encoding): refused before any work, since the run's
    logs (TensorBoard's) and reports cannot name them."""
    for name, value in vars(args).items():
        if isinstance(value, Path):
            try:
                str(value).encode("utf-8")
            except UnicodeEncodeError as exc:
                raw = os.fsencode(value)
                shown = raw.decode("utf-8", "backslashreplace")  # the bad bytes as \xff: printable anywhere
                bad = raw[len(str(value)[:exc.start].encode("utf-8", "surrogateescape"))]
                raise PixelpilotError(f"--{name.replace('_', '-')} {shown}: the path is not UTF-8 text (byte "
                                      f"0x{bad:02x}); rename it, or choose a UTF-8 path")


def _error(text: str) -> None:
    """One line on stderr (if stderr is gone or full, the exit status still says it)."""
    try:
        print(f"pixelpilot: error: {' '.join(text.splitlines())}", file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass


_OS_FIX = {errno.ENOSPC: "free disk space or write elsewhere", errno.EDQUOT: "free space in your quota",
           errno.EFBIG: "the file-size limit (ulimit -f) is too small for it: raise it or write less",
           errno.EROFS: "the file system is read-only: write elsewhere",
           errno.EACCES: "fix the permissions or write elsewhere", errno.ENAMETOOLONG: "choose a shorter path"}


def _os_error(exc: OSError) -> str:
    where = exc.filename if exc.filename is not None else "a file"
    code = errno.errorcode.get(exc.errno, "") if exc.errno else ""
    what = f"{code}: {exc.strerror}" if code and exc.strerror else (exc.strerror or type(exc).__name__)
    fix = _OS_FIX.get(exc.errno, "free disk space, fix the permissions or choose a shorter or other path")
    return f"cannot write or read {where} ({what}); {fix}"


def _broken_pipe() -> int:
    """The reader of stdout went away (``| head``): stop quietly, as command-line tools do."""
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, sys.stdout.fileno())  # so the flush at exit does not fail again
    except (OSError, ValueError, AttributeError):  # no descriptor under this stdout: nothing to flush at exit
        pass
    return 128 + signal.SIGPIPE


def main(argv: list[str] | None = None) -> int:
    _standard_streams()
    args = build_parser().parse_args(argv)
    if getattr(args, "trust_code", False):
        trust_all_code()
    try:
        _check_paths(args)
        status = {"train": cmd_train, "evaluate": cmd_evaluate, "run": cmd_run, "attack": cmd_attack,
                  "defend": cmd_defend, "export": cmd_export, "serve": cmd_serve, "sweep": cmd_sweep,
                  "detect": cmd_detect, "envs": cmd_envs}[args.command](args)
        sys.stdout.flush()  # a reader gone (| head) is found here, not in the interpreter's last flush
        return status
    except PixelpilotError as exc:
        _error(str(exc))  # always one line
        return 2
    except BrokenPipeError:
        return _broken_pipe()
    except OSError as exc:  # the file system said no: a full disk, a file-size limit, a read-only or too long path
        _error(_os_error(exc))
        return 2
    except KeyboardInterrupt:
        print("pixelpilot: interrupted; resume with --resume (train) or the same command (run)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
