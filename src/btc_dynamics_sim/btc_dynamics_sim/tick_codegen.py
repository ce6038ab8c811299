"""The compiled tick as native code: casadi's C code generation, compiled once per machine, cached, loaded.

:func:`compiled_function` generates the C source of dynamics_tick's Function, compiles it with the system C
compiler (``BTC_PLANT_CC``, default gcc) under :data:`CFLAGS` into a shared library, loads it with
``casadi.external`` and returns a Function of the same signature. Cache (``BTC_PLANT_CACHE_DIR``, default
``$XDG_CACHE_HOME/btc/plant_tick`` or ``~/.cache/btc/plant_tick``): one library per hash of (C source, compiler and
its version, flags, machine), published atomically under an advisory lock, so workers starting together compile
once. A library is used only if it ends with the SHA-256 of its contents and reproduces the SX VM bit for bit on
reference inputs; otherwise it is rebuilt, and a failed build falls back to the VM. Why the results are
bit-identical (a NaN's sign bit aside): :data:`CFLAGS` and docs/design.md, "Fast paths".
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import platform
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

LOG = logging.getLogger(__name__)
ENV_CODEGEN, ENV_CC, ENV_CACHE_DIR = "BTC_PLANT_CODEGEN", "BTC_PLANT_CC", "BTC_PLANT_CACHE_DIR"
DEFAULT_CC = "gcc"
# Value-safe flags only. No -ffast-math (it licenses reassociation, x*(1/y) -> x/y, dropping NaN/Inf and
# signed-zero semantics, and links crtfastmath.o, which turns on flush-to-zero for the whole process), no
# -march=native (machine-dependent code; with FMA available, contraction fuses a*b+c into one rounding), and
# -ffp-contract=off explicitly: GNU C's default is -ffp-contract=fast, which fuses a*b+c wherever the target
# has FMA (aarch64 always, x86-64 with -march flags) and so rounds once where the VM rounds twice.
# -fno-fast-math and -std=c99 (casadi's C99 branches: libm fabs/fmin/fmax/hypot, as the VM) make it explicit.
CFLAGS = ("-O2", "-std=c99", "-fPIC", "-shared", "-fno-fast-math", "-ffp-contract=off")
LIBS = ("-lm",)
COMPILE_TIMEOUT_S = 300.0
_SEAL = b"\0btc-plant-tick-sha256\0"


def codegen_requested() -> bool:
    """False when ``BTC_PLANT_CODEGEN=0`` asks for the SX VM."""
    return os.environ.get(ENV_CODEGEN, "1").strip() != "0"


def cache_dir() -> Path:
    if os.environ.get(ENV_CACHE_DIR):
        return Path(os.environ[ENV_CACHE_DIR])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "btc" / "plant_tick"


class CodegenError(RuntimeError):
    pass


def _compiler() -> tuple[str, str]:
    """(absolute compiler path, its ``--version`` output) of $BTC_PLANT_CC, or CodegenError."""
    cc = os.environ.get(ENV_CC) or DEFAULT_CC
    path = shutil.which(cc)
    if path is None:
        raise CodegenError(f"C compiler {cc!r} not found")
    try:
        out = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=60.0, check=True).stdout
    except (OSError, subprocess.SubprocessError) as exc:
        raise CodegenError(f"C compiler {cc!r} does not run: {exc}") from exc
    return path, out.strip()


def library_path(name: str, source: str, cc_path: str, cc_version: str) -> Path:
    key = "\0".join((source, cc_path, cc_version, " ".join(CFLAGS + LIBS), platform.machine(), platform.system()))
    return cache_dir() / f"{name}_{hashlib.sha256(key.encode()).hexdigest()[:32]}.so"


def _reference_inputs(fn) -> list:
    """Deterministic inputs of each of fn's arguments' shapes: ordinary values, extremes, zeros, a NaN."""
    rng = np.random.default_rng(20240611)
    sizes = [(fn.size1_in(i), fn.size2_in(i)) for i in range(fn.n_in())]
    cases = [[rng.normal(0.0, 1.0, s) * 10.0 ** rng.integers(-3, 4, s) for s in sizes] for _ in range(6)]
    cases.append([np.full(s, 1e300) * rng.choice((-1.0, 1.0), s) for s in sizes])
    cases.append([np.full(s, 1e-310) * rng.choice((-1.0, 1.0), s) for s in sizes])
    # signed zeros in half the places (an input that is 0.0, like a force slot that does not act, takes the
    # other branch of a selection)
    cases.append([np.where(rng.random(s) < 0.5, rng.choice((0.0, -0.0), s), rng.normal(0.0, 1.0, s)) for s in sizes])
    nan = [rng.normal(0.0, 1.0, s) for s in sizes]
    nan[0].flat[0] = np.nan
    cases.append(nan)
    return cases


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Bit for bit, except NaN payloads (a NaN is a NaN: the compiler may swap a commutative op's operands)."""
    na, nb = np.isnan(a), np.isnan(b)
    return bool(np.array_equal(na, nb) and a[~na].tobytes() == b[~nb].tobytes())


