"""Fast process starts: a fork server that has already imported what the processes import.

A fresh interpreter per process pays 0.2-0.6 s of CPU importing numpy, python-can, cantools and
vilrt before its own set-up: ~4 s of the ~6.5 s of CPU a bench stack takes to start on one CPU,
paid again by every restart. The supervisor starts one fork server per instance
(`python -P -m vilrt.core.forkserver`); it imports the entry modules of the enabled processes
once and then forks every process from that state on request.

How a process becomes the supervisor's own child: the server forks an intermediate, which forks
the process and exits at once. The supervisor is a child subreaper (PR_SET_CHILD_SUBREAPER) while
it waits for the reply, so when the intermediate exits the kernel re-parents the process to the
supervisor. From then on the supervisor waits for it, signals it and reads its exit status as it
would a `subprocess.Popen` child (`ForkedProcess`), and the runner's PR_SET_PDEATHSIG watches the
supervisor. The process waits until it is re-parented before it runs `vilrt.core.runner.main`.

Protocol, one request at a time on a socket pair: the server says {"ready": true} once its
imports are done; then a JSON line {"argv", "log", "parent"} in, {"pid"} or {"error"} out. The
server exits when the supervisor closes its end, and with the supervisor (PR_SET_PDEATHSIG).
Whatever goes wrong with the server (it cannot start, it died, a reply is late or malformed, the
process was not re-parented), the supervisor logs it, kills the server and starts processes with
`subprocess.Popen` for the rest of the run: a broken server costs start-up time, never a run. A
restart waits at most FORK_TIMEOUT_S for the server. A process forked after the supervisor gave
up on its request is not re-parented to it, and exits without running.
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import importlib
import json
import logging
import os
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

log = logging.getLogger("vilrt.core.forkserver")

PR_SET_PDEATHSIG = 1
PR_SET_NAME = 15
PR_SET_CHILD_SUBREAPER = 36
READY_TIMEOUT_S = 30.0  # the server's imports, on a loaded 1-CPU machine (at start-up only)
FORK_TIMEOUT_S = 2.0  # a fork takes milliseconds: the supervisor's loop never waits longer on a restart
REPARENT_TIMEOUT_S = 5.0
_libc = ctypes.CDLL(None, use_errno=True)


class ForkServerError(RuntimeError):
    """The fork server could not start a process (the supervisor falls back to Popen)."""


def _prctl(option: int, arg: int) -> None:
    if _libc.prctl(option, arg, 0, 0, 0) != 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))


class ForkedProcess:
    """A process forked by the server and re-parented to the supervisor: the part of the
    `subprocess.Popen` interface the supervisor uses (pid, returncode, poll, wait, signals)."""

    def __init__(self, pid: int, args: list[str]):
        self.pid = pid
        self.args = args
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:  # reaped elsewhere: its status is gone
                self.returncode = 255
                return self.returncode
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(self.args, timeout)
            time.sleep(0.002)
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:  # never signal a pid that may have been reused
            os.kill(self.pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


class ForkServer:
    """The supervisor's side: start the server, ask it for processes, close it."""

    def __init__(self, popen: subprocess.Popen, sock: socket.socket):
        self._popen = popen
        self._sock = sock
        self._buffer = b""
        self._ready = False

    @classmethod
    def start(cls, namespace: str, modules: list[str], log_path: Path) -> ForkServer:
        """Start the server; it imports `modules` at once and opens `log_path` (appending) with the
        first request, so it may start before the run directory exists (and before the
        supervisor's pre-flight, which a bad config ends with nothing created)."""
        ours, theirs = socket.socketpair()
        cmd = [sys.executable, "-P", "-m", "vilrt.core.forkserver", "--namespace", namespace,
               "--fd", str(theirs.fileno()), "--preload", ",".join(modules), "--log", str(log_path)]
        popen = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                 pass_fds=(theirs.fileno(),))
        theirs.close()
        return cls(popen, ours)

    def spawn(self, argv: list[str], log_path: Path) -> ForkedProcess:
        """Fork what `python -m vilrt.core.runner ARGV` would run, its output appended to `log_path`."""
        if not self._ready:
            self._reply(READY_TIMEOUT_S)  # {"ready": true}
            self._ready = True
        request = {"argv": argv, "log": str(log_path), "parent": os.getpid()}
        try:
            _prctl(PR_SET_CHILD_SUBREAPER, 1)  # the intermediate exits before the reply: we adopt the process
        except (OSError, AttributeError) as exc:  # not Linux
            raise ForkServerError(f"cannot become a child subreaper ({exc})") from None
        try:
            self._sock.sendall(json.dumps(request).encode() + b"\n")
            reply = self._reply(FORK_TIMEOUT_S)
        except OSError as exc:
            raise ForkServerError(f"the fork server is gone ({exc})") from None
        finally:
            _prctl(PR_SET_CHILD_SUBREAPER, 0)
        if "pid" not in reply:
            raise ForkServerError(f"the fork server could not fork: {reply.get('error', reply)}")
        process = ForkedProcess(int(reply["pid"]), argv)
        try:  # ours? (a process that already exited is reaped here, and its status kept)
            pid, status = os.waitpid(process.pid, os.WNOHANG)
        except ChildProcessError:
            raise ForkServerError(f"process {process.pid} was not re-parented to the supervisor") from None
        if pid:
            process.returncode = os.waitstatus_to_exitcode(status)
        return process

    @property
    def pid(self) -> int:
        return self._popen.pid

    def _reply(self, timeout_s: float) -> dict:
        deadline = time.monotonic() + timeout_s
        while b"\n" not in self._buffer:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self._sock], [], [], left)[0]:
                raise ForkServerError(f"no reply from the fork server within {timeout_s:g} s")
            data = self._sock.recv(4096)
            if not data:
                raise ForkServerError(f"the fork server exited (status {self._popen.poll()})")
            self._buffer += data
        line, _, self._buffer = self._buffer.partition(b"\n")
        try:
            reply = json.loads(line)
        except ValueError:
            raise ForkServerError(f"malformed reply from the fork server: {line[:80]!r}") from None
        if not isinstance(reply, dict):
            raise ForkServerError(f"malformed reply from the fork server: {line[:80]!r}")
        return reply

    def close(self) -> None:
        self._sock.close()  # the server sees EOF and exits at once; a stalled one is killed
        try:
            self._popen.wait(timeout=0.5)
        except subprocess.TimeoutExpired:
            self._popen.kill()
            self._popen.wait()


