"""The causal layer: derived graph, interventions as data, bit-identity where it must hold."""

import dataclasses
import math

import numpy as np
import pytest

from counterfault.control.controller import PIController
from counterfault.control.profiles import Constant, Ramp, Sine
from counterfault.scm.interventions import Fault, ReplaceMechanism, SetParameter, SetVariable, World
from counterfault.sim.codegen import generate_source
from counterfault.sim.engine import Exogenous, SimOptions, build_batch, simulate


def closed_loop(plant, worlds, seeds=(0,), duration=0.5, ref=None, record=1000.0, **options):
    return simulate(
        plant,
        worlds,
        controller=PIController(),
        exogenous=Exogenous(reference=ref or Sine(1.0, 1.0), load=Constant(0.05)),
        options=SimOptions(duration=duration, record_rate=record, **options),
        seeds=seeds,
    )


def same(res, a, b):
    return np.array_equal(res.records[a], res.records[b]) and all(
        np.array_equal(v[a], v[b]) for v in res.final_state.values()
    )


def test_derived_graph_has_the_papers_edges(plant):
    g = plant.graph()
    for a, b in [
        ("u_el", "u_in"),
        ("u_in", "i_a"),
        ("i_a", "tau_m"),
        ("tau_m", "omega"),
        ("omega", "theta"),
        ("omega", "e_b"),
        ("e_b", "i_a"),
        ("i_a", "P_cu"),
        ("P_cu", "T_w"),
        ("T_w", "R_a"),
        ("R_a", "i_a"),
        ("omega", "P_h"),
        ("P_h", "T_h"),
        ("T_h", "T_w"),
        ("T_w", "T_h"),
        ("FEF3", "u_drop"),
        ("FEF4", "k_m"),
        ("k_m", "e_b"),
        ("k_m", "tau_m"),
    ]:
        assert g.has_edge(a, b), (a, b)
    assert not g.has_edge("theta", "i_a")  # only through the gate and the drop


def test_do_Tw_cuts_the_edges_into_Tw_and_holds_it_in_the_simulation(plant, nominal):
    g = plant.graph(cut=("T_w",))
    assert g.in_degree("T_w") == 0 and g.has_edge("T_w", "R_a")
    w = World("held", nominal, interventions=(SetVariable("T_w", 350.0),))
    res = closed_loop(plant, [w])
    assert np.all(res.channel("T_w", 0) == 350.0)


def test_an_intervention_window_starts_and_ends_on_time(plant, nominal):
    w = World("w", nominal, interventions=(SetVariable("omega", 0.0, start=0.2, end=0.3),))
    res = closed_loop(plant, [w])
    om = res.channel("omega", 0)
    t = res.time
    assert np.all(om[(t > 0.2005) & (t < 0.3)] == 0.0)
    assert np.any(om[t > 0.35] != 0.0)


def test_replacing_a_mechanism_and_a_windowed_parameter_change_run_as_data(plant, nominal):
    worlds = [
        World("base", nominal),
        World("no_friction", nominal, interventions=(ReplaceMechanism("tau_f", "0.0"),)),
        World("heavy", nominal, interventions=(SetParameter("J", 3 * nominal["J"], 0.1, 0.4),)),
    ]
    res = closed_loop(plant, worlds)
    assert not same(res, 0, 1) and not same(res, 0, 2)
    # before the window opens the windowed change is bit-identical to the base world
    early = res.time < 0.1
    assert np.array_equal(res.records[0][:, early], res.records[2][:, early])


def test_changing_a_fault_magnitude_or_window_does_not_change_the_compiled_kernel(plant, nominal):
    # magnitudes and windows are runtime data: the batch structure, hence the code, is the same
    exo, opts = Exogenous(), SimOptions(duration=0.01)
    small = build_batch(plant, [World("a", nominal, faults=(Fault("FMF1", 1e-5),))], exo, opts)
    big = build_batch(
        plant, [World("a", nominal, faults=(Fault("FMF1", 5e-5, start=1.0, end=2.0),))], exo, opts
    )
    assert small.spec == big.spec
    assert generate_source(small.spec) == generate_source(big.spec)
    # a structural change (a replaced mechanism) does change it
    other = build_batch(
        plant, [World("a", nominal, interventions=(ReplaceMechanism("tau_f", "0.0"),))], exo, opts
    )
    assert generate_source(other.spec) != generate_source(small.spec)


