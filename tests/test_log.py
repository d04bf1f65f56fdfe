"""Logs as input: reading measured logs (CSV, Parquet, column maps), refusing bad ones, and the
Log object the estimator consumes."""

import math
import types
from decimal import Decimal, localcontext
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from counterfault.abduction.log import Channel, Log, LogError, held_samples
from counterfault.cli import app
from counterfault.io.builtin import builtin_path
from counterfault.io.log import UNITS, ColumnMap, load_column_map, parse_column_map, read_log
from counterfault.io.scenario import load_scenario
from counterfault.sim.engine import simulate
from counterfault.units import ZERO_C

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
DURATION = 2.0  # s of angle-ripple: the rotor crawls 3 rad, enough for the unit-slip checks
TRUE = ("i_a", "omega", "theta", "T_w", "T_h")  # the trajectory's true-state columns
CMD = "u_el"  # the actuator's command: the controller's output, which a log carries
MEAS = ("u", "i", "theta", "omega", "T_h")
# decimal pi to 40 digits: the exact reference of the angle conversions
PI = Decimal("3.141592653589793238462643383279502884197")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """angle-ripple for 2 s, recorded at 10 kHz: written by `counterfault simulate` as CSV
    and as Parquet, and simulated once more in Python (same scenario, same seed)."""
    d = tmp_path_factory.mktemp("logio")
    scen = d / "ripple.toml"
    text = builtin_path("angle-ripple").read_text()
    scen.write_text(text + "\n[simulation]\nrecord_rate = 10000.0\n")
    runner = CliRunner()
    for fmt in ("csv", "parquet"):
        args = ["simulate", str(scen), "--out", str(d / fmt), "--duration", str(DURATION)]
        r = runner.invoke(app, args + ["--format", fmt, "--no-figure"])
        assert r.exit_code == 0, r.output
    sc = load_scenario(scen).model_copy(update={"duration": DURATION})
    plant = sc.build_plant()
    res = simulate(
        plant,
        [sc.factual_world(plant)],
        controller=sc.controller.build(),
        exogenous=sc.exogenous(),
        options=sc.options(),
        sensors=sc.sensors.build(),
        seeds=(sc.seed,),
        nominal=sc.nominal_parameters(plant),
    )
    csv = d / "csv" / "trajectory.csv"
    return types.SimpleNamespace(
        plant=plant,
        res=res,
        csv=csv,
        parquet=d / "parquet" / "trajectory.parquet",
        traj=pd.read_csv(csv),
    )


def bits(a):
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def write(df, path):
    df.to_csv(path, index=False)
    return path


def refused(path, plant, columns=None):
    with pytest.raises(LogError) as exc:
        read_log(path, plant, columns)
    return str(exc.value)


# -- the trajectory written by `counterfault simulate` ----------------------------------------
@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_given_a_simulated_trajectory_when_read_then_the_measured_channels_come_back_bit_for_bit(
    run, fmt
):
    log = read_log(getattr(run, fmt), run.plant)
    t = run.traj["t"].to_numpy()
    assert list(log.channels) == list(MEAS)
    assert list(log.inputs) == ["u_el", "M_L", "T_a", "ref"]
    for name in MEAS:
        c = log.channels[name]
        s = run.plant.sensor(name)
        assert c.unit == s.unit
        # each sample once, at its sensor's own rate: 10 kHz u and i, 1 kHz the others
        assert len(c) == round(DURATION * s.rate)
        assert log.rate(name) == pytest.approx(s.rate, rel=1e-9)
        assert np.isin(c.t, t).all()  # sample times are the trajectory's own times
        # held back onto the trajectory's rows, the channel is the *_meas column bit for bit
        assert (bits(c.hold(t)) == bits(run.traj[f"{name}_meas"])).all()
    for name in log.inputs:
        if name == CMD:  # held over each control period: each command once, at its tick
            c = log.inputs[name]
            assert len(c) == round(DURATION * 1000.0)
            assert (bits(c.hold(t)) == bits(run.traj[name])).all()
            continue
        assert (bits(log.inputs[name].t) == bits(t)).all()
        assert (bits(log.inputs[name].values) == bits(run.traj[name])).all()
    assert log.t0 == 0.0 and log.t1 == pytest.approx(DURATION, abs=1e-12)