# --- the server ---------------------------------------------------------------------------------

def _fork(request: dict, conn: socket.socket) -> dict | None:
    """Fork the requested process twice; returns the request in the process, None in the server."""
    read_end, write_end = os.pipe()
    sys.stdout.flush()
    sys.stderr.flush()
    intermediate = os.fork()
    if intermediate == 0:
        code = 0
        try:
            os.close(read_end)
            process = os.fork()
            if process == 0:
                os.close(write_end)
                return request
            os.write(write_end, b"%d" % process)
        except BaseException:  # noqa: BLE001  (the intermediate must exit whatever happens)
            code = 1
        os._exit(code)
    os.close(write_end)
    with os.fdopen(read_end, "rb") as pipe:
        data = pipe.read()
    os.waitpid(intermediate, 0)
    reply = {"pid": int(data)} if data.isdigit() else {"error": "the intermediate process failed to fork"}
    conn.sendall(json.dumps(reply).encode() + b"\n")
    return None


def _become_process(request: dict, conn: socket.socket) -> int:
    """In the forked process: detach from the server, wait to be re-parented, run the runner."""
    conn.close()
    os.setsid()  # as Popen(start_new_session=True): a Ctrl-C on the terminal goes to the supervisor only
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    null = os.open(os.devnull, os.O_RDONLY)
    out = os.open(request["log"], os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    os.dup2(null, 0)
    os.dup2(out, 1)
    os.dup2(out, 2)
    os.close(null)
    os.close(out)
    deadline = time.monotonic() + REPARENT_TIMEOUT_S
    while os.getppid() != request["parent"]:
        if time.monotonic() > deadline:
            print(f"fork server: not re-parented to the supervisor {request['parent']}", file=sys.stderr)
            return 2
        time.sleep(0.0002)
    argv = [str(a) for a in request["argv"]]
    if "--process" in argv[:-1]:  # the name `top` shows (ps shows the server's command line)
        _libc.prctl(PR_SET_NAME, ctypes.c_char_p(f"vilrt-{argv[argv.index('--process') + 1]}"[:15].encode()), 0, 0, 0)
    sys.argv = ["vilrt.core.runner", *argv]
    from vilrt.core import runner

    runner.exit_now(runner.main(argv))
    return 0  # not reached


def _log_to(path: Path) -> None:
    """The server's stdout and stderr from now on: `path`, appended to."""
    sys.stdout.flush()
    sys.stderr.flush()
    out = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    os.dup2(out, 1)
    os.dup2(out, 2)
    os.close(out)


def serve(conn: socket.socket, modules: list[str], log_path: Path) -> int:
    failures = []  # a module that fails here is imported (and its error reported) by its process
    for module in modules:
        try:
            importlib.import_module(module)
        except Exception as exc:  # noqa: BLE001
            failures.append(f"fork server: preloading {module} failed ({type(exc).__name__}: {exc})")
    gc.freeze()  # what the imports made is never collected in the processes: its pages stay shared
    conn.sendall(b'{"ready": true}\n')
    buffer, logging_to_file = b"", False
    while True:
        data = conn.recv(65536)
        if not data:  # the supervisor closed its end: leave at once (tearing down every module took ~0.1 s)
            sys.stderr.flush()
            os._exit(0)
        buffer += data
        while b"\n" in buffer:
            line, _, buffer = buffer.partition(b"\n")
            try:
                request = json.loads(line)
                if not isinstance(request, dict) or not isinstance(request.get("argv"), list):
                    raise ValueError("not a request")
                request["parent"] = int(request["parent"])
                str(request["log"])
            except (ValueError, KeyError, TypeError) as exc:
                conn.sendall(json.dumps({"error": f"malformed request ({exc})"}).encode() + b"\n")
                continue
            if not logging_to_file:  # the first request: the run directory exists now
                logging_to_file = True
                try:
                    _log_to(log_path)
                except OSError:  # no log (its directory is gone): serve on, silent
                    pass
                for failure in failures:
                    print(failure, file=sys.stderr, flush=True)
            if _fork(request, conn) is not None:
                return _become_process(request, conn)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="vilrt.core.forkserver")
    parser.add_argument("--namespace", required=True, help="the instance (shown in ps; the server serves only it)")
    parser.add_argument("--fd", type=int, required=True, help="the socket shared with the supervisor")
    parser.add_argument("--preload", default="", help="modules to import before serving (comma-separated)")
    parser.add_argument("--log", type=Path, required=True, help="the server's log, opened with the first request")
    args = parser.parse_args(argv)
    try:
        _prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the supervisor's to handle
    conn = socket.socket(fileno=args.fd)
    return serve(conn, [m for m in args.preload.split(",") if m], args.log)


if __name__ == "__main__":
    sys.exit(main())
