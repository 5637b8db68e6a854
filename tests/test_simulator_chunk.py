"""The chunked stepping of ``simulate(..., compile=True)``: several steps per call, events outside.

:func:`sysid.solver.stepping.step_chunk` advances every row until its first eventful step; the
loop then takes that step itself. Each row's step sequence is then the step-by-step one, so the
results (launch, modes, tension extremes, failures and their gradients) must be those of the
plain loop (no chunks, as the loop runs for dense output and eager at batch 1). The chunk is run
eagerly here: what is tested is the loop's use of it, not the compiler.
"""

from __future__ import annotations

import contextlib
import math

import pytest
import torch

import sysid.solver.simulator as simulator
from sysid import Knots, PolyDecay, RotorModel, SimulationError, load_params
from sysid.solver.integrators import RK4
from sysid.solver.simulator import simulate
from sysid.solver.stepping import step_chunk, step_rows

P = load_params()
F64 = torch.float64


def _as_compiled(*args, **kw):
    """The uncompiled step behind the compiled loop's logic (no mode plan, ``CHUNK_STEPS`` per chunk)."""
    return step_rows(*args, **kw)


@pytest.fixture(params=["eager", "compiled_loop"])
def chunked(request, monkeypatch):
    """Patches ``simulate`` into its chunked loop: eager, or the compiled loop's with uncompiled functions."""
    @contextlib.contextmanager
    def use():
        with monkeypatch.context() as m:
            m.setattr(simulator, "chunk_function", lambda compile: step_chunk)
            if request.param == "compiled_loop":
                m.setattr(simulator, "step_function", lambda compile: _as_compiled)
            yield
    return use


def _plain(*args, **kw):
    """``simulate`` step by step (no chunks)."""
    old = simulator.chunk_function
    simulator.chunk_function = lambda compile: None
    try:
        return simulate(*args, **kw)
    finally:
        simulator.chunk_function = old


def _mix(B, seed):
    g = torch.Generator().manual_seed(seed)
    k = torch.rand(B, 41, generator=g, dtype=F64) * 6 - 3
    k[:, :6] = 3.0
    return [PolyDecay(3.0, 0.01 + 0.19 * torch.rand(B, generator=g, dtype=F64),
                      0.5 + 7.5 * torch.rand(B, generator=g, dtype=F64)), Knots(k)]


def _same(a, b):
    assert torch.equal(a.mode_log, b.mode_log)
    assert torch.equal(a.launched, b.launched) and torch.equal(a.failed, b.failed)
    assert torch.allclose(a.t_launch, b.t_launch, atol=1e-11, rtol=0, equal_nan=True)
    # event times are located to a 1e-9 step fraction: round-off of the inputs moves them that much
    assert torch.allclose(a.omega_launch, b.omega_launch, atol=1e-8, rtol=0, equal_nan=True)
    assert torch.allclose(a.mode_times, b.mode_times, atol=1e-11, rtol=0, equal_nan=True)
    assert torch.allclose(a.peak_tension, b.peak_tension, atol=1e-9, rtol=0, equal_nan=True)
    assert torch.allclose(a.min_tension, b.min_tension, atol=1e-9, rtol=0, equal_nan=True)
    assert a.failure == b.failure


def test_chunked_loop_gives_the_step_by_step_results(chunked):
    q = P.replace(**{"friction.coulomb": 1.0, "friction.static": 2.85, "actuator.damping": 0.3,
                     "actuator.mass": 0.005})                       # slack lines, rotor stops and sticks
    for params in (P, q):
        for prof in _mix(12, seed=4):
            plain = _plain(RotorModel(), params, prof)
            with chunked():
                chunk = simulate(RotorModel(), params, prof)
            _same(plain, chunk)


