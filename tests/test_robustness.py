"""Robustness studies: seeding, batching, backends, files (resume, refusal), summary, bad input."""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import time

import numpy as np
import pandas as pd
import pandas.testing as pdt
import pytest

import counterfault.experiments.robustness as rb
from counterfault.experiments.robustness import (
    DRAWN,
    Criterion,
    resolve_criteria,
    resolve_parameters,
    run_seeds,
    run_study,
    wilson_interval,
)
from counterfault.io.scenario import load_scenario
from counterfault.responsibility.analysis import explain


@pytest.fixture(scope="module")
def ripple():
    """angle-ripple cut to 5 s: the rotor passes the damaged sector once, nothing overheats."""
    return load_scenario("angle-ripple").model_copy(update={"duration": 5.0})


@pytest.fixture(scope="module")
def reference(ripple):
    """6 runs computed in the driver, one batch of 2 runs at a time."""
    return run_study(ripple, 6, batch_size=2)


def _same(a: pd.DataFrame, b: pd.DataFrame) -> None:
    pdt.assert_frame_equal(a, b, check_exact=True)


# -- statistics and seeds --------------------------------------------------------------------
def test_wilson_interval_known_values():
    lo, hi = wilson_interval(84, 100)
    # closed form with z = 1.96: centre 0.827421, half-width 0.071633
    z = 1.959963984540054
    p, n = 0.84, 100
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    assert (lo, hi) == pytest.approx((c - h, c + h), abs=1e-15)
    assert lo == pytest.approx(0.7558, abs=5e-5) and hi == pytest.approx(0.8990, abs=5e-5)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0
    assert wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=5e-5)
    assert all(math.isnan(v) for v in wilson_interval(0, 0))


def test_run_seeds_depend_only_on_root_and_index():
    g1, s1 = run_seeds(7, 3)
    g2, s2 = run_seeds(7, 3)
    assert s1 == s2 and np.array_equal(g1.random(5), g2.random(5))
    seeds = {run_seeds(7, i)[1] for i in range(50)} | {run_seeds(8, i)[1] for i in range(50)}
    assert len(seeds) == 100
    assert all(0 <= s < 2**63 for s in seeds)


def test_default_criteria_and_parameters():
    ar = resolve_criteria(load_scenario("angle-ripple"))
    assert ar == (Criterion(("FEF3",), "angle_ripple"), Criterion(("FMF2",), "winding_overheat"))
    ov = resolve_criteria(load_scenario("overheating"))
    assert ov == (Criterion(("FMF1",), "winding_overheat"),)
    assert resolve_parameters(load_scenario("overheating")) == DRAWN
    generic = resolve_criteria(load_scenario("angle-ripple"), {"FMF2+FEF3": "angle_ripple"})
    assert generic == (Criterion(("FEF3", "FMF2"), "angle_ripple"),)
    assert generic[0].text == "FEF3+FMF2 necessary for the angle-synchronous ripple"
    assert not {"eps", "T_ref"} & set(DRAWN)
    assert not any(p.startswith(("fef", "fmf")) for p in DRAWN)


# -- determinism: workers, batching, backends --------------------------------------------------
def test_per_run_results_do_not_depend_on_batching_or_workers(ripple, reference):
    t = reference.table
    assert list(t["run"]) == list(range(6))
    _same(t, run_study(ripple, 6, batch_size=3).table)
    _same(t, run_study(ripple, 6, batch_size=1).table)
    _same(t, run_study(ripple, 6, workers=2, batch_size=3).table)  # two spawned processes
    # a run of a batch computes bit for bit as the same comparison simulated alone
    nominal = ripple.nominal_parameters()
    for i in (0, 4):
        drawn = {p: float(t[f"param[{p}]"][i]) for p in DRAWN}
        alone = explain(
            ripple, parameters={**nominal, **drawn}, seed=int(t["seed"][i]), record_rate=None
        )
        for b in alone.branches:
            label = "+".join(b.removed) if b.removed else "factual"
            assert b.scores["max_Tw_C"] == t[f"max_Tw_C[{label}]"][i]
            assert b.scores["J_angle"] == t[f"J_angle[{label}]"][i]


