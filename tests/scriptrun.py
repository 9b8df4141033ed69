"""Run a project script as its own process, as ``subprocess.run([sys.executable, script, *args])`` does, minus
the interpreter's ~2 s of importing torch, scipy and Hydra each time.

The tests run the scripts well over a hundred times (every bad-input case is a run). Here one server process per
test process imports the heavy modules once, and each run is a ``fork`` of it that sets ``sys.argv``, the working
directory and the environment, points its file descriptors 1 and 2 at files, and executes the script as
``__main__`` (``runpy.run_path``). The run is a separate process like any other: its exit status, its stdout and
stderr and the files it writes are its own, and its interpreter state starts from the server's, which has only
imported modules and filled numba's type registries (no tensor op, no thread pool, no Hydra run). A command that is not a ``.py`` file, or an
environment that differs from the server's in a variable read at interpreter or library start-up (``PYTHON*``,
``NUMBA_*``, ``OMP_*``, ...), runs through ``subprocess.run`` instead.

``LUGRE_TESTS_NO_FORK=1`` sends every run through ``subprocess.run``.
"""
from __future__ import annotations

import atexit
import json
import os
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

# variables read when an interpreter or a library starts: a run with other values needs a fresh interpreter
STARTUP_PREFIXES = ("PYTHON", "NUMBA_", "OMP_", "MKL_", "OPENBLAS_", "TORCH_", "CUDA_", "LD_", "MPLBACKEND")
PREIMPORT = ("numpy", "scipy.signal", "scipy.io", "scipy.integrate", "torch", "numba", "omegaconf", "hydra",
             "hydra.core.config_store", "lugre_torch", "lugre_torch.cli.config", "lugre_torch.cli.store",
             "matplotlib.pyplot", "tqdm", "torch.utils.tensorboard",
             # torch imports it on the first call of any function it wraps with _disable_dynamo (torch.func.jvp,
             # the optimizers, the prims): 1.4 s and ~800 modules (sympy, torch.distributed) per training run
             "torch._dynamo")
SERVER_ENV = {k: v for k, v in os.environ.items() if k not in ("PYTHONWARNINGS", "HYDRA_FULL_ERROR")}


def _startup_env(env: dict[str, str]) -> dict[str, str]:
    """The variables a fresh interpreter would differ by (PYTHONWARNINGS: each run applies its own)."""
    return {k: v for k, v in env.items() if k.startswith(STARTUP_PREFIXES) and k != "PYTHONWARNINGS"}


class _Client:
    """The server of this test process (started on first use, ended at exit)."""

    def __init__(self) -> None:
        self.proc: subprocess.Popen | None = None
        self.lock = threading.Lock()

    def start(self) -> subprocess.Popen:
        if self.proc is None or self.proc.poll() is not None:
            self.proc = subprocess.Popen([sys.executable, "-u", __file__], stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, env=SERVER_ENV, text=True)
            atexit.register(self.stop)
        return self.proc

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.stdin.close()
            self.proc.wait(timeout=30)

    def request(self, message: dict) -> dict:
        with self.lock:
            proc = self.start()
            proc.stdin.write(json.dumps(message) + "\n")
            proc.stdin.flush()
            line = proc.stdout.readline()
        if not line:
            raise RuntimeError("tests/scriptrun.py: the script server ended")
        return json.loads(line)


_CLIENT = _Client()


def run(cmd: list[str], cwd: str | Path | None = None, env: dict[str, str] | None = None,
        timeout: float | None = None) -> subprocess.CompletedProcess:
    """``subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)`` for
    ``cmd = [sys.executable, script.py, *args]`` (see the module docstring)."""
    env = dict(os.environ if env is None else env)
    forkable = (len(cmd) >= 2 and cmd[0] == sys.executable and str(cmd[1]).endswith(".py")
                and _startup_env(env) == _startup_env(SERVER_ENV) and not os.environ.get("LUGRE_TESTS_NO_FORK"))
    if not forkable:
        return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    with tempfile.TemporaryDirectory() as tmp:
        out, err = Path(tmp) / "stdout", Path(tmp) / "stderr"
        reply = _CLIENT.request({"argv": [str(c) for c in cmd[1:]], "cwd": str(cwd or os.getcwd()), "env": env,
                                 "stdout": str(out), "stderr": str(err), "timeout": timeout})
        stdout = out.read_text(errors="replace") if out.exists() else ""
        stderr = err.read_text(errors="replace") if err.exists() else ""
    if reply.get("timed_out"):
        raise subprocess.TimeoutExpired(cmd, timeout, output=stdout, stderr=stderr)
    return subprocess.CompletedProcess(cmd, reply["returncode"], stdout, stderr)


def _child(message: dict) -> int:
    """In the forked process: become ``python script args...`` and return its exit status."""
    import runpy
    import traceback

    os.setpgid(0, 0)  # its own process group, so a timeout ends the workers it starts too
    os.chdir(message["cwd"])
    os.environ.clear()
    os.environ.update(message["env"])
    if os.environ.get("PYTHONWARNINGS"):  # as the interpreter applies it at start-up (-W options first)
        import warnings
        sys.warnoptions[:] = [w for w in os.environ["PYTHONWARNINGS"].split(",") if w]
        warnings._processoptions(sys.warnoptions)
    for fd, path in ((1, message["stdout"]), (2, message["stderr"])):
        f = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(f, fd)
        os.close(f)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)  # not the server's request pipe
    os.close(null)
    script = os.path.abspath(message["argv"][0])
    sys.argv = list(message["argv"])
    sys.path[0] = os.path.dirname(script)  # as `python script.py` sets it
    code = 0
    try:
        runpy.run_path(script, run_name="__main__")
    except SystemExit as exc:  # the interpreter's own rules for the exit status
        if exc.code is None:
            code = 0
        elif isinstance(exc.code, int):
            code = exc.code
        else:
            print(exc.code, file=sys.stderr)
            code = 1
    except BaseException:  # noqa: BLE001 - an uncaught exception: its traceback and status 1, as Python does
        traceback.print_exc()
        code = 1
    try:
        import atexit as _atexit
        import threading as _t
        # as at an interpreter's exit: threading's own exit hooks (concurrent.futures and loky stop their
        # executors there), the non-daemon threads joined, then the atexit handlers
        _t._shutdown()
        _atexit._run_exitfuncs()
        sys.stdout.flush()
        sys.stderr.flush()
    finally:
        os._exit(code & 0xFF)


def _serve() -> None:
    import importlib
    import signal
    import time

    for name in PREIMPORT:
        importlib.import_module(name)
    # numba's typing and lowering registries, which its first compiled call in a process fills (0.17 s; no
    # thread starts: the threading layer is started by the first parallel kernel)
    from numba.core.registry import cpu_target
    cpu_target.typing_context.refresh()
    cpu_target.target_context.refresh()
    for line in sys.stdin:
        message = json.loads(line)
        pid = os.fork()
        if pid == 0:
            _child(message)
        deadline = None if message["timeout"] is None else time.monotonic() + message["timeout"]
        timed_out = False
        while True:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                break
            if deadline is not None and time.monotonic() > deadline:
                timed_out = True
                try:
                    os.killpg(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                _, status = os.waitpid(pid, 0)
                break
            time.sleep(0.01)
        code = os.waitstatus_to_exitcode(status)
        sys.stdout.write(json.dumps({"returncode": code, "timed_out": timed_out}) + "\n")
        sys.stdout.flush()


if __name__ == "__main__":
    _serve()
