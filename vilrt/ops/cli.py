"""The `vilrt` command.

    vilrt start   [--config F] [--duration S] [--laps N] [--no-dashboard] [--fast] [--namespace N] [--foxglove [PORT]]
    vilrt dash    [--namespace N]         live dashboard of a running instance (e e-stop, r reset, q quit)
    vilrt status  [--namespace N]         process table of a running instance
    vilrt topics  [--namespace N]         every topic's rate, age of last record, drops
    vilrt echo TOPIC [--count K] [--namespace N]   print records as they arrive
    vilrt estop   [--reason R] | --reset  latch (or reset) the e-stop of a running instance
    vilrt clean   [--namespace N] [--dry-run]   remove what crashed instances left in /dev/shm
    vilrt sim-server [--config etc/sim_server.toml] [flags of vilrt.sim.server_main]
    vilrt report RUN.mcap [--out DIR] [--json] [--x time|position] [--lap-m L] [--no-plots]
    vilrt track survey RUN.mcap [...] --out mycar/tracks/NAME/ a track from recorded RTK fixes
    vilrt calibrate pedals|fuel|battery RUN.mcap [...] --out FILE   fit from recorded drives
    vilrt campaign FILE [--jobs N] [--backend local|ray] [--address ADDR] [--out DIR] | --report DIR [--jobs N]
    vilrt soak    [--duration 1h] [--fast [--workers N]] [--seed N] [--fault-interval S] [--faults K,..] [--config F] [--namespace N] [--run-dir D]

Exit status: 0 success (for `start`: a clean run, stopped by the operator, its duration or its scenario's end), 1 a
failure at run time or an unclean run (a process given up or failing at shutdown, a critical
process restarted, the e-stop latched for a fault), 2 bad usage, a bad config file (file and
dotted key on stderr) or a path that cannot be read or written (the path on stderr), 3 no running
instance to attach to (`NoInstance`).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from rich.console import Console

from vilrt.argtypes import positive, seconds, whole
from vilrt.config import ConfigError, load_runtime
from vilrt.control.following_params import CONTROLLER_SPELLINGS, controller_kind
from vilrt.core.estop import CommandQueueError, ask, send_command
from vilrt.formatting import table_console
from vilrt.ops import calibrate_command, track_command
from vilrt.output_paths import output_problem
from vilrt.shm.instance import InstanceRunning, NoInstance, read_manifest
from vilrt.shm.namespace import Namespace, StaleObjectError
EXIT_OK, EXIT_FAIL, EXIT_USAGE, EXIT_NO_INSTANCE = 0, 1, 2, 3
RESET_ANSWER_S = 5.0  # how long `vilrt estop --reset` waits for the supervisor's answer
ECHO_CHECK_S = 0.5  # how often `vilrt echo`, waiting for a record, checks that the instance still runs


def _namespace(args: argparse.Namespace) -> str:
    if args.namespace:
        return args.namespace
    return load_runtime(args.config).instance.namespace


def start_overrides(args: argparse.Namespace) -> list[str]:
    """`vilrt start`'s config overrides: the `--set` ones, then those its options stand for."""
    overrides = list(args.set)
    if args.track is not None:
        overrides.append(f"experiment.track={json.dumps(args.track)}")
    controller = None if args.controller is None else controller_kind(args.controller)
    for key, value in (("scenario", args.scenario), ("controller", controller), ("vehicle", args.vehicle)):
        if value is not None:
            overrides.append(f"experiment.{key}={json.dumps(value)}")
    if args.laps is not None:  # the scenario (drive cycle or ring) ends after this many ego laps
        overrides += [f"sim_server.drive_cycle.laps={args.laps}", "sim_server.drive_cycle.passes=0",
                      f"sim_server.sumo.laps={args.laps}"]
    if args.fast:
        overrides.append('clock.mode="lockstep"')
    if args.workers is not None:
        overrides.append(f"clock.lockstep_workers={args.workers}")
    if args.fused:
        overrides.append('clock.lockstep_processes="fused"')
    if args.foxglove is not None:
        overrides.append("process.foxglove.enabled=true")
        if args.foxglove >= 0:  # a port was given (0: any free port)
            overrides.append(f"foxglove.port={args.foxglove}")
    return overrides