def test_given_a_simulated_trajectory_then_no_true_state_is_in_the_log_nor_read(run, tmp_path):
    log = read_log(run.csv, run.plant)
    assert not {"T_w", "i_a"} & (set(log.channels) | set(log.inputs))
    assert not (set(TRUE) - set(MEAS)) & (set(log.channels) | set(log.inputs))
    # the measured channels hold measurements, not the true states of the same name
    assert not np.array_equal(log.channels["T_h"].hold(run.traj.t), run.traj["T_h"])
    # garbage in every true-state column changes nothing: they are never read
    bad = run.traj.copy()
    for c in TRUE:
        bad[c] = "garbage"
    assert read_log(write(bad, tmp_path / "g.csv"), run.plant) == Log(
        str(tmp_path / "g.csv"), log.channels, log.inputs
    )


def test_given_a_simulation_then_from_result_equals_reading_its_written_trajectory(run):
    from_res = Log.from_result(run.res, 0)
    for path in (run.csv, run.parquet):
        read = read_log(path, run.plant)
        assert dict(from_res.channels) == dict(read.channels)
        assert dict(from_res.inputs) == dict(read.inputs)
    assert not {"T_w", "i_a"} & (set(from_res.channels) | set(from_res.inputs))
    from_res.check(run.plant, duration=DURATION, controller_rate=1000.0)


def test_given_a_run_recorded_below_the_sensor_rate_then_each_row_is_one_sample(run):
    # decimating the record to 100 Hz: every row is a sample at its instant, nothing to undo
    t = run.traj.t.to_numpy()[::100]
    v = run.traj.theta_meas.to_numpy()[::100]
    ts, vs = held_samples(t, v, 1000.0)
    assert (bits(ts) == bits(t)).all() and (bits(vs) == bits(v)).all()
    # rows that do not hold (a real 10 kHz signal named like a 1 kHz sensor) are kept as they are
    u = run.traj.u_meas.to_numpy()
    ts, vs = held_samples(run.traj.t.to_numpy(), u, 1000.0)
    assert len(ts) == len(u)


def test_given_a_tab_separated_trajectory_then_it_reads_as_the_csv(run, tmp_path):
    run.traj.to_csv(tmp_path / "traj.tsv", index=False, sep="\t")
    a, b = read_log(tmp_path / "traj.tsv", run.plant), read_log(run.csv, run.plant)
    assert dict(a.channels) == dict(b.channels) and dict(a.inputs) == dict(b.inputs)


def test_a_wrapped_encoder_angle_is_not_mistaken_for_a_unit_slip(run, tmp_path):
    # 45 rad/s for 1 s, the angle wrapped to [0, 2 pi): the least-squares ratio of the
    # sawtooth to the integral of omega is 1.5 pi / 45 rad = 0.105, the rpm ratio pi/30; it
    # is no unit slip because the two are not linearly related (R^2 near 0)
    t = np.arange(1000) / 1000.0
    df = pd.DataFrame({"t": t, "w": 45.0, "th": np.mod(45.0 * t, 2 * math.pi)})
    cmap = parse_column_map(
        {
            "time": {"column": "t"},
            "channels": {"omega": {"column": "w"}, "theta": {"column": "th"}},
        }
    )
    log = read_log(write(df, tmp_path / "w.csv"), run.plant, cmap)
    assert len(log["theta"]) == 1000