def test_chunked_loop_fails_rows_as_the_plain_loop(chunked):
    """Non-finite rows, the event limit and the step limit: same statuses, reasons and frozen results."""
    degenerate = -P.leg.projectile_mass * P.leg.projectile_radius ** 2
    c = torch.tensor(P.actuator.damping, dtype=F64, requires_grad=True)
    q = P.replace(**{"actuator.damping": c,
                     "leg.arm_inertia": torch.tensor([P.leg.arm_inertia, degenerate], dtype=F64)})
    slack = P.replace(**{"friction.coulomb": 1.0, "friction.static": 2.85, "actuator.damping": 0.3,
                         "leg.arm_inertia": 3e-4})
    tiny = slack.replace(**{"actuator.mass": 1e-6})
    k = [[3.0] * 8 + [0.0] * 33, [3.0] * 41, [3.0] * 7 + [-3.0] * 2 + [0.0] * 32]
    cases = [(q, PolyDecay(3.0, torch.full((2,), 0.1, dtype=F64), 2.0), {}),
             (slack, Knots(k), dict(max_events=3, t_end=0.2)),
             (tiny, Knots([k[2], k[2]]), dict(max_events=4, t_end=0.06))]   # batch 2: chunked eager too
    for params, prof, kw in cases:
        plain = _plain(RotorModel(), params, prof, throw=False, **kw)
        with chunked():
            chunk = simulate(RotorModel(), params, prof, throw=False, **kw)
            if any(plain.failed.tolist()):
                with pytest.raises(SimulationError, match=plain.failure[-1].split(" ")[0]):
                    simulate(RotorModel(), params, prof, **kw)
        _same(plain, chunk)
    # the failed row left nothing non-finite in the graph: the healthy row's gradient is the plain loop's
    plain = _plain(RotorModel(), q, cases[0][1], throw=False)
    g1, = torch.autograd.grad(plain.omega_launch[0], c)
    with chunked():
        chunk = simulate(RotorModel(), q, cases[0][1], throw=False)
    g2, = torch.autograd.grad(chunk.omega_launch[0], c)
    assert plain.status == chunk.status == ("launched", "failed")
    assert math.isfinite(float(g2)) and float(g2) == pytest.approx(float(g1), rel=1e-9)


def _taut_state(backs):
    """Two rows of a fast and a slow decay, each ``backs[b]`` steps before its launch in the taut mode:
    ``(model, params, ctx, t, x, mode, k1, aux, u, g0)`` as the loop holds them before a chunk."""
    from sysid.solver.simulator import _Ctx, _eager_params
    model, prof = RotorModel(), PolyDecay(3.0, torch.tensor([0.02, 0.2], dtype=F64), 2.0)
    p = _eager_params(P, F64, "cpu")
    ctx = _Ctx(model, p, prof, prof.f0 if isinstance(prof.f0, torch.Tensor) else torch.zeros(2, dtype=F64))
    tr = simulate(model, P, prof, dense=True).trajectory
    i = [int((tr.valid[b] & (tr.mode[b] == model.TAUT)).nonzero()[-back, 0]) for b, back in enumerate(backs)]
    t = torch.stack([tr.t[b, i[b]] for b in range(2)])
    x = torch.stack([tr.x[b, i[b]] for b in range(2)])
    mode = torch.stack([tr.mode[b, i[b]] for b in range(2)])
    k1, aux, u = ctx.evaluate(t, x, mode)
    g0 = model.guards(t, x, u, aux, p, mode)
    return model, p, ctx, t, x, mode, k1, aux, u, g0


def test_step_chunk_stops_each_row_before_its_first_eventful_step():
    """Row-wise: the chunk's end is the state after the steps before the first crossing, as step_rows gives them."""
    # both rows armed and spring-driven, 12 and 20 steps before their launch (the spring's end)
    model, p, ctx, t, x, mode, k1, aux, u, g0 = _taut_state((12, 20))
    active = torch.ones(2, dtype=torch.bool)
    n = 40
    out = step_chunk(model, RK4(), ctx, t, x, k1, g0, aux, u, torch.full((2,), -math.inf, dtype=F64),
                     torch.full((2,), math.inf, dtype=F64), mode, active, 0.5, 1e-3, n=n)
    stopped, bad, taken = out[8].tolist()
    assert stopped == 1 and bad == 0 and out[9].tolist() == [True, True]
    ks = []
    for b in range(2):   # the same row stepped one step at a time until its first crossing
        tb, xb, kb, gb = t[b:b + 1], x[b:b + 1], k1[b:b + 1], g0[b:b + 1]
        for k in range(n):
            x1, t1, h, f1, aux1, u1, g1, crossed, grazing = step_rows(model, RK4(), ctx.index(torch.tensor([b])), tb, xb,
                                                                      kb, gb, mode[b:b + 1], active[:1], 0.5, 1e-3)
            if bool((crossed | grazing).any()):
                break
            tb, xb, kb, gb = t1, x1, f1, g1
        ks.append(k)
        assert float(out[0][b]) == pytest.approx(float(tb[0]), abs=1e-15)
        assert torch.allclose(out[1][b], xb[0], rtol=1e-13, atol=1e-15)
    assert 0 < ks[0] < ks[1] < n and taken == ks[1]   # each row stopped at its own first eventful step