def cmd_start(args: argparse.Namespace) -> int:
    from vilrt.core.supervisor import Supervisor

    overrides = start_overrides(args)
    config, duration_s = args.config, args.duration
    if args.from_recording is not None:
        config, recorded, recorded_duration_s = _restore(args)
        overrides = [*recorded, *overrides]
        if duration_s is None:
            duration_s = recorded_duration_s
    runtime = load_runtime(config, tuple(overrides))
    if args.fused and runtime.clock.mode != "lockstep":
        print("vilrt: --fused runs the processes' loops in lock-step: add --fast", file=sys.stderr)
        return EXIT_USAGE
    if (taken := _foxglove_port_taken(runtime)) is not None:
        print(f"vilrt: the Foxglove bridge cannot listen on {taken}; give another --foxglove PORT (0: any free port)",
              file=sys.stderr)
        return EXIT_FAIL
    sup = Supervisor(runtime, namespace=args.namespace, duration_s=duration_s,
                     run_dir=Path(args.run_dir) if args.run_dir else None)
    console = Console(stderr=True)
    live = not args.no_dashboard and sys.stdout.isatty()
    try:
        _log_to(sup.run_dir / "supervisor.log", also_stderr=not live)
    except OSError as exc:
        print(f"vilrt: cannot create the run directory: {exc}", file=sys.stderr)
        return EXIT_USAGE
    sup.start()
    console.print(f"vilrt: instance '{sup.ns.name}' started, {len(sup.children)} processes, "
                  f"{runtime.clock.mode} clock{', fused into the supervisor' if sup.fused else ''}, logs in {sup.run_dir}",
                  highlight=False, soft_wrap=True)  # the path whole on its line, to copy and grep
    view = _dashboard_client(sup.ns.name, sup.cpu_claim) if live else None
    clean = sup.run()
    if view:
        status = _end_client(view)
        if status not in (0, -signal.SIGINT):
            console.print(f"vilrt: the dashboard failed (exit {status}, see its output); the instance ran on without it")
    console.print(f"vilrt: stopped ({sup.stop_reason}); shutdown "
                  + ("clean" if clean else "NOT clean: " + "; ".join(sup.problems)), highlight=False, soft_wrap=True)
    return EXIT_OK if clean else EXIT_FAIL


def _foxglove_port_taken(runtime) -> str | None:
    """"HOST:PORT: why" when the enabled Foxglove bridge's fixed port cannot be bound now (taken by
    another program), else None: said before anything starts, not as a bridge given up after
    three restarts. Port 0 (any free port) always binds."""
    fox = runtime.foxglove
    if fox.port == 0 or not any(p.name == "foxglove" for p in runtime.enabled_processes()):
        return None
    try:
        with socket.create_server((fox.host, fox.port)):  # SO_REUSEADDR, as the bridge binds
            return None
    except OSError as exc:
        return f"{fox.host}:{fox.port}: {exc.strerror or exc}"


def _restore(args: argparse.Namespace) -> tuple[Path, tuple[str, ...], float | None]:
    """The config file, overrides and duration cap of the recording `--from` names, its files
    restored into a directory of their own under the run directory's parent, created once the
    recording is read."""
    from vilrt.analysis.provenance import restore

    if args.config is not None:
        raise ConfigError(args.from_recording, "", "either --from or --config", "both (the recording holds its config)")
    into = Path(args.run_dir or os.environ.get("VILRT_RUN_DIR", "runs")) / f"from-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}"
    try:
        return restore(Path(args.from_recording), into)
    except (ValueError, KeyError) as exc:
        raise ConfigError(args.from_recording, "", "a recording with vilrt.inputs metadata", str(exc)) from None


def _log_to(path: Path, also_stderr: bool) -> None:
    """Supervisor log: always a file in the run directory, and stderr unless the live view is on."""
    path.parent.mkdir(parents=True, exist_ok=True)
    handlers: list[logging.Handler] = [logging.FileHandler(path)]
    if also_stderr:
        handlers.append(logging.StreamHandler())
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s", handlers=handlers)


def _dashboard_client(namespace: str, cpu_claim) -> subprocess.Popen:
    """The dashboard of `vilrt start`: `vilrt dash --stop-on-quit` in a process of its own on this
    terminal (rendering never shares the supervisor's GIL; `q` sends the supervisor a stop). A
    failing dashboard never stops the instance. `-P`: this installation's vilrt, not the cwd's.
    It takes no lock-step turns, so it runs on any CPU, not on the instance's (`cpu_claim`)."""
    view = subprocess.Popen([sys.executable, "-P", "-m", "vilrt.ops.cli", "dash", "--namespace", namespace, "--stop-on-quit"])
    if cpu_claim is not None and cpu_claim.cpus:
        os.sched_setaffinity(view.pid, cpu_claim.allowed_cpus)
    return view