def test_inactive_or_zero_faults_give_bit_identical_trajectories(plant, nominal):
    worlds = [
        World("healthy", nominal),
        World("zero", nominal, faults=(Fault("FMF2", 0.0), Fault("FEF1", 0.0))),
        World("later", nominal, faults=(Fault("FEF2", 1.0, start=5.0),)),  # after the run
    ]
    res = closed_loop(plant, worlds)
    assert same(res, 0, 1) and same(res, 0, 2)


def test_FEF3_changes_nothing_while_theta_stays_outside_its_sector(plant, nominal):
    hold = Constant(math.pi / 2)
    worlds = [
        World("healthy", nominal, initial={"theta": math.pi / 2}),
        World("fef3", nominal, faults=(Fault("FEF3", 2.0),), initial={"theta": math.pi / 2}),
    ]
    res = closed_loop(plant, worlds, ref=hold)
    assert same(res, 0, 1)
    # and it does act once the rotor enters the sector
    worlds = [World("healthy", nominal), World("fef3", nominal, faults=(Fault("FEF3", 2.0),))]
    res = closed_loop(plant, worlds, ref=Constant(0.0))
    assert not same(res, 0, 1)


def test_a_world_computes_the_same_bits_alone_or_in_any_lane_of_a_batch(plant, nominal):
    target = World("target", nominal, faults=(Fault("FMF1", 5 * nominal["k_r"]),))
    alone = closed_loop(plant, [target])
    others = [World(f"o{i}", dict(nominal, J=nominal["J"] * (1 + 0.01 * i))) for i in range(9)]
    for pos in (0, 5, 9):
        batch = others[:pos] + [target] + others[pos:]
        res = closed_loop(plant, batch)
        assert np.array_equal(res.records[pos], alone.records[0]), pos


def test_same_seed_same_bits_other_seed_other_noise(plant, nominal):
    a = closed_loop(plant, [World("w", nominal)], seeds=(7,))
    b = closed_loop(plant, [World("w", nominal)], seeds=(7,))
    c = closed_loop(plant, [World("w", nominal)], seeds=(8,))
    assert np.array_equal(a.records, b.records)
    ia, ic = a.channel("i_meas", 0), c.channel("i_meas", 0)
    assert not np.array_equal(ia, ic)
    # the noise is an exogenous input of sigma 0.02 A on the current sensor
    assert np.std(ia - a.channel("i_a", 0)) == pytest.approx(0.02, rel=0.15)


def test_worlds_of_one_group_share_noise_and_other_groups_do_not(plant, nominal):
    worlds = [
        World("a", nominal, group=0),
        World("b", nominal, group=0),
        World("c", nominal, group=1),
    ]
    res = closed_loop(plant, worlds, seeds=(1, 2))
    assert same(res, 0, 1) and not same(res, 0, 2)


def test_a_worlds_bits_do_not_depend_on_how_many_noise_groups_its_batch_has(plant, nominal):
    # The kernel reads a world's noise sample as a broadcast with one noise group, a select
    # with two and a gather with more (codegen.sensor_block): three code paths that must give
    # the same bits.  Nine worlds (a whole vector and a remainder on any lane width) that
    # differ in R0, simulated with seed 5 as the only group, then beside 9 and 18 more worlds
    # of other groups (where they are group 1 of 2, and group 2 of 3).
    base = [World(f"w{i}", dict(nominal, R0=nominal["R0"] * (1 + 0.01 * i))) for i in range(9)]

    def grouped(g):
        return [dataclasses.replace(w, name=f"{w.name}/{g}", group=g) for w in base]

    one = closed_loop(plant, base, seeds=(5,))
    two = closed_loop(plant, grouped(0) + grouped(1), seeds=(6, 5))
    three = closed_loop(plant, grouped(0) + grouped(1) + grouped(2), seeds=(6, 7, 5))
    for i in range(9):
        assert np.array_equal(one.records[i], two.records[9 + i])
        assert np.array_equal(one.records[i], three.records[18 + i])
        assert np.array_equal(two.records[i], three.records[i])
    assert not np.array_equal(one.records[0], two.records[0])  # another seed, other noise


