"""The C batch backend: traced from the same model code, equal to numpy and to one vehicle."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from sim_bridge import kernels
from sim_bridge.campaign.uncertainty import perturbed_params
from sim_bridge.disturbances import load_disturbances, preset_names
from sim_bridge.plant import Plant
from sim_bridge.scenario import load_scenario, run_scenario
from usv_companion.core.trace import TraceError, TraceNamespace, emit_c
from usv_companion.core.xp import NUMPY

COMPARED = ("iae_u", "iae_psi", "rms_u", "rms_psi", "saturation_fraction",
            "thrust_total_variation", "rms_position_error_after_30s",
            "max_position_error_after_30s", "overshoot_u")
NUMPY_TV_RTOL = 1e-8  # AITSMC's thrust_total_variation across backends (see _assert_agree)


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv(kernels.ENV_CACHE, str(tmp_path_factory.getbasetemp() / "kernels"))
    monkeypatch.delenv(kernels.ENV_BACKEND, raising=False)


def _run(monkeypatch, backend, *args, **kw):
    monkeypatch.setenv(kernels.ENV_BACKEND, backend)
    return run_scenario(*args, **kw).metrics


@pytest.mark.parametrize("preset", preset_names())
@pytest.mark.parametrize(("name", "ctl"), [("trajectory", "aitsmc"), ("trajectory", "pid"),
                                           ("speed-heading", "asmc")])
def test_c_batch_equals_numpy_batch(monkeypatch, control, vehicle, preset, name, ctl):
    """Every disturbance preset, per-vehicle perturbed parameters, 35 s (past the 30 s window)."""
    spec = load_scenario(name)
    dist = load_disturbances(preset)
    seeds = [3, 8, 21, 34]
    plant = perturbed_params(vehicle, seeds, 0.2)
    args = (spec, control.with_controller(ctl), plant, vehicle, dist, seeds)
    c = _run(monkeypatch, "c", *args, duration_s=35.0)  # vectorised where the toolchain can
    _assert_agree(c, _run(monkeypatch, "numpy", *args, duration_s=35.0), len(seeds), ctl)
    monkeypatch.setenv(kernels.ENV_SIMD, "off")
    c_scalar = _run(monkeypatch, "c", *args, duration_s=35.0)
    monkeypatch.delenv(kernels.ENV_SIMD)
    singles = [run_scenario(spec, control.with_controller(ctl), perturbed_params(vehicle, s, 0.2),
                            vehicle, dist, s, duration_s=35.0).metrics for s in seeds]
    for i, (seed, single) in enumerate(zip(seeds, singles)):
        for k in COMPARED:  # the scalar C build and the float run share libm: bit for bit
            if single[k] is not None:
                assert c_scalar[k][i] == pytest.approx(single[k], rel=1e-12, abs=1e-15), (k, seed)
    # the vectorised build calls libmvec (within 4 ulp): the float run to the agreement tolerance
    _assert_agree(c, {k: None if singles[0][k] is None else [m[k] for m in singles]
                      for k in COMPARED}, len(seeds), ctl)


def _assert_agree(c: dict, ref: dict, n: int, ctl: str = "") -> None:
    """Every compared metric of the C batch equals numpy's to 1e-9; the vehicles differ.

    numpy's AVX-512 atan2/pow/exp (and the vectorised kernel's libmvec) differ from libm
    by an ulp; where AITSMC's terminal term sign(e)|e|^(3/5) sits at e ~ 1e-15 (calm
    water: finite-time convergence), its infinite slope turns that ulp into ~1e-9 N of
    thrust per tick, so AITSMC's chattering sum may differ by a few 1e-9 (NUMPY_TV_RTOL).
    """
    checked = 0
    for k in COMPARED:
        if ref[k] is None:
            assert c[k] is None, k
            continue
        rtol = NUMPY_TV_RTOL if k == "thrust_total_variation" and ctl == "aitsmc" else 1e-9
        np.testing.assert_allclose(c[k], ref[k], rtol=rtol, atol=1e-12, err_msg=k)
        checked += 1
    assert checked >= 6
    assert len(set(np.round(c["iae_psi"], 9))) == n  # the vehicles differ


def test_c_backend_is_used_and_numpy_can_be_forced(monkeypatch, vehicle):
    dist = load_disturbances("paper-5.2")
    monkeypatch.setenv(kernels.ENV_BACKEND, "c")
    assert Plant(vehicle, dist, [1, 2], NUMPY)._kernel is not None
    monkeypatch.setenv(kernels.ENV_BACKEND, "numpy")
    assert Plant(vehicle, dist, [1, 2], NUMPY)._kernel is None


def test_compiled_tick_state_written_back(monkeypatch, control, vehicle):
    """After a run the pipeline objects hold the kernel's final state: the same controller
    and filter states as the numpy run, as arrays of their own."""
    import sim_bridge.scenario as scenario

    pipes: dict[str, list] = {"c": [], "numpy": []}

    class Recorded(scenario.ControlPipeline):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            pipes[os.environ[kernels.ENV_BACKEND]].append(self)

    monkeypatch.setattr(scenario, "ControlPipeline", Recorded)
    spec = load_scenario("trajectory")
    args = (spec, control, vehicle, vehicle, load_disturbances("paper-5.2"), [4, 5])
    _run(monkeypatch, "c", *args, duration_s=31.0)
    _run(monkeypatch, "numpy", *args, duration_s=31.0)
    c, ref = pipes["c"][0], pipes["numpy"][0]
    compared = 0
    for hc, hr in zip(c.state_holders(), ref.state_holders()):
        for a in hc.STATE:
            vc, vr = getattr(hc, a), getattr(hr, a)
            if isinstance(vr, np.ndarray):
                assert isinstance(vc, np.ndarray) and vc.flags.owndata, a
                np.testing.assert_allclose(vc, vr, rtol=1e-9, atol=1e-12, err_msg=a)
                compared += 1
            else:
                assert vc == vr, a
    assert compared >= 8  # e_I_u, e_I_psi, K1_u, K1_psi, unwrapped psi, 2 x 2 filter states


def _probe(xp, x, y):
    """Operations whose edge cases (NaN, inf, -0, ties) numpy defines element-wise."""
    return (
        xp.minimum(x, y), xp.maximum(x, y), xp.sign(x), xp.clip(x, -1.0, 2.0), xp.wrap(x),
        xp.where(x > y, x, y), xp.copysign(xp.abs(x) ** 0.6, x), (x >= y) | (x < 0.0),
        (x != y) & (y <= 1.0), x == y, xp.atan2(y, x), xp.sqrt(xp.abs(y)) / (x + 1.0),
        xp.isfinite(x), xp.atan(x), xp.tan(y) - xp.exp(-xp.abs(x)), xp.ceil(x) * 0.5,
        -x + 3.0 * y, 1.0 / y, 2.0 - x,
        # literals that equal a node index or each other as Python numbers (1 == 1.0,
        # 0.0 == -0.0) must stay distinct operations
        x + 1.0, x + 0.0, x * 0.0, x * -0.0, xp.maximum(x, 0.0), xp.maximum(x, 1.0),
        # numpy computes these powers as sqrt and a square
        x ** 0.5, x ** 2,
    )


def test_traced_operations_match_numpy_elementwise():
    vals = [0.0, -0.0, 1.0, -1.0, 2.5, -3.7, 1e300, -1e-300, math.inf, -math.inf, math.nan,
            math.pi, -math.pi, 7.0]
    x, y = (np.array(a, dtype=float) for a in zip(*[(a, b) for a in vals for b in vals]))
    T = TraceNamespace()
    g = T.graph
    outs = _probe(T, g.input("x"), g.input("y"))
    fn = kernels.load(emit_c(g, outs, "probe"), "probe")
    assert fn is not None
    bound = kernels.BoundKernel(fn, len(x), 2, len(outs), 0)
    block_in = np.ascontiguousarray(np.stack([x, y]))
    block_out = np.zeros((len(outs), len(x)))
    bound.bind_inputs(0, block_in)
    bound.bind_outputs(0, block_out)
    bound()
    with np.errstate(all="ignore"):
        expected = _probe(NUMPY, x, y)
    assert len(outs) == len(expected) == 27
    libm = {6, 10, 13, 14}  # pow, atan2, atan, tan/exp: numpy's SIMD versions differ by 1 ulp
    for j, e in enumerate(expected):
        e = np.asarray(e, dtype=float)
        if j in libm:
            np.testing.assert_allclose(block_out[j], e, rtol=1e-15, atol=0, err_msg=str(j))
        else:
            np.testing.assert_array_equal(block_out[j], e, err_msg=str(j))
            both = ~np.isnan(e)  # and the sign of every zero
            np.testing.assert_array_equal(np.signbit(block_out[j][both]), np.signbit(e[both]),
                                          err_msg=f"sign of {j}")


def test_trace_refuses_what_c_cannot_express():
    T = TraceNamespace()
    a = T.graph.input("a")
    with pytest.raises(TraceError, match="branch"):
        if a > 0.0:
            pass
    with pytest.raises(TraceError, match="reduces"):
        T.any(a)
    with pytest.raises(TraceError, match="two different"):
        _ = a + TraceNamespace().graph.input("b")
    with pytest.raises(TraceError, match="operand"):
        _ = a * "3"
    with pytest.raises(ValueError, match="contiguous"):
        kernels.BoundKernel(None, 4, 1, 1, 0).bind_inputs(0, np.zeros((1, 4), dtype=np.float32))
    with pytest.raises(ValueError, match="fit"):
        kernels.BoundKernel(None, 4, 1, 1, 0).bind_inputs(0, np.zeros((2, 4)))


def test_per_vehicle_parameters_become_kernel_inputs(vehicle):
    T = TraceNamespace()
    m = np.array([1.0, 2.0, 4.0])
    out = T.const(m) * T.graph.input("u") + T.const(3.0)
    assert len(T.graph.params) == 1 and "p1[i]" in emit_c(T.graph, [out], "k")
    assert "(0x1.8000000000000p+1)" in emit_c(T.graph, [out], "k")  # 3.0, exact


def test_bad_backend_value_names_the_variable(monkeypatch):
    monkeypatch.setenv(kernels.ENV_BACKEND, "gpu")
    with pytest.raises(kernels.KernelUnavailable, match="USV_SIM_KERNEL"):
        kernels.backend()


def test_without_a_compiler_auto_falls_back_and_c_fails(monkeypatch, tmp_path, vehicle, capsys):
    monkeypatch.setenv(kernels.ENV_CACHE, str(tmp_path / "empty"))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setattr(kernels, "_loaded", {})
    monkeypatch.setattr(kernels, "_failed", {})
    monkeypatch.setattr(kernels, "_warned", False)
    dist = load_disturbances("calm")
    monkeypatch.setenv(kernels.ENV_BACKEND, "auto")
    assert Plant(vehicle, dist, [1, 2], NUMPY)._kernel is None
    assert "using numpy" in capsys.readouterr().err
    monkeypatch.setenv(kernels.ENV_BACKEND, "c")
    with pytest.raises(kernels.KernelUnavailable, match="compiler"):
        Plant(vehicle, dist, [1, 2], NUMPY)


def test_a_failing_compiler_is_reported(monkeypatch, tmp_path):
    cc = tmp_path / "badcc"
    cc.write_text("#!/bin/sh\necho 'internal error' >&2\nexit 1\n")
    cc.chmod(0o755)
    monkeypatch.setenv(kernels.ENV_CACHE, str(tmp_path / "cache"))
    monkeypatch.setenv("CC", str(cc))
    monkeypatch.setenv(kernels.ENV_BACKEND, "c")
    monkeypatch.setattr(kernels, "_loaded", {})
    with pytest.raises(kernels.KernelUnavailable, match="internal error"):
        kernels.load("void f(void) {}\n", "f")
    assert not list((tmp_path / "cache").glob("*.so"))  # no half-written library left


def test_cache_is_reused(monkeypatch, tmp_path):
    monkeypatch.setenv(kernels.ENV_CACHE, str(tmp_path))
    monkeypatch.setenv(kernels.ENV_BACKEND, "c")
    monkeypatch.setattr(kernels, "_loaded", {})
    src = "void twice(long n, double **in, double **out, const double *sc) {}\n"
    assert kernels.load(src, "twice") is not None
    (lib,) = tmp_path.glob("twice-*.so")
    stamp = lib.stat().st_mtime_ns
    monkeypatch.setattr(kernels, "_loaded", {})  # as a new process (a campaign worker)

    def no_rebuild(*a):
        raise AssertionError("rebuilt a cached kernel")

    monkeypatch.setattr(kernels, "_build", no_rebuild)
    assert kernels.load(src, "twice") is not None
    assert lib.stat().st_mtime_ns == stamp


def test_cache_dir_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.delenv(kernels.ENV_CACHE, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert kernels.cache_dir() == tmp_path / "usv-sim" / "kernels"


def test_cli_reports_a_bad_backend_in_one_line(tmp_path):
    env = {**os.environ, kernels.ENV_BACKEND: "bogus"}
    p = subprocess.run(
        [sys.executable, "-m", "sim_bridge.cli", "campaign", "--scenario", "trajectory",
         "--controllers", "aitsmc", "--seeds", "2", "--workers", "1", "--duration", "0.5",
         "--no-plots", "--out", str(tmp_path / "out")],
        capture_output=True, text=True, timeout=120, env=env, check=False,
    )
    assert p.returncode == 2
    assert "USV_SIM_KERNEL" in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(("simd", "builds"), [("auto", 2), ("off", 1)])
def test_a_failed_build_is_not_retried(monkeypatch, tmp_path, simd, builds):
    """One load tries the vectorised build, then the scalar one; later loads try none."""
    monkeypatch.setenv(kernels.ENV_SIMD, simd)
    cc = tmp_path / "countingcc"
    calls = tmp_path / "calls"
    cc.write_text(f"#!/bin/sh\necho x >> {calls}\nexit 1\n")
    cc.chmod(0o755)
    monkeypatch.setenv(kernels.ENV_CACHE, str(tmp_path / "cache"))
    monkeypatch.setenv("CC", str(cc))
    monkeypatch.setattr(kernels, "_loaded", {})
    monkeypatch.setattr(kernels, "_failed", {})
    monkeypatch.setattr(kernels, "_warned", True)
    for _ in range(3):  # e.g. the batches of a campaign, one after the other
        assert kernels.load("void g(void) {}\n", "g") is None
    assert calls.read_text().count("x") == builds


def test_a_damaged_cached_library_is_rebuilt(monkeypatch, tmp_path):
    monkeypatch.setenv(kernels.ENV_CACHE, str(tmp_path))
    monkeypatch.setenv(kernels.ENV_BACKEND, "c")
    monkeypatch.setattr(kernels, "_loaded", {})
    src = "void h(long n, double **in, double **out, const double *sc) {}\n"
    lib = kernels.library_path(src, "h")
    lib.write_bytes(b"not a shared object")  # e.g. truncated, or from another machine
    assert kernels.load(src, "h") is not None
    assert lib.read_bytes()[:4] == b"\x7fELF"


def test_an_untraceable_model_falls_back_to_numpy(monkeypatch, vehicle, capsys):
    from sim_bridge import plant as plant_mod

    def branchy(self, z, tau_u, tau_r, w):
        if z[3] > 0.0:  # a Python branch on data: fine on floats, not traceable
            pass
        return orig(self, z, tau_u, tau_r, w)

    orig = plant_mod.PlantModel.derivative
    monkeypatch.setattr(plant_mod.PlantModel, "derivative", branchy)
    monkeypatch.setattr(kernels, "_warned", False)
    dist = load_disturbances("calm")
    monkeypatch.setenv(kernels.ENV_BACKEND, "auto")
    p = Plant(vehicle, dist, [1, 2], NUMPY)
    assert p._kernel is None and "cannot trace the plant" in capsys.readouterr().err
    monkeypatch.setenv(kernels.ENV_BACKEND, "c")
    with pytest.raises(kernels.KernelUnavailable, match="branch"):
        Plant(vehicle, dist, [1, 2], NUMPY)


def test_where_on_a_per_vehicle_condition():
    T = TraceNamespace()
    g = T.graph
    cond = np.array([1.0, 0.0, 1.0])
    out = T.where(cond > 0.5, g.input("a"), -1.0)
    fn = kernels.load(emit_c(g, [out], "sel"), "sel")
    bound = kernels.BoundKernel(fn, 3, 2, 1, 0)
    bound.bind_inputs(0, np.array([[5.0, 6.0, 7.0]]))
    bound.bind_inputs(1, np.ascontiguousarray(np.stack(g.params)))
    res = np.zeros((1, 3))
    bound.bind_outputs(0, res)
    bound()
    np.testing.assert_array_equal(res[0], [5.0, -1.0, 7.0])


def test_untraced_operands_keep_numpy_semantics():
    T = TraceNamespace()
    per_vehicle = np.array([4.0, -1.0, 9.0])
    with np.errstate(invalid="ignore"):
        np.testing.assert_array_equal(T.sqrt(per_vehicle), np.sqrt(per_vehicle))
    np.testing.assert_array_equal(T.minimum(per_vehicle, 1.0), [1.0, -1.0, 1.0])
    assert math.isnan(T.sqrt(-1.0))  # a literal: NaN as numpy, not a math error
    a = T.graph.input("a")
    assert T.graph.ops[(a ** np.float64(0.5)).i][0] == "sqrt"  # as numpy computes it
    assert T.graph.ops[(a ** np.array(2.0)).i][0] == "mul"
    assert T.graph.ops[(a ** 0.6).i][0] == "pow"


@pytest.mark.parametrize(("name", "ctl", "preset"), [
    ("trajectory", "aitsmc", "paper-5.2"), ("trajectory", "pid", "rough"),
    ("speed-heading", "asmc", "paper-5.1"), ("trajectory", "asmc", "calm"),
])
def test_single_run_in_c_is_the_float_run_bit_for_bit(monkeypatch, control, vehicle, name, ctl,
                                                      preset):
    """One seed: the compiled step loop (sim_bridge.single_run) gives the FLOAT run's
    metrics exactly (same IEEE operations, same libm); and it is the path that ran."""
    from sim_bridge import single_run

    calls = []
    real = single_run.drive
    monkeypatch.setattr(single_run, "drive", lambda *a, **kw: calls.append(1) or real(*a, **kw))
    spec = load_scenario(name)
    args = (spec, control.with_controller(ctl), vehicle, vehicle, load_disturbances(preset), 11)
    c = _run(monkeypatch, "c", *args, duration_s=60.0)
    assert calls == [1]
    f = _run(monkeypatch, "numpy", *args, duration_s=60.0)
    assert calls == [1]  # USV_SIM_KERNEL=numpy: the float loop
    c.pop("wall_time_s"), f.pop("wall_time_s")
    assert c == f
    assert all(isinstance(v, float) or v is None for v in c.values())