def _end_client(view: subprocess.Popen, grace_s: float = 5.0) -> int:
    """Exit status of the dashboard client, which leaves by itself once the instance is gone."""
    try:
        return view.wait(grace_s)
    except subprocess.TimeoutExpired:
        view.terminate()
        return view.wait()


def _attach(args: argparse.Namespace):
    from vilrt.ops.attach import Instance

    return Instance(_namespace(args))


def cmd_status(args: argparse.Namespace) -> int:
    from vilrt.ops.status_view import status_view

    inst = _attach(args)
    console = table_console()
    console.print(status_view(inst, console.width))
    return EXIT_OK


def cmd_topics(args: argparse.Namespace) -> int:
    from vilrt.ops.attach import topics_table

    table_console().print(topics_table(_attach(args)))
    return EXIT_OK


def cmd_echo(args: argparse.Namespace) -> int:
    from vilrt.ops.attach import record_to_dict

    inst = _attach(args)
    reader = inst.reader(args.topic)
    printed = 0
    checked = time.monotonic()
    try:
        while args.count is None or printed < args.count:
            rec = reader.next()
            if rec is None:
                if time.monotonic() - checked > ECHO_CHECK_S:  # nothing new: is the instance still there?
                    inst.check_running()  # NoInstance: exit 3
                    checked = time.monotonic()
                time.sleep(0.005)
                continue
            print(json.dumps(record_to_dict(rec)), flush=True)
            printed += 1
    except KeyboardInterrupt:
        pass
    if reader.lost:
        print(f"# {reader.lost} records lost (echo was lapped)", file=sys.stderr)
    return EXIT_OK


def cmd_dash(args: argparse.Namespace) -> int:
    from vilrt.ops.dashboard import run_dash

    return run_dash(_namespace(args), stop_on_quit=args.stop_on_quit)


def cmd_estop(args: argparse.Namespace) -> int:
    ns = Namespace(_namespace(args))
    read_manifest(ns)  # NoInstance (exit 3) unless the instance's supervisor is alive
    if not args.reset:
        send_command(ns, {"cmd": "estop", "reason": args.reason, "source": "cli"})
        print(f"vilrt: e-stop request sent to '{ns.name}'")
        return EXIT_OK
    answer = ask(ns, {"cmd": "reset", "source": "cli"}, RESET_ANSWER_S)
    if answer is None:
        read_manifest(ns)  # exit 3 if the instance stopped meanwhile
        print(f"vilrt: the supervisor of '{ns.name}' did not answer the reset within {RESET_ANSWER_S:.0f} s", file=sys.stderr)
        return EXIT_FAIL
    if not answer["ok"]:
        print(f"vilrt: e-stop reset refused by '{ns.name}': {answer['reason']}", file=sys.stderr)
        return EXIT_FAIL
    print(f"vilrt: e-stop reset in '{ns.name}'")
    return EXIT_OK


def cmd_clean(args: argparse.Namespace) -> int:
    """`vilrt clean`: remove what crashed instances left in /dev/shm; namespaces in use (a live supervisor,
    live `vilrt_shm` bus nodes) are left alone."""
    from rich.table import Table

    from vilrt.core.stale import namespaces_present, remove, survey

    found = [survey(name) for name in ([args.namespace] if args.namespace else namespaces_present())]
    found = [f for f in found if f.objects or not f.stale]
    console = table_console()
    if not found:
        console.print(f"vilrt clean: namespace {args.namespace!r} has no objects left" if args.namespace else
                      "vilrt clean: no vilrt namespace has objects in /dev/shm (or /dev/mqueue)")
        return EXIT_OK
    table = Table(title="vilrt namespaces in /dev/shm (objects: shared memory, semaphores, lock, command queue)")
    for column in ("namespace", "state", "objects", "tmpfs", "action"):
        table.add_column(column, justify="right" if column in ("objects", "tmpfs") else "left")
    removed_bytes = removed_namespaces = 0
    refused = []
    for f in found:
        if not f.stale:
            action = "left alone"
        elif args.dry_run:
            action = "would remove"
        else:
            try:
                remove(f.namespace)
                action = "removed"
                removed_bytes += f.tmpfs_bytes
                removed_namespaces += 1
            except InstanceRunning:  # a supervisor started in it meanwhile
                action = "left alone (started meanwhile)"
            except StaleObjectError as exc:
                action = "not all removed"
                refused.append(str(exc))
        state = "stale" if f.stale else f"in use: {f.owner}"
        table.add_row(f.namespace, state, str(f.objects), f"{f.tmpfs_bytes / 2**20:.1f} MiB", action)
    console.print(table)
    if not args.dry_run:
        console.print(f"removed {removed_namespaces} stale namespace(s), {removed_bytes / 2**20:.1f} MiB")
    for message in refused:
        print(f"vilrt: {message}", file=sys.stderr)
    if args.namespace and not found[0].stale:
        print(f"vilrt: namespace '{args.namespace}' is in use ({found[0].owner}); stop it first", file=sys.stderr)
        return EXIT_FAIL
    return EXIT_FAIL if refused else EXIT_OK