def test_draws_stay_within_the_spread(reference, ripple):
    nominal = ripple.nominal_parameters()
    t = reference.table
    for p in DRAWN:
        rel = t[f"param[{p}]"] / nominal[p] - 1.0
        assert (rel.abs() <= 0.25 + 1e-12).all(), p
    assert t[[f"param[{p}]" for p in DRAWN]].nunique().min() == 6  # every run draws anew


def test_mismatch_mode_uses_the_nominal_model_for_counterfactuals(ripple):
    res = run_study(ripple, 3, mode="mismatch", seed=11, criteria={"FEF3": "angle_ripple"})
    t = res.table
    assert "max_Tw_C[model]" in t.columns and "max_Tw_C[factual]" in t.columns
    for i in range(3):
        # the model's factual world and removal worlds are the nominal scenario with this
        # run's noise; the factual world is the drawn motor
        nominal = explain(ripple, seed=int(t["seed"][i]), record_rate=None)
        assert t["max_Tw_C[model]"][i] == nominal.factual.scores["max_Tw_C"]
        assert t["max_Tw_C[FEF3]"][i] == nominal.branch("do(FEF3=0)").scores["max_Tw_C"]
        nominal_params = ripple.nominal_parameters()
        drawn = {p: float(t[f"param[{p}]"][i]) for p in DRAWN}
        real = explain(
            ripple, parameters={**nominal_params, **drawn}, seed=int(t["seed"][i]), record_rate=None
        )
        assert t["max_Tw_C[factual]"][i] == real.factual.scores["max_Tw_C"]


def test_a_run_refused_by_the_simulator_is_a_failed_run_not_a_crash(ripple):
    # eps (the friction tanh width) down to 0.1 * nominal: some draws break the dt bound
    kw = dict(parameters=["eps"], spread=0.9, criteria={"FEF3": "angle_ripple"})
    res = run_study(ripple, 8, batch_size=8, **kw)
    t = res.table
    bad = t[t["status"] == "error"]
    assert 0 < len(bad) < 8
    assert bad["reason"].str.contains("stability bound").all()
    assert not bad["success"].any()
    assert res.errors == len(bad) and {f.run for f in res.failed} >= set(bad["run"])
    _same(t, run_study(ripple, 8, batch_size=1, **kw).table)  # the others are unaffected


def test_negative_controls_are_optional_and_identical_to_the_factual_world():
    sc = load_scenario("overheating").model_copy(update={"duration": 2.0})
    lean = run_study(sc, 3, seed=5).table
    full = run_study(sc, 3, seed=5, negative_controls=True).table
    assert "max_Tw_C[FEF2]" not in lean.columns  # FEF2, FMF2 are inactive in the scenario
    assert full["identical[FEF2]"].all() and full["identical[FMF2]"].all()
    assert (full["dTw_C[FEF2]"] == 0.0).all()
    _same(lean, full[lean.columns])
    mism = run_study(sc, 2, seed=5, mode="mismatch", negative_controls=True).table
    assert mism["identical[FMF2]"].all()  # identical to the model's factual world


# -- files: resume, refusal --------------------------------------------------------------------
class _Stop(Exception):
    pass


def test_a_header_cut_by_an_interruption_is_rewritten_on_resume(ripple, reference, tmp_path):
    out = tmp_path / "study"
    run_study(ripple, 6, out=out, batch_size=2)
    header = (out / "runs.csv").read_text().splitlines()[0]
    (out / "runs.csv").write_text(header[:25])  # killed while writing the header
    res = run_study(ripple, 6, out=out, resume=True, batch_size=2)
    assert res.resumed == 0
    _same(res.table, reference.table)
    assert sorted(pd.read_csv(out / "runs.csv")["run"]) == list(range(6))


