"""Compiled evaluation of the numeric CasADi functions: C code generation and the system C compiler.

CasADi evaluates an SX function in its virtual machine (VM), one instruction at a time.  The
functions the solves spend their time in (one collocation interval with its Jacobian, one RK4
substep of the verification, the right-hand side of the defect) are small, fixed for a problem
and called over and over; generated as C by ``CodeGenerator`` and compiled with the system
compiler they evaluate 4-5x faster (``docs/benchmarks.md``).  A :class:`Kernel` holds one of them
and evaluates it by the fastest implementation available *now*:

* its shared library from the compile cache if present (loaded in milliseconds, checked against
  the VM at one point first: a stale or corrupt entry is deleted and rebuilt);
* else the VM; in mode ``auto`` (the default) a background compile starts once the kernels of
  a :class:`KernelGroup` have spent ``KINETIC_BVP_COMPILE_AFTER`` seconds (default 1) in the VM,
  so a one-off solve never waits for the compiler, and never pays more for it than the VM time
  it has already spent; the compile runs in a detached process (it finishes, and fills the cache,
  even if this process ends first), and the kernels switch to it when it is there.

Environment: ``KINETIC_BVP_COMPILE`` = ``auto`` | ``sync`` (compile at first use and wait: for
benchmarks and tests) | ``off`` (the VM only); ``KINETIC_BVP_CACHE_DIR`` (default: the user's
cache folder, ``$XDG_CACHE_HOME`` or ``~/.cache`` on Linux, ``~/Library/Caches`` on macOS,
``%LOCALAPPDATA%`` on Windows, then ``kinetic_bvp/compiled``); ``CC`` (the compiler command; default
gcc, cc or clang on the PATH).  Without a compiler the VM is used and one line says so.

Cache entries are named by the kernel's name and a hash of its generated code, the CasADi version,
the compiler command and flags and the platform: a changed formula is a new entry, never a stale
one.  Nothing is written inside the package or the repository.
"""
from __future__ import annotations

import hashlib
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np

ENV_MODE, ENV_DIR, ENV_AFTER = "KINETIC_BVP_COMPILE", "KINETIC_BVP_CACHE_DIR", "KINETIC_BVP_COMPILE_AFTER"
MODES = ("auto", "sync", "off")
#: -O1: as fast as -O2 and -O3 on these functions (measured on the incline's interval Jacobian:
#: 1.27, 0.96, 1.29 ms over 50 intervals) at about half the compile time (1.6 s against 3.0, 2.7)
CFLAGS = ("-O1", "-shared", "-fPIC")
_POLL_S = 0.25          # how often a kernel waiting for a background compile looks for it
_notices: set = set()


def mode() -> str:
    m = os.environ.get(ENV_MODE, "auto").strip().lower() or "auto"
    if m not in MODES:
        raise ValueError(f"environment variable {ENV_MODE}={m!r}: allowed values are {', '.join(MODES)}")
    return m


def compile_after_s() -> float:
    v = os.environ.get(ENV_AFTER, "1.0")
    try:
        s = float(v)
    except ValueError:
        raise ValueError(f"environment variable {ENV_AFTER}={v!r}: a number of seconds >= 0 is expected") from None
    if not s >= 0.0:
        raise ValueError(f"environment variable {ENV_AFTER}={v!r}: a number of seconds >= 0 is expected")
    return s


def cache_dir() -> Path:
    """The compile cache: ``$KINETIC_BVP_CACHE_DIR``, else the user's cache folder / kinetic_bvp/compiled."""
    if os.environ.get(ENV_DIR):
        return Path(os.environ[ENV_DIR]).expanduser()
    if sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches"
    elif os.name == "nt":
        base = Path(os.environ.get("LOCALAPPDATA", Path.home() / "AppData" / "Local"))
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "kinetic_bvp" / "compiled"


def compiler() -> list | None:
    """The C compiler command (``$CC``, else gcc, cc or clang on the PATH), or None."""
    if os.environ.get("CC"):
        cmd = shlex.split(os.environ["CC"])
        return cmd if cmd and shutil.which(cmd[0]) else None
    for name in ("gcc", "cc", "clang"):
        path = shutil.which(name)
        if path:
            return [path]
    return None


def notice(text: str) -> None:
    """One line on stderr, once per process and text."""
    if text not in _notices:
        _notices.add(text)
        print(f"kinetic_bvp: {text}", file=sys.stderr)