def cmd_sim_server(argv: list[str]) -> int:
    """`vilrt sim-server`: the simulation server program (`vilrt.sim.server_main`, its own flags and `--config`)."""
    from vilrt.sim.server_main import main as server_main

    return server_main(argv)


def cmd_report(args: argparse.Namespace) -> int:
    """`vilrt report`: the paper's metrics of a recording (table or JSON on stdout) and PNG plots."""
    from vilrt.analysis.report import RecordingError, load_run, metrics, plot, render_table

    if args.out is not None and not args.no_plots and (problem := output_problem(args.out, directory=True)):
        print(f"vilrt: report: {problem}", file=sys.stderr)
        return EXIT_USAGE
    try:
        run = load_run(args.recording)
    except RecordingError as exc:
        print(f"vilrt: {exc}", file=sys.stderr)
        return EXIT_USAGE
    result = metrics(run, lap_length_m=args.lap_m)
    try:
        plots = [] if args.no_plots else plot(run, args.out or run.path.parent, x_axis=args.x, lap_length_m=args.lap_m)
    except OSError as exc:
        print(f"vilrt: cannot write the plots: {exc}", file=sys.stderr)
        return EXIT_FAIL
    if args.json:
        print(json.dumps(result.to_dict() | {"plots": [str(p) for p in plots]}, indent=2))
    else:
        console = table_console()
        console.print(render_table(result))
        for path in plots:
            console.print(f"plot: {path}", highlight=False, soft_wrap=True)
    return EXIT_OK


def cmd_campaign(args: argparse.Namespace) -> int:
    """`vilrt campaign`: a campaign file's runs (local pool or Ray), resumable, to tables and figures."""
    from vilrt.ops.campaign_command import rebuild_report, run_campaign

    if args.report is not None:
        try:
            return rebuild_report(args.report, table_console(), args.jobs)
        except FileNotFoundError as exc:
            print(f"vilrt: {exc}", file=sys.stderr)
            return EXIT_USAGE
    if args.file is None:
        print("vilrt: campaign: give a campaign FILE (etc/campaigns/*.toml) or --report DIR", file=sys.stderr)
        return EXIT_USAGE
    if args.address is not None and args.backend != "ray":
        print("vilrt: campaign: --address is the Ray cluster's: give it with --backend ray", file=sys.stderr)
        return EXIT_USAGE
    out = args.out or Path("runs") / "campaigns" / args.file.stem
    return run_campaign(args.file, out, args.jobs, args.backend, args.address, table_console())


def cmd_soak(args: argparse.Namespace) -> int:
    """`vilrt soak`: the bench stack under randomized fault injection; 1 on any unexpected reaction."""
    from vilrt.soak.run import SoakOptions, run_soak
    from vilrt.soak.schedule import parse_kinds

    try:
        kinds = parse_kinds(args.faults)
    except ValueError as exc:
        print(f"vilrt: {exc}", file=sys.stderr)
        return EXIT_USAGE
    opts = SoakOptions(duration_s=args.duration, fast=args.fast, seed=args.seed, interval_s=args.fault_interval,
                       namespace=args.namespace or "vilrt-soak", config=args.config, kinds=kinds,
                       **({"run_dir": Path(args.run_dir)} if args.run_dir else {}))
    return run_soak(opts, table_console())


def _namespace_arg(text: str) -> str:
    """--namespace: the characters a shared-memory name allows."""
    try:
        return Namespace(text).name
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