def test_interrupted_study_resumes_without_recomputing_or_duplicating(
    ripple, reference, tmp_path, monkeypatch
):
    out = tmp_path / "study"

    def stop_after_first_batch(done, total):
        if done >= 2:
            raise _Stop

    with pytest.raises(_Stop):
        run_study(ripple, 6, out=out, batch_size=2, progress=stop_after_first_batch)
    lines = (out / "runs.csv").read_text().splitlines()
    assert len(lines) == 1 + 2  # header + the finished batch
    # an interruption in the middle of a write leaves an incomplete line: it is recomputed
    with open(out / "runs.csv", "a") as fh:
        fh.write(lines[-1][:40].replace(",1,", ",2,", 1))

    computed: list[int] = []
    real = rb.backends._iter_batch  # what the in-process backend runs

    def counting(study, indices):
        computed.extend(indices)
        yield from real(study, indices)

    monkeypatch.setattr(rb.backends, "_iter_batch", counting)
    calls = []
    res = run_study(
        ripple, 6, out=out, resume=True, batch_size=2, progress=lambda d, n: calls.append((d, n))
    )
    assert sorted(computed) == [2, 3, 4, 5]
    assert res.resumed == 2 and calls[0] == (2, 6) and calls[-1] == (6, 6)
    _same(res.table, reference.table)
    runs = pd.read_csv(out / "runs.csv")["run"]
    assert sorted(runs) == list(range(6))
    # resuming a complete study computes nothing and returns the same table
    computed.clear()
    again = run_study(ripple, 6, out=out, resume=True)
    assert computed == [] and again.resumed == 6
    _same(again.table, reference.table)
    meta, table = rb.load_study(out)
    assert meta["runs"] == 6 and meta["mode"] == "perturbed"
    _same(table, reference.table)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 6 and summary["succeeded"] == reference.succeeded


def test_parquet_copy_and_scenario_by_name(tmp_path, reference):
    pytest.importorskip("pyarrow")
    sc = load_scenario("angle-ripple").model_copy(update={"duration": 5.0})
    res = run_study(sc, 6, out=tmp_path, parquet=True)
    _same(pd.read_parquet(tmp_path / "runs.parquet"), reference.table)
    assert res.to_dict()["out"] == str(tmp_path)
    with pytest.raises(ValueError, match="not a built-in scenario name"):
        run_study("no-such-scenario", 2)


@pytest.fixture(scope="module")
def ripple20():
    """angle-ripple cut to 20 s: long enough for an estimate (at least 10 bins of 1 s)."""
    return load_scenario("angle-ripple").model_copy(update={"duration": 20.0})


@pytest.fixture(scope="module")
def abduced_alone(ripple20):
    """4 abduction runs, one batch each: every run's real motor and analyst in calls of
    their own."""
    return run_study(ripple20, 4, mode="abduction", samples=2, batch_size=1)


def test_an_abduction_batch_steps_its_runs_in_turn_and_changes_no_bit(
    ripple20, abduced_alone, monkeypatch
):
    # a batch of 4: call 1 the real motor of run 0; call k + 2 run k's analyst worlds with
    # run k + 1's real motor (its log world recorded alone, two noise groups); call 5 the
    # analyst of run 3 (5 calls, not 8), each row given out as soon as its call is scored
    import counterfault.experiments.robustness.abduction as ab

    real = ab.simulate_comparison
    calls = []

    def watched(case, worlds, options, seeds, **kw):
        calls.append((len(seeds), kw["record_worlds"], worlds[0].name))
        return real(case, worlds, options, seeds, **kw)

    monkeypatch.setattr(ab, "simulate_comparison", watched)
    seen = []
    stepped = run_study(
        ripple20, 4, mode="abduction", samples=2, progress=lambda d, n: seen.append(len(calls))
    )
    assert (stepped.table["status"] == "ok").all()
    _same(stepped.table, abduced_alone.table)
    assert [c[:2] for c in calls] == [(1, 1)] + [(2, 1)] * 3 + [(1, 0)]
    assert all(c[2] == "true:factual" for c in calls[:4])  # the recorded world: the log
    assert seen == [0, 2, 3, 4, 5]  # progress at 0 runs, then after each run's second call


