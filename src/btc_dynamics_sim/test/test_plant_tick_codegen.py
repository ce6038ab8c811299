"""The compiled tick's native code (tick_codegen) equals casadi's SX VM bit for bit (with force slots and the
spin-through band too), and its cache and fallbacks: BTC_PLANT_CODEGEN picks the backend, a missing or failing
compiler falls back to the SX VM with one warning, a corrupt or foreign cached library is rebuilt, and processes
starting together share one library."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from btc_common.vehicle import load_vehicle_params
from btc_dynamics_sim import dynamics_tick, tick_codegen
from btc_dynamics_sim.dynamics import CONSTANTS, VehicleConstants
from btc_dynamics_sim.dynamics_tick import TickIntegrator
from btc_dynamics_sim.params import plant_model
from btc_dynamics_sim.plant import Plant

H = 1e-3
VP = load_vehicle_params()
SPECIALS = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 1e308, -1e308, 5e-324, -5e-324, 1e-300, 1e154, -1e154])


@pytest.fixture
def fresh_codegen(tmp_path, monkeypatch):
    """An empty cache directory and no compiled function remembered by this process (before and after)."""
    monkeypatch.setenv(tick_codegen.ENV_CACHE_DIR, str(tmp_path / "cache"))
    monkeypatch.delenv(tick_codegen.ENV_CODEGEN, raising=False)
    dynamics_tick._compiled_tick_function.cache_clear()
    yield tmp_path / "cache"
    dynamics_tick._compiled_tick_function.cache_clear()


def model() -> VehicleConstants:
    return VehicleConstants.from_params(VP)


def assert_same_bits(a: np.ndarray, b: np.ndarray, what: str) -> None:
    """Every non-NaN element bit for bit (signed zeros, subnormals, infinities), NaN exactly where NaN.

    A NaN's sign and payload are not compared: which operand's NaN an operation propagates depends on the
    operand order the C compiler picks for a commutative op; the plant only ever tests isnan."""
    na, nb = np.isnan(a), np.isnan(b)
    assert np.array_equal(na, nb), f"{what}: NaN in other places"
    assert a[~na].tobytes() == b[~nb].tobytes(), f"{what}: differs"
    if not na.any():
        assert a.tobytes() == b.tobytes(), what


def test_compiled_tick_equals_the_sx_vm_bit_for_bit_on_random_and_extreme_inputs():
    m = model()
    compiled, vm = TickIntegrator(m, H, 10, backend="compiled"), TickIntegrator(m, H, 10, backend="sx_vm")
    assert (compiled.backend, vm.backend) == ("compiled", "sx_vm")
    rng = np.random.default_rng(7)
    base = np.array(Plant(VP).hover_state().to_vector())
    flight_scale = np.r_[[1.0] * 3, [2.0] * 3, [0.3] * 4, [5.0] * 3, [300.0] * 4]
    finite = 0
    for i in range(6000):
        kind = i % 3
        if kind == 0:  # flight-like: any attitude, large rates, signed rotor speeds
            x = base + rng.normal(0.0, 1.0, 17) * flight_scale
            x[6:10] /= np.linalg.norm(x[6:10])
            cmd = rng.uniform(-1000.0, 1000.0, 4)
        else:  # magnitudes from 1e-8 to 1e8, unnormalised quaternions
            x = rng.normal(0.0, 1.0, 17) * 10.0 ** rng.integers(-8, 9, 17)
            cmd = rng.normal(0.0, 1.0, 4) * 10.0 ** rng.integers(-3, 6, 4)
            if kind == 2:  # and special values: signed zeros, infinities, NaN, subnormals, overflow
                x[rng.integers(0, 17, 3)] = rng.choice(SPECIALS, 3)
                cmd[rng.integers(0, 4)] = rng.choice(SPECIALS)
        states_c, summary_c = compiled.run(x, cmd).copy(), compiled.summary.copy()
        states_v, summary_v = vm.run(x, cmd).copy(), vm.summary.copy()
        assert_same_bits(states_c, states_v, f"states, case {i}")
        assert_same_bits(summary_c, summary_v, f"summary, case {i}")
        finite += bool(np.isfinite(states_v).all())
    assert finite > 2000  # most cases are compared with NaN bits too


@pytest.mark.parametrize(("n", "slots", "band"), [(1, 0, False), (3, 0, False), (1, 1, False), (10, 1, False),
                                                   (1, 2, True), (3, 1, True)])
def test_compiled_tick_of_other_substep_counts_force_slots_and_band_equals_the_sx_vm(n, slots, band):
    m = VehicleConstants.from_params(VP, plant_model(spin_through_band_rad_s=80.0, spin_through_lag_factor=3.0)
                                     if band else None)
    compiled = TickIntegrator(m, H, n, slots, backend="compiled")
    vm = TickIntegrator(m, H, n, slots, backend="sx_vm")
    assert compiled.backend == "compiled"
    rng = np.random.default_rng(n)
    for _ in range(300):
        x, cmd = rng.normal(0.0, 1.0, 17) * 10.0 ** rng.integers(-3, 4, 17), rng.uniform(-2000.0, 2000.0, 4)
        x[rng.integers(0, 17, 2)] = rng.choice(SPECIALS, 2)
        forces = [[tuple(rng.normal(0.0, 1.0, 6) * 10.0 ** rng.integers(-3, 3, 6))
                   for _ in range(rng.integers(0, slots + 1))] for _ in range(n)] if slots else None
        assert_same_bits(compiled.run(x, cmd, forces).copy(), vm.run(x, cmd, forces), "states")
        assert_same_bits(compiled.summary.copy(), vm.summary, "summary")


def test_env_var_selects_the_backend(monkeypatch):
    m = model()
    monkeypatch.setenv(tick_codegen.ENV_CODEGEN, "0")
    assert TickIntegrator(m, H, 10).backend == "sx_vm"
    monkeypatch.setenv(tick_codegen.ENV_CODEGEN, "1")
    assert TickIntegrator(m, H, 10).backend == "compiled"
    monkeypatch.delenv(tick_codegen.ENV_CODEGEN)
    assert TickIntegrator(m, H, 10).backend == "compiled"  # the default
    with pytest.raises(ValueError, match="backend"):
        TickIntegrator(m, H, 10, backend="jit")


def fallback_warnings(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records
            if r.levelno == logging.WARNING and r.name == dynamics_tick.__name__]


def check_falls_back(caplog, reason: str) -> None:
    m = model()
    with caplog.at_level(logging.WARNING):
        ticks = [TickIntegrator(m, H, 10), TickIntegrator(m, H, 10, backend="compiled")]
    assert [t.backend for t in ticks] == ["sx_vm", "sx_vm"]
    msgs = fallback_warnings(caplog)
    assert len(msgs) == 1 and reason in msgs[0] and "SX VM" in msgs[0], msgs  # one line, once per process
    vm = TickIntegrator(m, H, 10, backend="sx_vm")
    x = Plant(VP).hover_state().to_vector()
    assert ticks[0].run(x, (500.0,) * 4).tobytes() == vm.run(x, (500.0,) * 4).tobytes()


def test_a_missing_compiler_falls_back_to_the_sx_vm_with_one_warning(fresh_codegen, monkeypatch, caplog):
    monkeypatch.setenv(tick_codegen.ENV_CC, "btc-no-such-cc")
    check_falls_back(caplog, "'btc-no-such-cc' not found")
    assert not list(fresh_codegen.glob("*.so"))


def test_a_failing_compile_falls_back_to_the_sx_vm_with_one_warning(fresh_codegen, tmp_path, monkeypatch, caplog):
    cc = tmp_path / "broken-cc"
    cc.write_text(textwrap.dedent("""\
        #!/bin/sh
        if [ "$1" = --version ]; then echo "broken-cc 1.0"; exit 0; fi
        echo "broken-cc: internal compiler error" >&2
        exit 4
        """))
    cc.chmod(0o755)
    monkeypatch.setenv(tick_codegen.ENV_CC, str(cc))
    check_falls_back(caplog, "internal compiler error")
    assert not list(fresh_codegen.glob("*.so")) and not list(fresh_codegen.glob(".build-*"))


def test_an_unwritable_cache_falls_back_to_the_sx_vm(fresh_codegen, tmp_path, monkeypatch, caplog):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv(tick_codegen.ENV_CACHE_DIR, str(blocker / "cache"))  # a directory under a file
    check_falls_back(caplog, "cache directory")


def test_the_cache_is_compiled_once_then_loaded(fresh_codegen):
    vm_fn = dynamics_tick._tick_function(2)
    _, seconds = tick_codegen.compiled_function(vm_fn)
    assert seconds > 0.0
    assert len(list(fresh_codegen.glob("rk4_tick_2_*.so"))) == 1
    _, seconds = tick_codegen.compiled_function(vm_fn)
    assert seconds == 0.0  # loaded from the cache
    assert len(list(fresh_codegen.glob("*.so"))) == 1 and not list(fresh_codegen.glob(".build-*"))


def test_a_corrupt_truncated_or_foreign_cached_library_is_rebuilt(fresh_codegen, monkeypatch):
    vm_fn = dynamics_tick._tick_function(2)
    tick_codegen.compiled_function(vm_fn)
    tick_codegen.compiled_function(dynamics_tick._tick_function(1))
    (good,) = fresh_codegen.glob("rk4_tick_2_*.so")
    (other,) = fresh_codegen.glob("rk4_tick_1_*.so")
    bad_contents = {"garbage": b"not a shared library", "truncated": good.read_bytes()[: good.stat().st_size // 2],
                    "foreign": other.read_bytes()}  # another function's library under this one's name
    for what, bad in bad_contents.items():
        # as a new process finds it (a fresh directory: this process keeps what it loaded from the first one)
        cache = fresh_codegen.parent / f"cache_{what}"
        cache.mkdir()
        (cache / good.name).write_bytes(bad)
        monkeypatch.setenv(tick_codegen.ENV_CACHE_DIR, str(cache))
        compiled, seconds = tick_codegen.compiled_function(vm_fn)
        assert seconds > 0.0, what
        assert (cache / good.name).read_bytes() != bad, what
        tick_codegen._check(vm_fn, compiled)


def test_a_cached_library_that_loads_but_computes_something_else_is_rebuilt(fresh_codegen):
    import casadi as ca

    vm_fn = dynamics_tick._tick_function(2)
    cg = ca.CodeGenerator("rk4_tick_2.c")
    cg.add(vm_fn)
    cc_path, cc_version = tick_codegen._compiler()
    lib = tick_codegen.library_path(vm_fn.name(), cg.dump(), cc_path, cc_version)
    lib.parent.mkdir(parents=True)
    xs, cs, ks = ca.SX.sym("x", 17), ca.SX.sym("c", 4), ca.SX.sym("k", len(CONSTANTS))  # same name, signature
    impostor = ca.Function(vm_fn.name(), [xs, cs, ks], [ca.repmat(2.0 * xs, 1, 2), ca.vertcat(cs[0], cs[1], ks[0])])
    cg = ca.CodeGenerator("impostor.c")
    cg.add(impostor)
    tick_codegen._build(impostor, cg.dump(), cc_path, lib)
    impostor_bytes = lib.read_bytes()
    compiled, seconds = tick_codegen.compiled_function(vm_fn)
    assert seconds > 0.0 and lib.read_bytes() != impostor_bytes
    tick_codegen._check(vm_fn, compiled)


CHILD = """
import json, logging, sys
logging.basicConfig(level=logging.INFO, stream=sys.stderr)
from btc_dynamics_sim import dynamics_tick, tick_codegen
compiled, seconds = tick_codegen.compiled_function(dynamics_tick._tick_function(2))
print(json.dumps({"seconds": seconds}))
"""


def test_processes_starting_together_compile_once_and_share_the_library(fresh_codegen):
    env = dict(os.environ, **{tick_codegen.ENV_CACHE_DIR: str(fresh_codegen)})
    env["PYTHONPATH"] = os.pathsep.join([str(Path(dynamics_tick.__file__).parents[1]), *sys.path])
    procs = [subprocess.Popen([sys.executable, "-c", CHILD], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for _ in range(3)]
    outs = [p.communicate(timeout=150) for p in procs]
    assert [p.returncode for p in procs] == [0, 0, 0], [err for _, err in outs]
    seconds = [json.loads(out.strip().splitlines()[-1])["seconds"] for out, _ in outs]
    assert sum(s > 0.0 for s in seconds) == 1, seconds  # one compiled, the others waited and loaded
    assert len(list(fresh_codegen.glob("*.so"))) == 1 and not list(fresh_codegen.glob(".build-*"))