def _check(vm_fn, compiled) -> None:
    """Raise CodegenError unless ``compiled`` has vm_fn's signature and results on the reference inputs."""
    def signature(f) -> tuple:
        return ([f.size_in(i) for i in range(f.n_in())], [f.size_out(i) for i in range(f.n_out())])

    if signature(compiled) != signature(vm_fn):
        raise CodegenError("compiled library has another signature")
    for args in _reference_inputs(vm_fn):
        want, got = vm_fn.call(args), compiled.call(args)
        for w, g in zip(want, got, strict=True):
            if not _same(np.asarray(w, dtype=float), np.asarray(g, dtype=float)):
                raise CodegenError("compiled library disagrees with the SX VM on a reference input")


def _seal(path: Path) -> None:
    """Append the library's SHA-256 to it (the dynamic loader ignores bytes past the ELF image)."""
    data = path.read_bytes()
    with path.open("ab") as f:
        f.write(_SEAL + hashlib.sha256(data).digest())


def _sealed(path: Path) -> bool:
    """Whether ``path`` ends with the seal of its own contents: a truncated or overwritten library is never
    handed to dlopen (mapping a truncated ELF image can kill the process with SIGBUS)."""
    data = path.read_bytes()
    n = len(_SEAL) + 32
    return (len(data) > n and data[-n:-32] == _SEAL
            and hashlib.sha256(data[:-n]).digest() == data[-32:])


def _load(vm_fn, path: Path):
    import casadi as ca

    if not _sealed(path):
        raise CodegenError(f"{path.name} is not a complete library built here")
    try:
        compiled = ca.external(vm_fn.name(), str(path))
    except RuntimeError as exc:
        raise CodegenError(f"cannot load {path}: {str(exc).strip().splitlines()[-1]}") from exc
    _check(vm_fn, compiled)
    return compiled


@contextlib.contextmanager
def _lock(path: Path):
    """An advisory exclusive lock on ``path`` (a no-op where flock is unavailable)."""
    try:
        import fcntl

        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except (ImportError, OSError):
        yield
        return
    try:
        with contextlib.suppress(OSError):
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def _build(vm_fn, source: str, cc_path: str, final: Path):
    """Compile ``source`` into a temporary library next to ``final``, load-check it, publish it atomically."""
    with tempfile.TemporaryDirectory(prefix=".build-", dir=final.parent) as tmp:
        c_file, so_file = Path(tmp) / f"{vm_fn.name()}.c", Path(tmp) / final.name
        c_file.write_text(source)
        cmd = [cc_path, *CFLAGS, c_file.name, "-o", so_file.name, *LIBS]  # relative: no temporary path in it
        t0 = time.perf_counter()
        try:
            res = subprocess.run(cmd, capture_output=True, text=True, timeout=COMPILE_TIMEOUT_S, cwd=tmp)
        except (OSError, subprocess.SubprocessError) as exc:
            raise CodegenError(f"compiling failed: {exc}") from exc
        if res.returncode != 0:
            tail = (res.stderr or res.stdout).strip().splitlines()[-1:] or [""]
            raise CodegenError(f"compiling failed (exit {res.returncode}): {tail[0]}")
        seconds = time.perf_counter() - t0
        _seal(so_file)
        compiled = _load(vm_fn, so_file)  # loaded from its temporary name: still mapped after the rename
        os.replace(so_file, final)
    LOG.info("compiled the plant tick %s in %.2f s: %s", vm_fn.name(), seconds, final)
    return compiled, seconds


def compiled_function(vm_fn):
    """``vm_fn`` (a casadi Function) as a loaded native library: (Function, compile seconds or 0.0 if cached).

    Raises CodegenError when it cannot be had (no compiler, compile or load error, failed check)."""
    import casadi as ca

    cg = ca.CodeGenerator(f"{vm_fn.name()}.c")
    cg.add(vm_fn)
    source = cg.dump()
    cc_path, cc_version = _compiler()
    final = library_path(vm_fn.name(), source, cc_path, cc_version)
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CodegenError(f"cannot create the cache directory {final.parent}: {exc}") from exc
    with _lock(final.with_suffix(".lock")):
        if final.exists():
            try:
                return _load(vm_fn, final), 0.0
            except CodegenError as exc:
                LOG.warning("rebuilding the cached plant tick library (%s)", exc)
        return _build(vm_fn, source, cc_path, final)