def test_a_failing_run_of_an_abduction_batch_fails_alone(ripple20, abduced_alone, monkeypatch):
    # run 1's real motor fails in the call it shares with run 0's analyst: both parts are
    # stepped again alone, so the error row is run 1's and run 0 is computed all the same;
    # in a study worker each row goes to the driver as soon as it is ready (run 1's first)
    import counterfault.experiments.robustness.abduction as ab
    from counterfault.experiments.robustness.results import _table
    from counterfault.experiments.robustness.study import _Study

    t = abduced_alone.table
    r0 = float(t["param[R0]"][1])
    real = ab.simulate_comparison

    def failing(case, worlds, *a, **kw):
        if any(w.name == "true:factual" and w.parameters["R0"] == r0 for w in worlds):
            raise ValueError("boom")
        return real(case, worlds, *a, **kw)

    monkeypatch.setattr(ab, "simulate_comparison", failing)
    sent = []

    class Queue:
        put = staticmethod(sent.append)

    monkeypatch.setattr(rb.runner, "_ROW_QUEUE", Queue())
    study = _Study(
        scenario=ripple20,
        mode="abduction",
        spread=0.25,
        seed=ripple20.seed,
        parameters=resolve_parameters(ripple20, None),
        criteria=resolve_criteria(ripple20, None),
        runs=3,
        samples=2,
    )
    rows = rb.runner._run_batch(study, (0, 1, 2))
    assert [r["run"] for r in rows] == [0, 1, 2]
    assert [[r["run"] for r in chunk] for chunk in sent] == [[1], [0], [2]]
    assert rows[1]["status"] == "error" and rows[1]["reason"] == "simulation refused: boom"
    got = _table(study, [rows[0], rows[2]])
    _same(got, t.iloc[[0, 2]].reset_index(drop=True))


def test_auto_batch_size():
    assert rb.auto_batch_size(100, 2) == 13  # 8 batches: 4 per worker
    assert rb.auto_batch_size(100, 1) == 25
    assert rb.auto_batch_size(10, 2) == 5  # both workers get a batch
    assert rb.auto_batch_size(1000, 2) == rb.MAX_BATCH
    assert rb.auto_batch_size(1, 4) == 1
    # the automatic batches of a study differ by one run at most: two workers share them
    sizes = [len(b) for b in rb.balanced_batches(list(range(100)), 13, workers=2)]
    assert sizes == [13] * 4 + [12] * 4
    assert [len(b) for b in rb.balanced_batches(list(range(20)), 8, workers=2)] == [5] * 4
    assert [len(b) for b in rb.balanced_batches(list(range(3)), 8, workers=4)] == [1] * 3
    assert rb.balanced_batches([4, 7, 9], 2) == [(4, 7), (9,)]
    assert rb.balanced_batches([], 5) == []


def test_foreign_or_damaged_results_are_refused_not_overwritten(ripple, tmp_path):
    out = tmp_path / "s"
    run_study(ripple, 2, out=out)
    csv_path, meta_path = out / "runs.csv", out / "study.json"
    good_csv, good_meta = csv_path.read_bytes(), meta_path.read_bytes()

    def refused(match, **kw):
        args = dict(out=out, resume=True) | kw
        with pytest.raises(ValueError, match=match):
            run_study(ripple, args.pop("runs", 2), **args)

    refused("already holds a study", resume=False)
    refused("different study.*spread", spread=0.3)
    refused("different study.*runs", runs=3)
    refused("different study.*mode", mode="mismatch")
    refused("different study.*seed", seed=99)
    with pytest.raises(ValueError, match="different study.*scenario_hash"):
        run_study(ripple.model_copy(update={"duration": 4.0}), 2, out=out, resume=True)
    assert csv_path.read_bytes() == good_csv and meta_path.read_bytes() == good_meta

    text = good_csv.decode()
    head, row0, row1 = text.splitlines()
    for damaged, match in [
        (text.replace(row1.split(",")[7], "12.5", 1), "checksum"),  # an altered value
        (text + row1 + "\n", "listed twice"),
        (head.replace("run", "Run", 1) + "\n" + row0 + "\n", "columns differ"),
        ("some,other,table\n1,2,3\n", "columns differ"),
    ]:
        csv_path.write_text(damaged)
        refused(match)
        assert csv_path.read_text() == damaged  # left as it was
    csv_path.write_bytes(b"\xff\xfe\x00binary\n")
    refused("not UTF-8")
    csv_path.write_bytes(good_csv)

    meta_path.write_text("{not json")
    refused("damaged")
    meta_path.write_text(json.dumps({"format": "something-else/1"}))
    refused("not a counterfault robustness study")
    meta_path.unlink()
    refused("without study.json")  # a results file of unknown origin
    assert csv_path.read_bytes() == good_csv