def generated_source(f: ca.Function) -> str:
    """The C source of ``f`` (CasADi's code generator, no header, one exported function).  No
    derivatives: with the forward and reverse-over-forward derivatives of the incline's stacked
    one-interval function the source grew from 86 kB to 1 MB and its compile from 0.85 to 10.5 s, for
    no gain in the stress run (723 s without, 726 s with)."""
    cg = ca.CodeGenerator(f"{f.name()}.c", {"with_header": False})
    cg.add(f)
    return cg.dump()


def check_inputs(f: ca.Function, seed: int = 20261223) -> list:
    """Dense inputs of f in [0.5, 1.5], reproducible: where a compiled kernel is checked against the VM."""
    rng = np.random.default_rng(seed)
    return [rng.uniform(0.5, 1.5, f.size_in(i)) for i in range(f.n_in())]


def agrees(vm: ca.Function, ext: ca.Function) -> bool:
    """Whether ``ext`` gives ``vm``'s outputs (sparsity and values to 1e-9 relative) at :func:`check_inputs`."""
    if (vm.n_in(), vm.n_out()) != (ext.n_in(), ext.n_out()):
        return False
    args = check_inputs(vm)
    a, b = vm.call(args), ext.call(args)
    for x, y in zip(a, b):
        if x.sparsity() != y.sparsity():
            return False
        u, v = np.array(x.nonzeros(), float), np.array(y.nonzeros(), float)
        if not np.allclose(u, v, rtol=1e-9, atol=1e-12, equal_nan=True):
            return False
    return True


#: the background job: at low priority (the solves it speeds up come first), one job at a time per
#: cache folder (a lock; on 2 cores, parallel test or sweep workers each compiling made everything
#: slower), and what another job has built meanwhile is not built again
_JOB = r"""
import json, os, subprocess, sys
try:
    os.nice(10)
except (AttributeError, OSError):
    pass
spec = sys.argv[1]
lock = open(os.path.join(os.path.dirname(spec), ".compile.lock"), "a")
try:
    import fcntl
    fcntl.flock(lock, fcntl.LOCK_EX)
except (ImportError, OSError):
    pass
for c, so, cmd in json.load(open(spec)):
    tmp = so + ".tmp%d" % os.getpid()
    try:
        if not os.path.exists(so) and subprocess.run(cmd + [c, "-o", tmp, "-lm"], stdout=subprocess.DEVNULL,
                                                     stderr=subprocess.DEVNULL).returncode == 0:
            os.replace(tmp, so)
    finally:
        for p in (tmp, c):
            try:
                os.remove(p)
            except OSError:
                pass
os.remove(spec)
"""