def test_a_worlds_bits_do_not_depend_on_the_block_length(plant, nominal):
    # the kernel steps a block per call (state, counters and noise streams carry over): blocks
    # of 0.05 s (10 calls), 0.13 s (the last one short) and the default (one call) agree
    worlds = [World(f"w{i}", dict(nominal, R0=nominal["R0"] * (1 + 0.02 * i))) for i in range(9)]
    runs = [closed_loop(plant, worlds, block_seconds=b) for b in (0.05, 0.13, None)]
    for r in runs[1:]:
        assert np.array_equal(runs[0].records, r.records)
        for name in plant.state_names:
            assert np.array_equal(runs[0].final_state[name], r.final_state[name])
    with pytest.raises(ValueError, match="block_seconds"):
        SimOptions(duration=1.0, block_seconds=0.0)


def test_recording_only_the_first_worlds_changes_no_bit(plant, nominal):
    # record_worlds=k records worlds 0..k-1 (the kernel writes the rows below REC.shape[0]):
    # their records, and every world's reductions and final state, are those of a call that
    # records all; a world left out is refused by name, not read from another row
    worlds = [World(f"w{i}", dict(nominal, R0=nominal["R0"] * (1 + 0.02 * i))) for i in range(11)]
    full = closed_loop(plant, worlds, block_seconds=0.1)
    for k in (0, 1, 3):
        part = simulate(
            plant,
            worlds,
            controller=PIController(),
            exogenous=Exogenous(reference=Sine(1.0, 1.0), load=Constant(0.05)),
            options=SimOptions(duration=0.5, record_rate=1000.0, block_seconds=0.1),
            record_worlds=k,
        )
        assert part.records.shape == (k,) + full.records.shape[1:]
        assert np.array_equal(part.records, full.records[:k])
        for name in plant.state_names:
            assert np.array_equal(part.final_state[name], full.final_state[name])
        assert (k == 0 or part.recorded(k - 1)) and not part.recorded(k)
        with pytest.raises(ValueError, match=f"world 'w{k}' was not recorded"):
            part.channel("T_w", k)
    for bad in (-1, 12, 1.5, True):
        with pytest.raises(ValueError, match="record_worlds must be an integer in"):
            simulate(plant, worlds[:11], options=SimOptions(duration=0.01), record_worlds=bad)


def test_the_compiled_noise_is_numpys_standard_normal_stream():
    # sensors.normal draws gen.standard_normal in numba (NumPy's ziggurat on the same bit
    # generator): the same samples, and the same generator state after them, exactly; sizes
    # from 1 to 10^5 drawn in pieces cover the ziggurat's wedge and tail paths (~1.2 % and
    # ~0.03 % of samples) many times
    from counterfault.sensors.normal import fill_standard_normal

    for seed in (0, 1, 12345, 2**62 + 7):
        a = np.random.Generator(np.random.PCG64(seed))
        b = np.random.Generator(np.random.PCG64(seed))
        for m in (1, 2, 7, 1000, 100_003):
            got = np.empty(m)
            fill_standard_normal(a, got)
            assert np.array_equal(got, b.standard_normal(m))
        assert a.bit_generator.state == b.bit_generator.state
    block = np.zeros((2, 3, 10))  # a view into a block, as the engine fills it
    fill_standard_normal(np.random.Generator(np.random.PCG64(9)), block[1, 2, :4])
    assert np.array_equal(
        block[1, 2, :4], np.random.Generator(np.random.PCG64(9)).standard_normal(4)
    )
    assert not block[1, 2, 4:].any() and not block[0].any()