class _SubcommandParser(argparse.ArgumentParser):
    """A subcommand's parser that refuses arguments it does not know itself, with its own usage:
    argparse hands a subcommand's unknown arguments up to the top-level parser, whose error would
    show `vilrt`'s usage instead of the subcommand's."""

    def parse_known_args(self, args=None, namespace=None):
        namespace, extras = super().parse_known_args(args, namespace)
        if extras:
            self.error(f"unrecognized arguments: {' '.join(extras)}")
        return namespace, extras


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vilrt", description="Vehicle-in-the-Loop runtime")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_SubcommandParser)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--config", type=Path, default=None, help="runtime config (default: etc/vilrt.toml)")
        p.add_argument("--namespace", "-n", type=_namespace_arg, default=None,
                       help="instance namespace (default: from the config)")

    p = sub.add_parser("start", help="start and supervise every process of the config")
    common(p)
    p.add_argument("--duration", type=seconds, default=None, help="stop after S seconds, or 30m, 1h (simulated with --fast)")
    p.add_argument("--laps", type=whole(1, "laps"), default=None,
                   help="the scenario ends after N laps of the ego, a drive cycle looped until then (default: "
                        "sim_server.toml: a drive cycle after one pass of its modified cycle, the microsimulation "
                        "after 6 laps)")
    p.add_argument("--no-dashboard", action="store_true", help="log to stderr instead of showing the dashboard")
    p.add_argument("--fast", action="store_true", help="lock-step simulated clock, as fast as the CPUs allow")
    turns = p.add_mutually_exclusive_group()  # fused turns are taken one at a time, in one process
    turns.add_argument("--workers", type=int, default=None, metavar="N",
                       help="lock-step: up to N turns side by side where processes do not interact, on N CPUs, with the "
                            "same topics (clock.lockstep_workers; pays off with the SUMO ring, not on a drive cycle)")
    turns.add_argument("--fused", action="store_true",
                       help="lock-step: every process's loop inside the supervisor's process, turn after turn, with the "
                            "same topics and no hand-overs (clock.lockstep_processes; 1.3-1.5x faster measured, no process "
                            "isolation)")
    p.add_argument("--run-dir", default=None, help="where run logs go (default: ./runs or $VILRT_RUN_DIR)")
    p.add_argument("--scenario", choices=("us06", "udds", "microsim"), help="traffic: drive cycle or SUMO ring")
    p.add_argument("--controller", choices=CONTROLLER_SPELLINGS,
                   help="car-following controller of the planner (the paper's name or the config's)")
    p.add_argument("--vehicle", choices=("icev", "ev"), help="simulated vehicle, pedal maps and OBD set-up")
    p.add_argument("--track", help="a surveyed track: tracks/NAME of the config directory (vilrt track survey) or a directory path (default: the paper's stadium)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one key of any config file (repeatable), e.g. --set experiment.plan_max_age_s=0.3, "
                        "--set controllers.mpc_u.q_a=3000, --set sim_server.sumo.num_cavs=5")
    p.add_argument("--foxglove", nargs="?", type=int, const=-1, default=None, metavar="PORT",
                   help="run the Foxglove WebSocket bridge (port default: [foxglove] port, 8765)")
    p.add_argument("--from", dest="from_recording", type=Path, default=None, metavar="RUN.mcap",
                   help="re-run a recording's exact configuration (its files and overrides; further options apply on top)")
    p.set_defaults(func=cmd_start)

    p = sub.add_parser("status", help="process table of a running instance")
    common(p)
    p.set_defaults(func=cmd_status)

    p = sub.add_parser("topics", help="topics of a running instance: rates, ages, drops")
    common(p)
    p.set_defaults(func=cmd_topics)

    p = sub.add_parser("echo", help="print a topic's records as JSON lines as they arrive")
    common(p)
    p.add_argument("topic", help="a topic of the instance, e.g. ego.state (`vilrt topics` lists them)")
    p.add_argument("--count", type=whole(1, "records"), default=None, metavar="K",
                   help="stop after K >= 1 records (default: until Ctrl-C)")
    p.set_defaults(func=cmd_echo)

    p = sub.add_parser("dash", help="live dashboard of a running instance (e: e-stop, r: reset, q: quit)")
    common(p)
    p.add_argument("--stop-on-quit", action="store_true", help="q also stops the instance (as in `vilrt start`)")
    p.set_defaults(func=cmd_dash)

    p = sub.add_parser("estop", help="latch (or --reset) the e-stop of a running instance")
    common(p)
    p.add_argument("--reason", default="operator e-stop (vilrt estop)",
                   help="why, as the e-stop records it (default: %(default)s)")
    p.add_argument("--reset", action="store_true", help="reset a latched e-stop once its cause cleared")
    p.set_defaults(func=cmd_estop)

    p = sub.add_parser("report", help="the paper's metrics and plots of a recording (RUN.mcap)")
    p.add_argument("recording", type=Path, help="an MCAP recording, e.g. runs/<run>/recording.mcap")
    p.add_argument("--out", type=Path, default=None, help="directory for the PNG plots (default: next to the recording)")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON instead of a table")
    p.add_argument("--x", choices=("time", "position"), default="time", help="x axis of the plots")
    p.add_argument("--lap-m", type=positive("metres"), default=None,
                   help="lap length [m] > 0 for the per-lap table (default: from the config)")
    p.add_argument("--no-plots", action="store_true", help="metrics only")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("soak", help="long bench run with randomized fault injection and a summary")
    common(p)
    p.add_argument("--duration", type=seconds, default="1h", help="run length: 1h, 30m, 600s, 600 (simulated with --fast)")
    p.add_argument("--fast", action="store_true", help="lock-step simulated clock, as fast as the CPUs allow")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="lock-step: up to N turns side by side where processes do not interact, on N CPUs, with the "
                        "same topics (clock.lockstep_workers; pays off with the SUMO ring, not on a drive cycle)")
    p.add_argument("--seed", type=int, default=None, help="seed of the fault schedule (default: random, printed)")
    p.add_argument("--fault-interval", type=seconds, default=20.0, help="minimum seconds between faults (> 0)")
    p.add_argument("--faults", default="kill,stall,pause,link-outage,bus-outage,nan-sensors,bad-can,bad-udp,"
                   "forged-v2sim-jump,forged-sim2v-jump,forged-takeover,forged-vehicle",
                   help="comma-separated fault kinds to draw from (default: the whole catalogue)")
    p.add_argument("--run-dir", default=None, help="where the run goes (default: ./runs or $VILRT_RUN_DIR)")
    p.set_defaults(func=cmd_soak)

    p = sub.add_parser("campaign", help="run a campaign file's experiment matrix (local pool or Ray), resumable")
    p.add_argument("file", type=Path, nargs="?", help="campaign file, e.g. etc/campaigns/paper.toml")
    p.add_argument("--jobs", type=whole(1, "workers"), default=None, help="runs at a time, and recordings read at a time for the figures (default: the CPUs this process may use)")
    p.add_argument("--backend", choices=("local", "ray"), default="local", help="local process pool or Ray tasks")
    p.add_argument("--address", default=None, help="with --backend ray: address of an existing cluster, HOST:PORT (default: start a local Ray)")
    p.add_argument("--out", type=Path, default=None, help="results directory (default: runs/campaigns/<file name>)")
    p.add_argument("--report", type=Path, default=None, metavar="DIR",
                   help="rebuild tables.md and the figures of a finished campaign directory, run nothing")
    p.set_defaults(func=cmd_campaign)

    p = sub.add_parser("clean", help="remove the shared memory that crashed instances left (running ones are left alone)")
    p.add_argument("--namespace", "-n", type=_namespace_arg, default=None,
                   help="only this namespace (default: every vilrt namespace in /dev/shm)")
    p.add_argument("--dry-run", action="store_true", help="list what would be removed, remove nothing")
    p.set_defaults(func=cmd_clean)

    track_command.add_parser(sub)
    calibrate_command.add_parser(sub)

    sub.add_parser("sim-server", add_help=False,
                   help="the simulation server (drive-cycle or SUMO world); see `vilrt sim-server --help`")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        if argv[:1] == ["sim-server"]:
            return cmd_sim_server(argv[1:])
        args = build_parser().parse_args(argv)
        return args.func(args)
    except ConfigError as exc:
        print(f"vilrt: config error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except (InstanceRunning, CommandQueueError, StaleObjectError) as exc:
        print(f"vilrt: {exc}", file=sys.stderr)
        return EXIT_FAIL
    except NoInstance as exc:
        print(f"vilrt: {exc}", file=sys.stderr)
        return EXIT_NO_INSTANCE
    except (FileNotFoundError, NotADirectoryError, IsADirectoryError, PermissionError) as exc:  # a path given
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"vilrt: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyError as exc:
        print(f"vilrt: {exc.args[0]}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
