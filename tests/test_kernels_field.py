"""The C batch backend with field fidelity: C == numpy batch == float single run, and the
field tick's state written back. Split from test_kernels.py so that `pytest -n 2 --dist
loadfile` can run the two halves of the long equivalence runs on both workers."""

from __future__ import annotations

import os

import numpy as np
import pytest
from test_kernels import COMPARED, _assert_agree, _private_cache, _run  # noqa: F401 - fixture

from sim_bridge import kernels
from sim_bridge.campaign.uncertainty import perturbed_params
from sim_bridge.disturbances import load_disturbances
from sim_bridge.fidelity import load_fidelity
from sim_bridge.scenario import load_scenario, run_scenario


@pytest.mark.parametrize("fidelity", ["field", "field-gnss", "field-px4"])
@pytest.mark.parametrize(("name", "ctl"), [("trajectory", "aitsmc"), ("trajectory", "pid"),
                                           ("speed-heading", "asmc")])
def test_field_c_batch_equals_numpy_batch_and_single_runs(monkeypatch, control, vehicle,
                                                          fidelity, name, ctl):
    """Field fidelity: C == numpy batch == float single run (perturbed plants, 35 s)."""
    spec = load_scenario(name)
    dist = load_disturbances(spec.disturbances)
    fid = load_fidelity(fidelity)
    seeds = [3, 8, 21]
    plant = perturbed_params(vehicle, seeds, 0.2)
    cfg = control.with_controller(ctl)
    args = (spec, cfg, plant, vehicle, dist, seeds)
    c = _run(monkeypatch, "c", *args, duration_s=35.0, fidelity=fid)
    _assert_agree(c, _run(monkeypatch, "numpy", *args, duration_s=35.0, fidelity=fid), len(seeds))
    for i, s in enumerate(seeds):
        one = run_scenario(spec, cfg, perturbed_params(vehicle, s, 0.2), vehicle, dist, s,
                           duration_s=35.0, fidelity=fid).metrics
        for k in COMPARED:
            if one[k] is not None:
                assert c[k][i] == pytest.approx(one[k], rel=1e-9, abs=1e-12), (k, s)


def test_field_tick_compiled_and_state_written_back(monkeypatch, control, vehicle):
    """The field run uses its C tick; afterwards the thruster and held-command states
    (arrays of their own) equal the numpy run's."""
    from sim_bridge import batch_tick

    ticks: dict[str, list] = {"c": [], "numpy": []}
    orig = batch_tick.FieldTick.build_field.__func__

    def spy(cls, *a, **kw):
        t = orig(cls, *a, **kw)
        ticks[os.environ[kernels.ENV_BACKEND]].append((t, a[2], a[3]))
        return t

    monkeypatch.setattr(batch_tick.FieldTick, "build_field", classmethod(spy))
    spec = load_scenario("trajectory")
    args = (spec, control, vehicle, vehicle, load_disturbances("paper-5.2"), [4, 5])
    fid = load_fidelity("field")
    _run(monkeypatch, "c", *args, duration_s=31.0, fidelity=fid)
    _run(monkeypatch, "numpy", *args, duration_s=31.0, fidelity=fid)
    (tc, held_c, thr_c), (tn, held_n, thr_n) = ticks["c"][0], ticks["numpy"][0]
    assert tc is not None and tn is None
    for real_c, real_n in ((held_c, held_n), (thr_c, thr_n)):
        for a in real_c.STATE:
            vc, vn = getattr(real_c, a), getattr(real_n, a)
            assert isinstance(vc, np.ndarray) and vc.flags.owndata, a
            np.testing.assert_allclose(vc, vn, rtol=1e-9, atol=1e-12, err_msg=a)