@settings(max_examples=200, deadline=None)
@given(
    d_s=st.integers(1, 20),
    d_r=st.integers(1, 40),
    n=st.integers(1, 3000),
    dt=st.sampled_from([1e-4, 5e-5, 2e-4]),
)
def test_undoing_the_hold_recovers_every_recorded_sample_at_its_instant(d_s, d_r, n, dt):
    # the engine's convention: a sensor with divisor d_s samples at steps k = 0, d_s, 2 d_s, ...;
    # the record at k = 0, d_r, ... holds the last sample, times k * dt
    values = np.arange((n + d_s - 1) // d_s) * 1.5 + 0.25  # distinct samples
    k = np.arange(0, n, d_r)
    t = k * dt
    ts, vs = held_samples(t, values[k // d_s], 1.0 / (d_s * dt))
    if d_r >= d_s or len(k) == 1:  # one row per sample period: the rows are kept as they are
        assert (bits(ts) == bits(t)).all() and (bits(vs) == bits(values[k // d_s])).all()
        return
    m = np.unique(k // d_s)  # the samples the record shows
    assert (bits(vs) == bits(values[m])).all()
    np.testing.assert_allclose(ts, m * d_s * dt, rtol=1e-12, atol=0)
    at = np.isin(m * d_s, k)  # a row at a sample instant keeps its own time, bit for bit
    assert (bits(ts[at]) == bits((m * d_s)[at] * dt)).all()


# -- Log and Channel ------------------------------------------------------------------------
def test_given_a_channel_then_it_is_frozen_and_checks_its_samples():
    c = Channel([0.0, 0.1, 0.2], [1.0, 2.0, 3.0], "A")
    with pytest.raises(ValueError):
        c.values[0] = 5.0
    with pytest.raises(AttributeError):
        c.unit = "mA"
    assert c.rate == pytest.approx(10.0) and c.end == pytest.approx(0.3)
    with pytest.raises(LogError, match=r"sample 3: time 0.1 s repeats sample 2"):
        Channel([0.0, 0.1, 0.1], [1.0, 2.0, 3.0], "A")
    with pytest.raises(LogError, match=r"sample 2: time 0.0 s is before sample 1"):
        Channel([0.1, 0.0], [1.0, 2.0], "A")
    with pytest.raises(LogError, match=r"sample 2 \(t = 0.1 s\): value nan is not finite"):
        Channel([0.0, 0.1], [1.0, math.nan], "A")
    with pytest.raises(LogError, match="times but"):
        Channel([0.0, 0.1], [1.0], "A")
    with pytest.raises(LogError, match="at least one sample"):
        Channel([], [], "A")


def test_given_a_log_then_window_keeps_each_channel_own_time_base(run):
    log = read_log(run.csv, run.plant)
    w = log.window(0.5, 1.0)
    assert len(w.channels["u"]) == 5000 and len(w.channels["theta"]) == 500
    assert w.t0 == 0.5 and w.t1 == pytest.approx(1.0, abs=1e-12)
    assert w.rate("T_h") == pytest.approx(1000.0)
    with pytest.raises(LogError, match=r"channel 'u' has no sample in \[5.0, 6.0\) s"):
        log.window(5.0, 6.0)
    with pytest.raises(LogError, match="finite t0 < t1"):
        log.window(1.0, 0.5)


def test_given_a_log_when_checked_then_every_misfit_is_named(run):
    log = read_log(run.csv, run.plant)
    log.check(run.plant, duration=DURATION, controller_rate=1000.0, require=["T_h", "M_L"])
    with pytest.raises(
        LogError, match=r"the log covers 2 s \(0 s to 2 s\); the scenario needs 3 s"
    ):
        log.check(run.plant, duration=3.0)
    slow = Channel(log.channels["theta"].t[::10], log.channels["theta"].values[::10], "rad")
    lg = Log("slow", {**log.channels, "theta": slow}, log.inputs)
    with pytest.raises(LogError, match=r"'theta' is sampled at 100 Hz \(median\), below the"):
        lg.check(run.plant, controller_rate=1000.0)
    lg = Log("no theta", {k: v for k, v in log.channels.items() if k != "theta"})
    with pytest.raises(LogError, match="the controller reads channel 'theta', which the log"):
        lg.check(run.plant, controller_rate=1000.0)
    c = log.channels["u"]
    lg = Log(
        "odd",
        {"u_meas": c, "T_w": c, "i": Channel(c.t, c.values, "mA")},
        {"u_el": c, "wind": c},
    )
    with pytest.raises(LogError) as exc:
        lg.check(run.plant, require=["T_h"])
    msg = str(exc.value)
    assert "channel 'u_meas' is not a sensor of dc_motor (the sensor is 'u')" in msg
    assert "channel 'T_w' is not a sensor of dc_motor (a true state or input" in msg
    assert "channel 'i' is in 'mA'; the plant's sensor is in 'A'" in msg
    assert "input 'wind' is not a known input of dc_motor" in msg
    assert "the log lacks 'T_h', which is needed" in msg


# -- bad logs: each refused with the column and the row ---------------------------------------
@pytest.fixture
def head(run):
    """The first 200 rows (20 ms) of the trajectory, as the file has them."""
    return run.traj.iloc[:200].copy()


def test_missing_and_unknown_columns_are_named(run, head, tmp_path):
    msg = refused(write(head.drop(columns=["T_h_meas", "t"]), tmp_path / "a.csv"), run.plant)
    assert "missing required column(s) ['t', 'T_h_meas']" in msg
    msg = refused(write(head.assign(wind=1.0, gust=2.0), tmp_path / "b.csv"), run.plant)
    assert "unknown column(s) ['wind', 'gust']" in msg and "column map (--columns)" in msg
    msg = refused(
        write(head.set_axis([*head.columns[:-1], "t"], axis=1), tmp_path / "c.csv"), run.plant
    )
    assert "column(s) ['t'] appear more than once in the header" in msg


@pytest.mark.parametrize(
    ("row", "value", "expect"),
    [
        (57, "0.0055", "data row 58 (line 59): time 0.0055 s is before data row 57"),
        (57, "0.0055999999999999999", "data row 58 (line 59): time 0.0056 s repeats the time"),
        (30, "nan", "column 't', data row 31 (line 32): time nan is not finite"),
        (30, "inf", "column 't', data row 31 (line 32): time inf is not finite"),
        (30, "", "column 't', data row 31 (line 32): no time"),
        (30, "12:00:01", "column 't', data row 31 (line 32): '12:00:01' is not a number"),
    ],
)
def test_bad_times_are_refused_at_their_row(run, head, tmp_path, row, value, expect):
    df = head.astype({"t": object})
    df.loc[row, "t"] = value
    msg = refused(write(df, tmp_path / "t.csv"), run.plant)
    assert expect in msg
    line = (tmp_path / "t.csv").read_text().splitlines()[row + 1]
    assert line.split(",")[0] == value  # the line the message names is the bad one


@pytest.mark.parametrize("value", ["inf", "nan", "-Infinity"])
def test_non_finite_values_are_refused_at_their_column_and_row(run, head, tmp_path, value):
    df = head.astype({"i_meas": object})
    df.loc[136, "i_meas"] = value
    msg = refused(write(df, tmp_path / "v.csv"), run.plant)
    assert "column 'i_meas', data row 137 (line 138) (channel i): value" in msg
    assert "is not finite" in msg


def test_text_in_a_channel_and_an_empty_row_are_refused(run, head, tmp_path):
    df = head.astype({"omega_meas": object})
    df.loc[9, "omega_meas"] = "12,5"
    msg = refused(write(df, tmp_path / "x.csv"), run.plant)
    assert "column 'omega_meas', data row 10 (line 11): '12,5' is not a number" in msg
    df = head.astype(object)
    df.loc[20, [c for c in df.columns if c != "t"]] = ""
    msg = refused(write(df, tmp_path / "e.csv"), run.plant)
    assert "data row 21 (line 22): a time but no value in any channel or input" in msg


def test_a_temperature_in_degc_is_refused_with_the_fix(run, head, tmp_path):
    df = head.assign(T_h_meas=head.T_h_meas - ZERO_C)
    msg = refused(write(df, tmp_path / "c.csv"), run.plant)
    assert "column 'T_h_meas', data row 1 (line 2) (channel T_h):" in msg
    assert "K is not plausible (allowed 173.15 to 773.15 K); it looks like degC: set unit =" in msg
    assert "'degC' in the column map" in msg
    df = head.assign(T_a=-300.0)  # not kelvin, and not a plausible degC reading either
    msg = refused(write(df, tmp_path / "d.csv"), run.plant)
    assert "column 'T_a', data row 1 (line 2) (input T_a): -300 K is not plausible" in msg
    assert "looks like" not in msg


def test_a_current_in_ma_is_refused_with_the_fix(run, head, tmp_path):
    df = head.assign(i_meas=head.i_meas * 1000.0)
    msg = refused(write(df, tmp_path / "c.csv"), run.plant)
    first = int(np.flatnonzero(np.abs(df.i_meas.to_numpy()) > 1000.0)[0]) + 1
    assert f"column 'i_meas', data row {first} (line {first + 1}) (channel i):" in msg
    assert "A is not plausible (allowed -1000 to 1000 A); it looks like mA: set unit = 'mA'" in msg


@pytest.mark.parametrize(
    ("column", "factor", "expect"),
    [
        ("theta_meas", 180.0 / math.pi, "channel theta is in deg: set unit = 'deg' for theta"),
        ("omega_meas", 30.0 / math.pi, "channel omega is in rpm: set unit = 'rpm' for omega"),
        ("ref", 180.0 / math.pi, "input ref is in deg: set unit = 'deg' for ref"),
    ],
)
def test_angles_in_degrees_and_speeds_in_rpm_are_detected(run, tmp_path, column, factor, expect):
    # theta' = omega and theta follows ref: with 3 rad of motion a unit slip shows as a ratio
    df = run.traj.assign(**{column: run.traj[column] * factor})
    msg = refused(write(df, tmp_path / "k.csv"), run.plant)
    assert f"it looks as if {expect} in the column map" in msg
    assert f"over data rows 1 to {len(df)}" in msg


def test_files_that_are_not_logs_are_refused_with_their_path(run, head, tmp_path, monkeypatch):
    p = tmp_path / "missing.csv"
    assert refused(p, run.plant) == f"{p}: no such file"
    assert refused(tmp_path, run.plant) == f"{tmp_path}: is a directory, not a log file"
    (tmp_path / "empty.csv").write_text("")
    assert refused(tmp_path / "empty.csv", run.plant).endswith("the file is empty")
    write(head.iloc[:0], tmp_path / "hdr.csv")
    assert refused(tmp_path / "hdr.csv", run.plant).endswith("no data rows (only a header)")
    (tmp_path / "bin.csv").write_bytes(bytes(range(256)) * 4)
    assert refused(tmp_path / "bin.csv", run.plant).endswith("a binary file, not a CSV table")
    (tmp_path / "junk.parquet").write_text("t,u\n0,1\n")
    assert "junk.parquet: not a Parquet table:" in refused(tmp_path / "junk.parquet", run.plant)
    head.to_parquet(tmp_path / "p.csv", index=False)
    assert refused(tmp_path / "p.csv", run.plant).endswith(
        "is a Parquet file, not CSV: name it .parquet"
    )
    (tmp_path / "log.xlsx").write_text("x")
    assert "unknown log format '.xlsx'" in refused(tmp_path / "log.xlsx", run.plant)
    extra = ",".join(["9"] * (len(head.columns) + 2))  # a row with two fields too many
    (tmp_path / "ragged.csv").write_text(write(head, tmp_path / "r.csv").read_text() + extra)
    assert "ragged.csv: not a CSV table:" in refused(tmp_path / "ragged.csv", run.plant)
    (tmp_path / "prose.csv").write_text("This is a note about the motor.\nIt ran well.\n")
    msg = refused(tmp_path / "prose.csv", run.plant)
    assert "not a table: the first line has a single field 'This is a note about the motor.'" in msg
    (tmp_path / "semi.csv").write_text(
        write(head, tmp_path / "s.csv").read_text().replace(",", ";")
    )
    assert "with delimiter ','" in refused(tmp_path / "semi.csv", run.plant)

    def denied(*a, **k):
        raise PermissionError(13, "Permission denied")

    ok = write(head, tmp_path / "ok.csv")
    monkeypatch.setattr(Path, "open", denied)
    assert refused(ok, run.plant) == f"{ok}: cannot read the file: [Errno 13] Permission denied"


def test_parquet_nulls_are_no_sample_and_nan_is_a_bad_value(run, head, tmp_path):
    # pandas writes NaN as null: in a wide table that is "no sample in this row"
    wide = head.copy()
    wide.loc[wide.index % 10 != 0, "T_h_meas"] = np.nan
    wide.to_parquet(tmp_path / "w.parquet", index=False)
    log = read_log(tmp_path / "w.parquet", run.plant)
    assert len(log.channels["T_h"]) == 20
    # a NaN stored as a value (not a null) is a non-finite value
    cols = {c: pa.array(head[c].to_numpy(), from_pandas=False) for c in head.columns}
    v = head.i_meas.to_numpy().copy()
    v[41] = np.nan
    cols["i_meas"] = pa.array(v, from_pandas=False)
    pq.write_table(pa.table(cols), tmp_path / "n.parquet")
    msg = refused(tmp_path / "n.parquet", run.plant)
    assert "column 'i_meas', data row 42 (channel i): value nan is not finite" in msg
    cols["i_meas"] = pa.array(["x"] * len(head))
    pq.write_table(pa.table(cols), tmp_path / "s.parquet")
    assert "column 'i_meas' holds string values, not numbers" in refused(
        tmp_path / "s.parquet", run.plant
    )


# -- foreign logs through a column map --------------------------------------------------------
def foreign(log, delimiter=";"):
    """The example map's made-up bench log, made from a Log: a wide table (u and i in every
    row, the 1 kHz channels in every tenth), in the foreign units, plus two ignored columns."""
    t = log.channels["u"].t
    df = pd.DataFrame({"time_ms": t * 1000.0, "status": "ok"})
    df["U_term_mV"] = log.channels["u"].values * 1000.0
    df["I_probe_V"] = log.channels["i"].values / 10.0
    slow = np.isin(t, log.channels["theta"].t)
    for col, name, f in (
        ("enc_deg", "theta", lambda x: x * (180.0 / math.pi)),
        ("speed_rpm", "omega", lambda x: x * (30.0 / math.pi)),
        ("T_case_C", "T_h", lambda x: x - ZERO_C + 0.4),
    ):
        df[col] = np.nan
        df.loc[slow, col] = f(log.channels[name].values)
    df["load_mNm"] = log.inputs["M_L"].values * 1000.0
    df["T_room_C"] = log.inputs["T_a"].values - ZERO_C
    df["setpoint_deg"] = log.inputs["ref"].values * (180.0 / math.pi)
    df["T_winding_model_C"] = 50.0
    return df


def test_the_example_column_map_reads_a_wide_foreign_log(run, tmp_path):
    log = read_log(run.csv, run.plant)
    path = tmp_path / "bench.csv"
    foreign(log).to_csv(path, index=False, sep=";")
    got = read_log(path, run.plant, EXAMPLES / "columns-example.toml")
    assert list(got.channels) == list(MEAS) and list(got.inputs) == ["M_L", "T_a", "ref"]
    for name in list(MEAS) + ["M_L", "T_a", "ref"]:
        a, b = got[name], log[name]
        assert len(a) == len(b) and a.unit == b.unit  # each channel on its own time base
        # one rounding writing the foreign value, at most two reading it back (x * pi/180:
        # the rounded constant, then the product; scale and offset add one each): <= 4 ulp
        np.testing.assert_array_max_ulp(a.t, b.t, maxulp=1)
        np.testing.assert_array_max_ulp(a.values, b.values, maxulp=4)
    assert got.rate("theta") == pytest.approx(1000.0) and got.rate("i") == pytest.approx(1e4)


def test_unit_conversion_by_the_map_is_exact():
    with localcontext() as ctx:
        ctx.prec = 40
        raw = [1234.5, -250.125, 0.1, 6000.25, 3.0e-3, 7576.0]

        def exact(x, f):  # the exact value of the double x, converted in 40 digits
            return float(f(Decimal(x)))

        for unit, f in (
            ("ms", lambda d: d / 1000),
            ("us", lambda d: d / 1000000),
            ("mA", lambda d: d / 1000),
            ("mV", lambda d: d / 1000),
            ("mN*m", lambda d: d / 1000),
        ):
            got = UNITS[unit].to_si(np.array(raw))
            # one correctly rounded division: the nearest double to the exact decimal value
            assert [float(g) for g in got] == [exact(x, f) for x in raw], unit
        for unit, f in (
            ("rpm", lambda d: d * PI / 30),
            ("deg", lambda d: d * PI / 180),
            ("deg/s", lambda d: d * PI / 180),
        ):
            # pi is irrational: the rounded constant pi/30, then the product, 1 ulp at most
            np.testing.assert_array_max_ulp(
                UNITS[unit].to_si(np.array(raw)), [exact(x, f) for x in raw], maxulp=1
            )
    celsius = np.array([25.0, -40.0, 89.99, 155.0])
    # degC -> K as the scenario does it (T_C + ZERO_C), bit for bit
    assert (bits(UNITS["degC"].to_si(celsius)) == bits(celsius + ZERO_C)).all()


def test_a_map_converts_ma_degc_rpm_and_applies_scale_and_offset(run, tmp_path):
    df = pd.DataFrame(
        {
            "ms": [0.0, 1.0, 2.0, 3.0],
            "cur": [1234.5, 1500.0, -250.125, 0.0],
            "temp": [25.0, 25.5, 26.0, 26.5],
            "spd": [7576.0, 7000.0, 0.0, -100.0],
            "volt": [2.4, 2.3, 2.2, 2.1],
        }
    )
    write(df, tmp_path / "f.csv")
    cmap = parse_column_map(
        {
            "time": {"column": "ms", "unit": "ms"},
            "channels": {
                "i": {"column": "cur", "unit": "mA"},
                "T_h": {"column": "temp", "unit": "degC"},
                "omega": {"column": "spd", "unit": "rpm"},
                "u": {"column": "volt", "scale": 10.0, "offset": 0.5},  # 10:1 divider, +0.5 V
            },
        }
    )
    log = read_log(tmp_path / "f.csv", run.plant, cmap)
    assert list(log["i"].values) == [1.2345, 1.5, -0.250125, 0.0]
    assert list(log["T_h"].values) == [298.15, 298.65, 299.15, 299.65]
    assert list(log["T_h"].values) == list(df.temp + ZERO_C)
    np.testing.assert_array_max_ulp(log["omega"].values, df.spd * math.pi / 30.0, maxulp=1)
    assert list(log["u"].values) == [24.5, 23.5, 22.5, 21.5]  # 10 * raw + 0.5, exact here
    assert list(log["u"].t) == [0.0, 0.001, 0.002, 0.003]
    assert log["u"].unit == "V" and log["omega"].unit == "rad/s" and log["T_h"].unit == "K"


def test_a_map_that_does_not_fit_the_file_is_refused(run, tmp_path):
    write(
        pd.DataFrame({"time": [0.0, 1.0], "I": [1.0, 2.0], "note": ["a", "b"]}), tmp_path / "f.csv"
    )
    cmap = parse_column_map(
        {
            "time": {"column": "time"},
            "channels": {"i": {"column": "I_arm"}, "T_w": {"column": "I"}},
            "inputs": {"wind": {"column": "I"}, "ref": {"column": "I", "unit": "rpm"}},
            "ignore": ["notes"],
        }
    )
    msg = refused(tmp_path / "f.csv", run.plant, cmap)
    assert "column map does not fit the file:" in msg
    assert "channels.T_w: not a sensor of dc_motor; allowed: ['u', 'i', 'theta'" in msg
    assert "inputs.wind: not an input of dc_motor; allowed: ['u_el', 'M_L', 'T_a', 'ref']" in msg
    assert "inputs.ref.unit = 'rpm' is not a unit of 'rad'; allowed: ['rad', 'deg']" in msg
    assert "channels.i.column names column 'I_arm', which the file lacks" in msg
    assert "ignore[0] names column 'notes', which the file lacks" in msg
    assert "unknown column(s) ['note']: not in the column map; map them or list them in" in msg


def test_bad_column_maps_are_refused_with_the_field(tmp_path):
    p = tmp_path / "m.toml"
    p.write_text('[time]\ncolumn = "t"\nunit = "h"\n[channels.i]\ncolumn = "I"\ngain = 2\n')
    with pytest.raises(LogError) as exc:
        load_column_map(p)
    msg = str(exc.value)
    assert msg.startswith(f"{p}: invalid column map")
    assert "time.unit: Input should be 's', 'ms' or 'us' (got 'h')" in msg
    assert "channels.i.gain: unknown field (not allowed here; allowed: column, unit" in msg
    p.write_text("[time\n")
    with pytest.raises(LogError, match="not valid TOML"):
        load_column_map(p)
    with pytest.raises(LogError, match="no such column map file"):
        load_column_map(tmp_path / "none.toml")
    with pytest.raises(LogError, match="channels: Field required"):
        parse_column_map({"time": {"column": "t"}})
    with pytest.raises(LogError, match=r"channels.i.scale: Input should be a finite number"):
        parse_column_map(
            {"time": {"column": "t"}, "channels": {"i": {"column": "I", "scale": math.inf}}}
        )
    assert isinstance(load_column_map(EXAMPLES / "columns-example.toml"), ColumnMap)