# -- summary ----------------------------------------------------------------------------------
def test_summary_and_reasons(reference):
    d = reference.to_dict()
    json.dumps(d)  # plain JSON
    for k in ("scenario", "mode", "runs", "succeeded", "success_rate", "ci95", "criteria"):
        assert k in d
    assert d["scenario"] == "angle-ripple" and d["runs"] == 6
    assert d["success_rate"] == d["succeeded"] / 6
    assert d["ci95"] == list(wilson_interval(d["succeeded"], 6))
    assert set(d["criteria"]) == {"FEF3:angle_ripple", "FMF2:winding_overheat"}
    # in 5 s nothing overheats: every run fails FMF2 and says why
    fmf2 = d["criteria"]["FMF2:winding_overheat"]
    assert fmf2["succeeded"] == 0 and fmf2["ci95"][0] == 0.0
    assert len(d["failed"]) == 6
    assert all("the factual world did not overheat" in f["reason"] for f in d["failed"])
    text = "\n".join(reference.lines())
    assert "FMF2 necessary for winding overheating: 0/6" in text and "95% CI" in text


# -- bad input ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(runs=0), "runs must be an integer >= 1"),
        (dict(runs=-3), "runs must be"),
        (dict(runs=2.5), "runs must be"),
        (dict(runs=True), "runs must be"),
        (dict(spread=0.0), r"spread must be in \(0, 1\)"),
        (dict(spread=1.0), "spread must be"),
        (dict(spread=-0.2), "spread must be"),
        (dict(spread=float("nan")), "spread must be"),
        (dict(spread="wide"), "spread must be"),
        (dict(parameters=["R0", "nope"]), r"unknown parameter\(s\) \['nope'\]"),
        (dict(mode="sideways"), "mode must be one of"),
        (dict(backend="threads"), "backend must be one of"),
        (dict(workers=0), "workers must be"),
        (dict(batch_size=0), "batch_size must be"),
        (dict(address="tcp://127.0.0.1:8786"), "only used with backend='dask'"),
        (dict(resume=True), "resume needs out"),
        (dict(criteria={"FEF3": "meltdown"}), "unknown event"),
        (dict(criteria={"FEF1": "winding_overheat"}), "no world without exactly FEF1"),
        (dict(criteria={"FEF3": "housing_overheat"}), "not scored"),
    ],
)
def test_bad_input_is_refused(ripple, kw, match):
    args = dict(runs=2) | kw
    with pytest.raises(ValueError, match=match):
        run_study(ripple, args.pop("runs"), **args)


def test_scenario_without_criteria_is_refused(ripple):
    other = ripple.model_copy(update={"name": "my-motor", "robustness": None})
    with pytest.raises(ValueError, match="has no success criteria"):
        run_study(other, 2)
    assert run_study(other, 1, criteria={"FEF3": "angle_ripple"}).runs == 1


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_scheduler_is_a_quick_clear_error(ripple, tmp_path):
    distributed = pytest.importorskip("distributed")
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="cannot reach the Dask scheduler"):
        run_study(
            ripple,
            2,
            backend="dask",
            address=f"tcp://127.0.0.1:{_free_port()}",
            connect_timeout=1.0,
            out=tmp_path / "never",
        )
    assert time.perf_counter() - t0 < 10
    assert not (tmp_path / "never").exists()  # refused before anything was written
    with distributed.LocalCluster(n_workers=0, dashboard_address=None) as empty:
        with pytest.raises(ValueError, match="has no worker"):
            run_study(
                ripple, 2, backend="dask", address=empty.scheduler_address, connect_timeout=0.5
            )