def test_step_chunk_reports_which_rows_stopped():
    """A row that steps through the whole chunk is not among the stopped rows: the loop goes on with it."""
    # row 0 is 3 steps before its launch, row 1 is 30 steps before its own: a 10-step chunk stops row 0 only
    model, p, ctx, t, x, mode, k1, aux, u, g0 = _taut_state((3, 30))
    out = step_chunk(model, RK4(), ctx, t, x, k1, g0, aux, u, torch.full((2,), -math.inf, dtype=F64),
                     torch.full((2,), math.inf, dtype=F64), mode, torch.ones(2, dtype=torch.bool), 0.5, 1e-3, n=10)
    assert out[8].tolist() == [1, 0, 10] and out[9].tolist() == [True, False]
    assert float(out[0][1] - t[1]) == pytest.approx(10e-3, abs=1e-12)   # row 1 took all 10 steps


def test_round_of_chunks_handles_events_of_rows_that_stopped_at_different_chunks(monkeypatch):
    """Rows stop in different chunk calls of one round and wait there: the results stay the step-by-step ones."""
    seq = []

    def chunk_fn(*args, **kw):
        out = step_chunk(*args, **kw)
        seq.append("stop" if bool(out[9].any()) else "chunk")
        return out

    def step_fn(*args, **kw):
        seq.append("step")
        return step_rows(*args, **kw)
    monkeypatch.setattr(simulator, "chunk_function", lambda compile: chunk_fn)
    monkeypatch.setattr(simulator, "step_function", lambda compile: step_fn)   # the compiled loop: 4-step chunks
    prof = _mix(16, seed=11)[1]
    chunk = simulate(RotorModel(), P, prof)
    monkeypatch.undo()
    _same(_plain(RotorModel(), P, prof), chunk)
    # a chunk that stopped rows was followed by another chunk of the same round (no single step between)
    assert any(a == "stop" and b in ("stop", "chunk") for a, b in zip(seq, seq[1:]))
    assert seq.count("step") < seq.count("stop")    # fewer event rounds than chunks that stopped a row


def test_event_blocks_of_the_compiled_loop_give_the_eager_search(monkeypatch):
    """The compiled loop's event searches (Illinois in gated blocks, the grazing zoom as one region),
    run uncompiled: the same events, times and launch rates as the eager loop's searches."""
    import sysid.solver.events as events
    used = {"illinois": 0, "zoom": 0}

    def counted(name, fn):
        def run(*args, **kw):
            used[name] += 1
            return fn(*args, **kw)
        return lambda: run
    monkeypatch.setattr(events, "_compiled_illinois", counted("illinois", events.illinois_block))
    monkeypatch.setattr(events, "_compiled_zoom", counted("zoom", events.zoom_levels))
    monkeypatch.setattr(events, "_compiled_evaluation", lambda: events._evaluation)
    monkeypatch.setattr(events, "_compiled_reset", lambda: events._reset)
    monkeypatch.setattr(simulator, "chunk_function", lambda compile: step_chunk)
    monkeypatch.setattr(simulator, "step_function", lambda compile: _as_compiled)
    q = P.replace(**{"friction.coulomb": 1.0, "friction.static": 2.85, "actuator.damping": 0.3,
                     "actuator.mass": 0.005})                       # slack lines, rotor stops and sticks
    advance = simulator._advance

    def eager_search(*args):   # the compiled loop with the eager loops' searches
        return advance(*args[:-1], False)
    for params in (P, q):
        for prof in _mix(12, seed=4) + [_mix(1, seed=5)[1]]:
            blocks = simulate(RotorModel(), params, prof, compile=True)
            with monkeypatch.context() as m:
                m.setattr(simulator, "_advance", eager_search)
                ref = simulate(RotorModel(), params, prof, compile=True)
            # the blocks take exactly the eager loops' iterations: the same values, not only close ones
            for name in ("t_launch", "omega_launch", "mode_times", "peak_tension"):
                assert torch.equal(getattr(ref, name).nan_to_num(), getattr(blocks, name).nan_to_num()), name
            assert torch.equal(ref.mode_log, blocks.mode_log)
            with monkeypatch.context() as m:
                m.setattr(simulator, "chunk_function", lambda compile: None)
                m.setattr(simulator, "step_function", lambda compile: step_rows)
                _same(simulate(RotorModel(), params, prof), blocks)
    assert used["illinois"] > 0 and used["zoom"] > 0