class Kernel:
    """One numeric CasADi function, evaluated compiled when it can be (module docstring).

    ``function()`` is the implementation to use now (the compiled one, once loaded, else the VM's);
    ``compiled`` says which.  ``generation`` counts the switches, so that a graph built on
    ``function()`` knows when to rebuild.
    """

    def __init__(self, f: ca.Function, group: "KernelGroup | None" = None):
        self.vm = f
        self.name = f.name()
        self.group = group
        self._fn = f
        self.compiled = False
        self.generation = 0
        self._source = None
        self._path = None
        self._pending = False
        self._next_poll = 0.0
        m = mode()
        if m != "off" and compiler() is not None:
            if not self._load() and m == "sync":
                self.compile_now()
        elif m != "off":
            notice("no C compiler found (set CC, or install gcc); evaluating with CasADi's virtual machine "
                   "(correct, about 4x slower)")

    # -- the cache entry ------------------------------------------------------------
    @property
    def source(self) -> str:
        if self._source is None:
            self._source = generated_source(self.vm)
        return self._source

    @property
    def path(self) -> Path:
        if self._path is None:
            cc = compiler() or ["none"]
            h = hashlib.sha256("\n".join([self.source, ca.__version__, " ".join(cc + list(CFLAGS)),
                                          sys.platform]).encode()).hexdigest()[:24]
            ext = ".dll" if os.name == "nt" else (".dylib" if sys.platform == "darwin" else ".so")
            self._path = cache_dir() / f"{self.name}-{h}{ext}"
        return self._path

    def _load(self) -> bool:
        """Use the cache entry if there is one and it agrees with the VM; delete it if it does not."""
        p = self.path
        if not p.exists():
            return False
        try:
            ext = ca.external(self.name, str(p))
            ok = agrees(self.vm, ext)
        except Exception:          # a truncated or foreign file: dlopen or the lookup fails
            ok = False
        if not ok:
            notice(f"compile cache entry {p.name} was stale or corrupt; it is rebuilt")
            try:
                p.unlink()
            except OSError:
                pass
            return False
        self._fn, self.compiled, self._pending = ext, True, False
        self.generation += 1
        return True

    def _write_source(self) -> tuple[str, str, list]:
        d = self.path.parent
        d.mkdir(parents=True, exist_ok=True)
        c = d / f"{self.path.stem}.{os.getpid()}.{time.monotonic_ns()}.c"
        c.write_text(self.source)
        return str(c), str(self.path), (compiler() or []) + list(CFLAGS)

    def compile_now(self) -> bool:
        """Compile in this process and wait; True if the compiled kernel is in use afterwards."""
        cc = compiler()
        if cc is None or self.compiled:
            return self.compiled
        c, so, cmd = self._write_source()
        tmp = f"{so}.tmp{os.getpid()}"
        try:
            r = subprocess.run(cmd + [c, "-o", tmp, "-lm"], capture_output=True, text=True)
            if r.returncode == 0:
                os.replace(tmp, so)
            else:
                notice(f"compiling {self.name} failed ({(r.stderr.strip().splitlines() or ['?'])[-1][:160]}); "
                       "evaluating with CasADi's virtual machine")
        finally:
            for q in (tmp, c):
                try:
                    os.remove(q)
                except OSError:
                    pass
        return self._load()

    # -- evaluation -----------------------------------------------------------------
    def function(self) -> ca.Function:
        """The implementation to use now (polls for a background compile at most every 0.25 s)."""
        if self._pending and time.monotonic() >= self._next_poll:
            self._next_poll = time.monotonic() + _POLL_S
            self._load()
        return self._fn

    def __call__(self, *args):
        f = self.function()
        if self.compiled or self.group is None:
            return f(*args)
        t0 = time.perf_counter()
        out = f(*args)
        self.group.spent(time.perf_counter() - t0)
        return out


class KernelGroup:
    """Kernels of one problem that compile together: VM time is counted for the group, and when it
    passes ``KINETIC_BVP_COMPILE_AFTER`` one detached background job compiles every kernel of the
    group not yet compiled (mode ``auto``)."""

    def __init__(self, name: str = ""):
        self.name = name
        self.kernels: dict = {}
        self.vm_time_s = 0.0
        self._started = False

    def kernel(self, key, build) -> Kernel:
        """The kernel under ``key`` (``build()`` -> ca.Function makes it the first time)."""
        if key not in self.kernels:
            self.kernels[key] = Kernel(build(), self)
            if self._started:
                self._start([self.kernels[key]])
        return self.kernels[key]

    @property
    def generation(self) -> int:
        return sum(k.generation for k in self.kernels.values())

    def spent(self, seconds: float) -> None:
        """Count VM time (the caller's timing of a call that evaluated this group's kernels)."""
        self.vm_time_s += seconds
        if not self._started and mode() == "auto" and self.vm_time_s >= compile_after_s():
            self._started = True
            self._start(list(self.kernels.values()))

    def _start(self, kernels) -> None:
        # another process may have compiled them since they were made: load those
        todo = [k for k in kernels if not k.compiled and not k._pending and not k._load()]
        if not todo or compiler() is None:
            return
        jobs = [k._write_source() for k in todo]
        d = Path(jobs[0][1]).parent
        spec = d / f"job.{os.getpid()}.{time.monotonic_ns()}.json"
        spec.write_text(json.dumps(jobs))
        try:
            subprocess.Popen([sys.executable, "-c", _JOB, str(spec)], stdin=subprocess.DEVNULL,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                             close_fds=True)
        except OSError as e:
            notice(f"could not start the background compile ({e}); evaluating with CasADi's virtual machine")
            return
        for k in todo:
            k._pending = True

    def wait(self, timeout_s: float = 120.0) -> bool:
        """Wait for the kernels' background compile (benchmarks, tests); True if all are compiled."""
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            for k in self.kernels.values():
                if k._pending:
                    k._next_poll = 0.0
                    k.function()
            if all(k.compiled for k in self.kernels.values()) or not any(k._pending for k in self.kernels.values()):
                break
            time.sleep(0.05)
        return all(k.compiled for k in self.kernels.values())