# -- dask ----------------------------------------------------------------------------------------
def test_dask_backend_gives_the_same_runs(ripple, reference, tmp_path):
    pytest.importorskip("distributed")
    res = run_study(ripple, 6, backend="dask", workers=2, batch_size=2, out=tmp_path / "d")
    _same(res.table, reference.table)


@pytest.mark.slow
def test_killed_dask_worker_loses_and_duplicates_nothing(tmp_path):
    distributed = pytest.importorskip("distributed")
    sc = load_scenario("angle-ripple").model_copy(update={"duration": 40.0})
    kw = dict(criteria={"FEF3": "angle_ripple"}, batch_size=2)
    expected = run_study(sc, 8, **kw).table
    killed: list[int] = []
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        scheduler = cluster.scheduler  # in this process: no second client needed

        def kill_a_busy_worker(done, total):
            if done == 0 or killed:
                return
            busy = [ws for ws in list(scheduler.workers.values()) if ws.processing]
            if busy:
                os.kill(busy[0].pid, signal.SIGKILL)
                killed.append(busy[0].pid)

        res = run_study(
            sc,
            8,
            backend="dask",
            address=cluster.scheduler_address,
            out=tmp_path / "k",
            progress=kill_a_busy_worker,
            **kw,
        )
    assert killed, "no worker was busy when the first batch came back"
    _same(res.table, expected)
    runs = pd.read_csv(tmp_path / "k" / "runs.csv")["run"]
    assert sorted(runs) == list(range(8))


# -- study processes: resume, lock, Ctrl-C, a killed driver -------------------------------------
def test_resume_with_nothing_to_resume_is_refused_and_creates_nothing(ripple, tmp_path):
    with pytest.raises(ValueError, match="nothing to resume"):
        run_study(ripple, 2, out=tmp_path / "never", resume=True)
    assert not (tmp_path / "never").exists()
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="nothing to resume"):
        run_study(ripple, 2, out=tmp_path / "empty", resume=True)
    assert list((tmp_path / "empty").iterdir()) == []


def test_the_folder_lock_comes_before_study_json(ripple, tmp_path):
    fcntl = pytest.importorskip("fcntl")
    out = tmp_path / "busy"
    out.mkdir()
    fd = os.open(out, os.O_RDONLY)  # another study holds the folder
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(ValueError, match="another study is writing"):
            run_study(ripple, 2, out=out)
        assert list(out.iterdir()) == []  # not even study.json
    finally:
        os.close(fd)


def _children(pid: int) -> list[int]:
    kids = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as fh:
                    fields = fh.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                kids.append(int(d))
    return kids