def test_a_run_can_start_from_any_state_and_time(plant, nominal):
    full = closed_loop(plant, [World("w", nominal)], duration=1.0, record=None)
    mid = closed_loop(plant, [World("w", nominal)], duration=0.5, record=None)
    # restarting from the final state reproduces the plant state trajectory's continuation
    # up to the controller's integrator (not carried over), so compare against physics only
    start = mid.final(0)
    cont = simulate(
        plant,
        [World("w", nominal, initial=start)],
        controller=PIController(),
        exogenous=Exogenous(reference=Sine(1.0, 1.0), load=Constant(0.05)),
        options=SimOptions(duration=0.5, t0=0.5, record_rate=1000.0),
    )
    assert cont.time[0] == pytest.approx(0.5)
    assert cont.final(0)["theta"] == pytest.approx(full.final(0)["theta"], abs=0.05)


def test_the_saturated_tanh_variant_changes_no_bit(plant, nominal):
    # Sine(1 rad, 1 Hz): |omega| sweeps through 0 (tanh(omega/eps) not saturated, the full
    # step runs) and up to ~6 rad/s (saturated); worlds of the batch differ in eps, so in some
    # chunks some lanes saturate while others do not.
    worlds = [
        World(f"eps{i}", dict(nominal, eps=nominal["eps"] * (1 + 3 * i))) for i in range(5)
    ] + [World("fmf2", nominal, faults=(Fault("FMF2", 0.002),))]

    fast = closed_loop(plant, worlds, duration=1.0, saturated_variant=True)
    full = closed_loop(plant, worlds, duration=1.0, saturated_variant=False)
    assert np.array_equal(fast.records, full.records)
    for name in plant.state_names:
        assert np.array_equal(fast.final_state[name], full.final_state[name])
    # and the run did visit both regimes
    omega = full.records[:, full.channels.index("omega")]
    assert (np.abs(omega) < 19.1 * nominal["eps"]).any() and (np.abs(omega) > 2.0).any()


def test_the_saturated_exp_variant_changes_no_bit(plant, nominal):
    # a ramp to 2000 rpm from rest: exp(-(omega / omega_C)**2) flushes to 0 once |omega| >
    # sqrt(708) omega_C (133 rad/s nominal; 213 rad/s for 1.6 omega_C, above the reference's
    # 209 rad/s); the worlds differ in omega_C and eps, so a chunk's lanes cross their limits
    # at different steps and every variant of the cascade runs: exp and tanh saturated, tanh
    # only, the full step.  Records at 10 kHz: every step is compared.
    worlds = [
        World(f"w{i}", dict(nominal, omega_C=nominal["omega_C"] * c, eps=nominal["eps"] * e))
        for i, (c, e) in enumerate([(1.0, 1.0), (0.5, 3.0), (1.2, 1.0), (1.6, 8.0), (0.8, 0.5)])
    ] + [World("fmf2", nominal, faults=(Fault("FMF2", 0.002),))]
    ref = Ramp(slope=209.43951023931953)
    kw = dict(duration=0.6, ref=ref, record=10000.0)
    fast = closed_loop(plant, worlds, saturated_variant=True, **kw)
    full = closed_loop(plant, worlds, saturated_variant=False, **kw)
    assert fast.records.tobytes() == full.records.tobytes()
    for name in plant.state_names:
        assert fast.final_state[name].tobytes() == full.final_state[name].tobytes()
    omega = full.records[:, full.channels.index("omega")]
    arg = omega / np.array([w.parameters["omega_C"] for w in worlds])[:, None]
    assert (arg**2 > 708.0).any() and (arg**2 < 708.0).any()  # both sides of exp's limit
    assert (np.abs(omega) < 19.1 * nominal["eps"]).any()  # and of tanh's