def _compiled_loop_uncompiled(monkeypatch, used):
    """``simulate(..., compile=True)``'s loop with every compiled region run as the plain function."""
    import sysid.solver.events as events

    def counted(name, fn):
        def run(*args, **kw):
            used[name] += 1
            return fn(*args, **kw)
        return lambda: run
    for name, fn in (("evaluation", events._evaluation), ("reset", events._reset)):
        monkeypatch.setattr(events, f"_compiled_{name}", counted(name, fn))
    monkeypatch.setattr(events, "_compiled_illinois", lambda: events.illinois_block)
    monkeypatch.setattr(events, "_compiled_zoom", lambda: events.zoom_levels)
    monkeypatch.setattr(simulator, "chunk_function", lambda compile: step_chunk)
    monkeypatch.setattr(simulator, "step_function", lambda compile: _as_compiled)


def test_compiled_loop_evaluations_and_resets_give_the_eager_results(monkeypatch):
    """The compiled loop's event evaluations (located state, bracket samples, entry checks) and its
    reset with the entry checks' first evaluation in one region: the eager loop's events and values."""
    used = {"evaluation": 0, "reset": 0}
    _compiled_loop_uncompiled(monkeypatch, used)
    q = P.replace(**{"friction.coulomb": 1.0, "friction.static": 2.85, "actuator.damping": 0.3,
                     "actuator.mass": 0.005})                       # slack lines, rotor stops and sticks
    results = []
    for params in (P, q):
        for prof in _mix(12, seed=6) + [_mix(1, seed=7)[1]]:
            results.append((params, prof, simulate(RotorModel(), params, prof, compile=True)))
    assert used["evaluation"] > 0 and used["reset"] > 0
    monkeypatch.undo()
    for params, prof, res in results:
        _same(simulate(RotorModel(), params, prof), res)


def test_compiled_loop_with_gradients_evaluates_with_the_graph(monkeypatch):
    """Where a parameter or the profile requires grad the compiled loop's event evaluations keep the
    graph (no region without gradients): the gradients are the eager loop's."""
    used = {"evaluation": 0, "reset": 0}
    _compiled_loop_uncompiled(monkeypatch, used)
    c = torch.tensor(P.actuator.damping, dtype=F64, requires_grad=True)
    k = _mix(2, seed=8)[1].values.clone().requires_grad_(True)
    for params, prof, wrt in ((P.replace(**{"actuator.damping": c}), _mix(2, seed=8)[1], c), (P, Knots(k), k)):
        g, = torch.autograd.grad(simulate(RotorModel(), params, prof, compile=True).omega_launch.sum(), wrt)
        with monkeypatch.context() as m:
            m.setattr(simulator, "chunk_function", lambda compile: None)
            m.setattr(simulator, "step_function", lambda compile: step_rows)
            g_ref, = torch.autograd.grad(simulate(RotorModel(), params, prof).omega_launch.sum(), wrt)
        assert torch.isfinite(g).all() and bool((g != 0).any())
        assert torch.allclose(g, g_ref, rtol=1e-6, atol=1e-9)
    assert used == {"evaluation": 0, "reset": 0}
    # without gradients (no_grad) the same call uses them
    with torch.no_grad():
        simulate(RotorModel(), P.replace(**{"actuator.damping": c}), _mix(2, seed=8)[1], compile=True)
    assert used["evaluation"] > 0 and used["reset"] > 0