def _running(pid: int) -> bool:
    """Exists and is not a zombie (a process that ended and waits to be reaped)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _threads(pid: int) -> int:
    try:
        return len(os.listdir(f"/proc/{pid}/task"))
    except OSError:
        return 0


def _start_study(tmp_path, *extra: str):
    """`counterfault robustness` on the full angle-ripple scenario (60 runs: minutes of work,
    so a loaded machine cannot finish it before the signal) in its own session, once its two
    workers are up (each worker runs more than one thread once its initializer ran); returns
    (process, worker pids)."""
    import subprocess
    import sys

    src = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "src")
    env = dict(os.environ, PYTHONPATH=src + os.pathsep + os.environ.get("PYTHONPATH", ""))
    args = ["robustness", "angle-ripple"]
    args += ["--runs", "60", "--workers", "2", "--out", str(tmp_path / "s"), *extra]
    # as from an interactive shell: Ctrl-C handled by Python's default handler, even where
    # the test itself runs with SIGINT ignored (a shell's background job, `cmd &`, inherits
    # SIG_IGN, and so would the study, which would then never see the signal)
    boot = (
        "import runpy, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler);"
        f" sys.argv = ['counterfault'] + {args!r};"
        " runpy.run_module('counterfault.cli', run_name='__main__')"
    )
    cmd = [sys.executable, "-c", boot]
    proc = subprocess.Popen(
        cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
    )
    deadline = time.monotonic() + 90
    workers: list[int] = []
    while time.monotonic() < deadline and proc.poll() is None:
        workers = [k for k in _children(proc.pid) if _threads(k) > 1]
        if len(workers) >= 2:
            break
        time.sleep(0.2)
    return proc, workers


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="reads /proc (Linux)")
def test_workers_end_with_a_killed_study_process(tmp_path):
    proc, workers = _start_study(tmp_path)
    everyone = _children(proc.pid)  # the workers and multiprocessing's resource tracker
    try:
        assert len(workers) >= 2, "the workers did not start"
        proc.kill()  # SIGKILL: the driver cannot stop them itself
        deadline = time.monotonic() + 10  # the watch looks every 0.5 s
        while time.monotonic() < deadline and any(_running(k) for k in everyone):
            time.sleep(0.1)
        left = [k for k in everyone if _running(k)]
        assert not left, f"processes {left} outlived the study process"
    finally:
        for k in everyone if workers else []:
            if _running(k):
                os.kill(k, signal.SIGKILL)
        proc.kill()
        proc.communicate(timeout=30)


def _interrupt(tmp_path, *extra: str) -> tuple[int, str]:
    proc, workers = _start_study(tmp_path, *extra)
    try:
        assert len(workers) >= 2, "the workers did not start"
        time.sleep(1.0)
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C reaches the whole foreground group
        _, stderr = proc.communicate(timeout=60)
        return proc.returncode, stderr.decode()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="reads /proc (Linux)")
def test_ctrl_c_exits_130_quietly_with_processes(tmp_path):
    rc, stderr = _interrupt(tmp_path)
    assert rc == 130, stderr
    assert "Traceback" not in stderr and "interrupted" in stderr, stderr
    assert (tmp_path / "s" / "study.json").exists()  # what was done can be resumed


@pytest.mark.slow
@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="reads /proc (Linux)")
def test_ctrl_c_exits_130_quietly_with_dask(tmp_path):
    pytest.importorskip("distributed")
    rc, stderr = _interrupt(tmp_path, "--backend", "dask")
    assert rc == 130, stderr
    assert "Traceback" not in stderr and "WARNING" not in stderr, stderr


def test_the_summary_fits_80_columns_and_keeps_each_rate_with_its_interval(reference):
    import re

    text = reference.text(80)
    assert max(len(line) for line in text.splitlines()) <= 80, text
    intervals = re.findall(r"\(95% CI [0-9.]+% - [0-9.]+%\)", text)
    assert len(intervals) == len(reference.criteria) + 1, text  # none split across lines
    assert " ".join(text.split()) == " ".join("\n".join(reference.lines()).split())


def test_an_abduction_summary_without_a_miss_is_strict_json_and_says_so(tmp_path):
    # 100 of 100 agreeing runs (the overheating study): the share of misses flagged fragile is
    # undefined; summary.json once held a NaN token there and the text printed "nan%"
    from counterfault.experiments.robustness.results import StudyResult
    from counterfault.io.jsonout import to_json
    from counterfault.responsibility.criteria import Criterion

    c = Criterion(("FMF1",), "winding_overheat")
    table = pd.DataFrame(
        {
            "run": [0, 1],
            "seed": [11, 12],
            "reason": ["", ""],
            "status": ["ok", "ok"],
            "success": [True, True],
            f"success[{c.key}]": [True, True],
            f"truth[{c.key}]": [True, False],
            f"probability[{c.key}]": [1.0, 0.0],
            f"robust[{c.key}]": [True, True],
            "hidden_rms_err[T_w]": [0.1, 0.2],
        }
    )
    res = StudyResult("overheating", "abduction", 0.25, 2, ("k",), (c,), 2, table)
    from counterfault.experiments.robustness.store import _Store

    class _Columns:  # what the store reads of a study before writing
        def columns(self):
            return []

    _Store(tmp_path, _Columns()).write_json("summary.json", res.to_dict())
    written = (tmp_path / "summary.json").read_text()
    summary = json.loads(written, parse_constant=lambda tok: pytest.fail(f"{tok} in JSON"))
    assert summary["abduction"]["misses"] == 0 and summary["abduction"]["misses_flagged"] is None
    assert json.loads(to_json(res.to_dict())) == summary
    text = res.text()
    assert "no miss" in text and "nan" not in text.lower()