def test_threads_and_chunking_change_no_bit(plant, nominal):
    # 40 worlds on one thread (one chunk, called directly) against chunks of 16 on the thread
    # pool (the parallel path, where chunks share the state arrays the kernel declares noalias)
    import numba

    worlds = [World(f"w{i}", dict(nominal, J=nominal["J"] * (1 + 0.01 * i))) for i in range(40)]

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        one = closed_loop(plant, worlds, duration=0.3, chunk=64)
    finally:
        numba.set_num_threads(threads)
    assert np.array_equal(one.records, closed_loop(plant, worlds, duration=0.3, chunk=16).records)


def test_fault_windows_open_and_close_at_the_first_step_at_or_past_each_edge(plant, nominal):
    # The kernel re-reads a fault's window only at steps that reach some world's next window
    # edge (codegen: FE, t_edge).  Every world here has its own edges, several fall inside one
    # block (blocks of 100 steps), one on a step, one between steps, one on a block's first
    # step; FEF2 (1 V) changes di/dt in the step it acts, so a world's current leaves its
    # reference world's exactly one record (one step) after the first step the fault acts in.
    # The step k acts iff start <= k dt < end, with k dt computed as the kernel computes it.
    dt, n = 1e-4, 600
    t = np.arange(n) * dt
    edges = [
        (0.0123, math.inf),  # on a step (up to rounding: the test computes it as the kernel)
        (0.01235, math.inf),  # between two steps
        (0.02, math.inf),  # the first step of a block
        (0.0123, 0.0124),  # open for about one step
        (0.0, 0.00251),  # from the start
        (0.0301, 0.0302),
        (0.04, 0.04005),  # shorter than a step: acts in the step at 0.04 only if 0.04 >= start
    ]
    worlds = [World("none", nominal)]
    for i, (a, b) in enumerate(edges):
        worlds.append(World(f"w{i}", nominal, faults=(Fault("FEF2", 1.0, start=a, end=b),)))
        worlds.append(World(f"open{i}", nominal, faults=(Fault("FEF2", 1.0, start=a),)))
    res = closed_loop(plant, worlds, duration=n * dt, record=1 / dt, block_seconds=0.01)
    i_none = res.channel("i_a", "none")

    def first_difference(x, y):
        d = np.flatnonzero(x != y)
        return int(d[0]) if d.size else None

    for i, (a, b) in enumerate(edges):
        acts = np.flatnonzero((t >= a) & (t < b))
        i_w, i_open = res.channel("i_a", f"w{i}"), res.channel("i_a", f"open{i}")
        assert first_difference(i_w, i_none) == acts[0] + 1, (a, b)
        assert first_difference(i_open, i_none) == acts[0] + 1, a
        if math.isfinite(b):
            # the closed window acts no more from the first step at or past its end
            assert first_difference(i_w, i_open) == acts[-1] + 2, (a, b)


def test_chunks_are_whole_cache_lines_of_aligned_rows_and_cover_the_batch():
    # false sharing: two threads writing one cache line at every step (docs/performance.md)
    import numba

    from counterfault.sim.engine import MIN_PARALLEL_CHUNK, _layout, _line_aligned

    for shape in [(5, 72), (19, 256), (1, 8), (3, 3)]:
        a = _line_aligned(np.arange(math.prod(shape), dtype=float).reshape(shape))
        assert a.ctypes.data % 64 == 0 and a.flags.c_contiguous
        assert np.array_equal(a, np.arange(math.prod(shape), dtype=float).reshape(shape))
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs 2 numba threads")
    threads = numba.get_num_threads()
    numba.set_num_threads(2)
    try:
        for n in (33, 40, 70, 72, 100, 256, 257, 1000):
            for max_chunk in (16, 32, 64):
                padded, edges = _layout(n, max_chunk)
                sizes = np.diff(edges)
                assert edges[0] == 0 and edges[-1] == padded >= n
                assert np.all(sizes % 8 == 0) and np.all(sizes >= MIN_PARALLEL_CHUNK)
                assert sizes.max() <= max(max_chunk, 16) + 8  # as equal as whole lines allow
                half = np.searchsorted(edges, padded / 2)
                assert abs(edges[half] - padded / 2) <= max(sizes)  # the threads' shares
    finally:
        numba.set_num_threads(threads)
