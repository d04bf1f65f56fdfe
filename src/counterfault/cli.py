"""The ``counterfault`` command line: simulate, validate, graph, explain, reproduce, robustness.

Every command reads a scenario file or a built-in scenario name.  Bad input (a file that does
not validate, an unknown name, a dt beyond the stability bound) prints the field, the value
and what is allowed, and exits with code 2; no traceback.
"""

from __future__ import annotations

import os
import sys
import time
from contextlib import contextmanager
from enum import Enum
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Counterfactual fault responsibility for dynamical systems (built-in plants: a DC"
    " motor, a three-tank system; or your own plant file).",
)
err = Console(stderr=True)
out = Console()


def _fail(msg: str) -> None:
    err.print(f"[bold red]error:[/] {msg}", highlight=False, markup=True, soft_wrap=True)
    raise typer.Exit(2)


@contextmanager
def _user_errors():
    from counterfault.io.scenario import ScenarioError
    from counterfault.sim.stability import StabilityError

    try:
        yield
    except (ScenarioError, StabilityError, ValueError, KeyError) as exc:
        msg = str(exc) if not isinstance(exc, KeyError) else f"unknown name {exc}"
        _fail(msg.replace("[", r"\["))
    except OSError as exc:  # "error: PATH: what went wrong"
        where = f"{exc.filename}: " if exc.filename is not None else ""
        _fail(f"{where}{exc.strerror or exc}".replace("[", r"\["))


def _check_out(path: Path | None, what: str = "--out") -> None:
    """Before any work: ``path`` is (or can be made) a writable folder; nothing is created."""
    if path is None:
        return
    p = Path(path)
    if p.exists() and not p.is_dir():
        _fail(f"{what} {p}: exists and is not a folder")
    probe = p
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        _fail(f"{what} {p}: {probe} is not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        _fail(f"{what} {p}: {probe} is not writable (permission denied)")


def _inside(folder: Path, name: str) -> Path:
    """``folder / name``, refused unless it lies inside ``folder`` (nothing written outside)."""
    d = folder / name
    if d.resolve().parent != folder.resolve():
        _fail(f"--out: the scenario name {name!r} would write outside {folder}")
    return d


@contextmanager
def _interruptible(out_dir: Path | None):
    """Ctrl-C: a one-line note (what is kept) and exit code 130, no traceback."""
    try:
        yield
    except KeyboardInterrupt:
        kept = f"; --resume --out {out_dir} completes the study" if out_dir is not None else ""
        err.print(f"interrupted{kept}", highlight=False, markup=False)
        raise typer.Exit(130) from None


@contextmanager
def _progress(label: str, enabled: bool = True):
    from rich.progress import (
        BarColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    if not enabled:
        yield None
        return
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.percentage:>5.1f}%"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=err,
        transient=True,
    ) as prog:
        task = prog.add_task(label, total=1.0)

        def cb(done: int, total: int) -> None:
            prog.update(task, completed=done / total)

        yield cb


def _load(scenario: str):
    from counterfault.io.scenario import load_scenario

    return load_scenario(scenario)


def _dumps(obj: Any) -> str:
    from counterfault.report.tables import to_json

    return to_json(obj)


#: the --html/--no-html option of every command that writes --out
HtmlOpt = Annotated[
    bool, typer.Option("--html/--no-html", help="with --out: also write report.html (one file)")
]


def _html_report(result: Any, path: Path, sc: Any, quiet: bool = False, **kw: Any) -> None:
    """Write report.html, the last output: a failure is ``error: PATH: ...`` with exit code 2
    (through :func:`_user_errors`), the other outputs stay written."""
    from counterfault.report.html import write_report

    write_report(result, path, case=sc.case(), description=sc.description, **kw)
    if not quiet:
        out.print(f"  wrote {path}")


def _write_reports(pending: list[Any]) -> None:
    """Write the reports the command deferred until every other output (stdout's JSON too)."""
    with _user_errors():
        for write in pending:
            write()


class Fmt(str, Enum):
    csv = "csv"
    parquet = "parquet"


@app.command()
def simulate(
    scenario: Annotated[str, typer.Argument(help="scenario TOML file or built-in name")],
    out_dir: Annotated[Path, typer.Option("--out", help="output folder")] = Path("out/simulate"),
    fmt: Annotated[Fmt, typer.Option("--format", help="trajectory file format")] = Fmt.csv,
    duration: Annotated[float | None, typer.Option(help=r"override the duration \[s]")] = None,
    figure: Annotated[bool, typer.Option(help="write figure.png")] = True,
    allow_unstable: Annotated[
        bool, typer.Option("--allow-unstable", help="run even beyond the dt bound")
    ] = False,
) -> None:
    """Simulate the scenario's factual world; write the trajectory, summary.json, a figure."""
    from dataclasses import replace

    from counterfault.sim.engine import simulate as run

    _check_out(out_dir)
    with _user_errors():
        sc = _load(scenario)
        if duration is not None:  # validated as if the file said so
            from counterfault.io.scenario import parse_scenario

            sc = parse_scenario(sc.model_dump() | {"duration": duration}, "--duration")
        plant = sc.build_plant()
        world = sc.factual_world(plant)
        opts = sc.options()
        if allow_unstable:
            opts = replace(opts, allow_unstable=True)
        t0 = time.perf_counter()
        with _progress(f"simulating {sc.name}") as cb:
            res = run(
                plant,
                [world],
                controller=sc.controller.build(plant),
                exogenous=sc.exogenous(),
                options=opts,
                sensors=sc.sensors.build(),
                seeds=(sc.seed,),
                nominal=sc.nominal_parameters(plant),
                progress=cb,
            )
        wall = time.perf_counter() - t0
    with _user_errors():
        out_dir.mkdir(parents=True, exist_ok=True)
        df = res.frame(0)
        if fmt is Fmt.parquet:
            try:
                path = out_dir / "trajectory.parquet"
                df.to_parquet(path, index=False)
            except ImportError:
                _fail("Parquet needs pyarrow: pip install 'counterfault[parquet]'")
        else:
            path = out_dir / "trajectory.csv"
            df.to_csv(path, index=False)
        from counterfault.report.tables import trajectory_units

        summary = res.summary(0) | {
            "scenario": sc.name,
            "wall_seconds": wall,
            "units": trajectory_units(plant, df.columns),  # the plant's own, per column
        }
        (out_dir / "summary.json").write_text(_dumps(summary) + "\n")
        written = [path, out_dir / "summary.json"]
        if figure and res.records is not None:
            from counterfault.report.figures import trajectory_figure

            written.append(trajectory_figure(res, out_dir / "figure.png"))
    out.print(f"[bold]{sc.name}[/]: {res.duration:g} s simulated in {wall:.2f} s wall")
    for k, v in summary.items():
        if isinstance(v, float) and k not in ("dt", "duration", "wall_seconds"):
            out.print(f"  {k:22s} {v:.4g}")
    for p in written:
        out.print(f"  wrote {p}")


@app.command()
def validate(
    scenario: Annotated[str, typer.Argument(help="scenario TOML file or built-in name")],
) -> None:
    """Check a scenario file as every command would, and simulate its worlds' first 1000
    steps (what diverges at once); exit 0 if it is valid, 2 with the problem if not."""
    from counterfault.preflight import check_scenario

    with _user_errors():
        sc = _load(scenario)
        check_scenario(sc)
    from counterfault.io.scenario import compares_nothing

    faults = ", ".join(f.id for f in sc.faults) or "none"
    if sc.analysis is not None and compares_nothing(sc):
        faults += " (a healthy run: explain, attribute and robustness need a fault to remove)"
    out.print(
        f"ok: {sc.name!r} ({sc.duration:g} s at dt = {sc.dt:g} s; faults: {faults})",
        highlight=False,
    )


@app.command()
def graph(
    out_file: Annotated[
        Path, typer.Option("--out", help="DOT file; a PNG is written beside it")
    ] = Path("out/graph.dot"),
    cut: Annotated[
        list[str] | None, typer.Option(help="variables under do(X := c): edges into them are cut")
    ] = None,
    parameters: Annotated[bool, typer.Option(help="include parameters as nodes")] = False,
    edition: Annotated[
        str, typer.Option(help="the motor's datasheet edition: current or older")
    ] = "current",
    plant_spec: Annotated[
        str, typer.Option("--plant", help="built-in plant name or plant file (TOML)")
    ] = "dc_motor",
) -> None:
    """Write the causal graph derived from the plant's mechanisms, with its loops (signal ->
    sensor -> controller -> actuator), as DOT and PNG."""
    from counterfault.io.plantfile import load_plant
    from counterfault.report.figures import graph_figure, to_dot

    _check_out(out_file.parent, "--out")
    with _user_errors():
        plant = load_plant(plant_spec, edition)
        bad = [c for c in (cut or []) if c not in plant.variable_names]
        if bad:
            raise ValueError(
                f"--cut: {bad} are not variables; variables: {list(plant.variable_names)}"
            )
        g = plant.graph(cut=tuple(cut or ()), include_parameters=parameters, include_loops=True)
    with _user_errors():
        out_file.parent.mkdir(parents=True, exist_ok=True)
        out_file.write_text(to_dot(g))
        png = graph_figure(g, out_file.with_suffix(".png"))
    out.print(f"{g.number_of_nodes()} nodes, {g.number_of_edges()} edges")
    out.print(f"  wrote {out_file}\n  wrote {png}")


def _explain_and_report(
    sc, out_dir: Path | None, as_json: bool, dt: float | None, pending: list | None = None
) -> dict[str, Any]:
    """Explain, print, write into ``out_dir``; the HTML report is appended to ``pending``
    (None: no report) for :func:`_write_reports`."""
    from counterfault.report.figures import comparison_figure
    from counterfault.report.tables import rich_tables, write_all
    from counterfault.responsibility.analysis import explain

    t0 = time.perf_counter()
    with _progress(f"{sc.name}: simulating worlds together") as cb:
        ex = explain(sc, dt=dt, progress=cb)
    wall = time.perf_counter() - t0
    written = []
    if out_dir is not None:
        d = _inside(out_dir, sc.name)
        written = write_all(ex, d)
        written.append(comparison_figure(ex, d / "figure.png"))
    if not as_json:
        for table in rich_tables(ex, out.width):  # blocks that fit: no number cut off
            out.print(table)
        out.print(f"[bold]verdicts[/] (scores: {ex.symptom_set.note})")
        for v in ex.verdicts:
            colour = "green" if v.necessary else ("yellow" if v.contributes else "dim")
            out.print(f"  [{colour}]- {v.text}[/]", highlight=False)
        out.print(f"[dim]{len(ex.branches)} worlds simulated in {wall:.2f} s wall[/]")
        for p in written:
            out.print(f"  wrote {p}")
    if out_dir is not None and pending is not None:
        path = _inside(out_dir, sc.name) / "report.html"
        pending.append(lambda: _html_report(ex, path, sc, as_json))
    return ex.to_dict() | {"wall_seconds": wall}


@app.command()
def explain(
    scenario: Annotated[
        str, typer.Argument(help=r"scenario TOML file (with \[analysis]) or built-in name")
    ],
    out_dir: Annotated[
        Path | None, typer.Option("--out", help="write CSV, JSON, Markdown and figure here")
    ] = None,
    as_json: Annotated[
        bool, typer.Option("--json", help="print one JSON object on stdout")
    ] = False,
    dt: Annotated[float | None, typer.Option(help=r"override the RK4 step \[s]")] = None,
    log: Annotated[
        Path | None,
        typer.Option(help="measured log (CSV/Parquet): estimate the factual plant from it first"),
    ] = None,
    columns: Annotated[
        Path | None, typer.Option(help="column/unit map (TOML) for a foreign log")
    ] = None,
    samples: Annotated[
        int, typer.Option(help="posterior samples per verdict probability (with --log), >= 0")
    ] = 16,
    healthy_log: Annotated[
        Path | None,
        typer.Option(help="log of the same test while healthy: the healthy-value prior"),
    ] = None,
    candidates: Annotated[
        str | None,
        typer.Option(
            help="with --log: 'auto' (diagnose the log, mix the verdicts over its hypotheses)"
            " or comma-separated faults of the scenario (the candidate set)"
        ),
    ] = None,
    calibration_cache: Annotated[
        Path | None,
        typer.Option(
            help="with --candidates auto: the folder the diagnosis' detection threshold is kept"
            " in and reused from (default: calibrations/ beside the kernel cache)"
        ),
    ] = None,
    no_calibration_cache: Annotated[
        bool,
        typer.Option(
            "--no-calibration-cache",
            help="with --candidates auto: calibrate the detection threshold afresh, keep nothing",
        ),
    ] = False,
    html: HtmlOpt = True,
) -> None:
    """Counterfactual fault removal: table of scores, events and verdicts per symptom.

    With --log the factual plant (effective parameters, hidden states such as the motor's
    T_w, fault sizes) is first estimated from the measured log, and each verdict gains a
    probability over the estimate.
    With --candidates auto the log is diagnosed first and the verdicts mixed over the
    diagnosis' credible hypotheses.
    """
    _check_out(out_dir)
    _check_out(calibration_cache, "--calibration-cache")
    pending: list[Any] | None = [] if html else None
    with _user_errors():
        if samples < 0:
            raise ValueError(f"--samples must be 0 or more, got {samples}")
        auto = candidates is not None and candidates.strip() == "auto"
        if (calibration_cache is not None or no_calibration_cache) and not auto:
            raise ValueError(
                "--calibration-cache and --no-calibration-cache need --candidates auto (only a"
                " diagnosis calibrates a detection threshold)"
            )
        if calibration_cache is not None and no_calibration_cache:
            raise ValueError("--calibration-cache and --no-calibration-cache exclude each other")
        sc = _load(scenario)
        if sc.analysis is None:
            raise ValueError(
                f"{scenario}: the scenario has no [analysis] section (which worlds to compare)"
            )
        if candidates is not None and log is None:
            raise ValueError("--candidates needs --log")
        if candidates is not None and candidates.strip() != "auto":
            from counterfault.diagnosis.mixed import candidate_scenario

            sc = candidate_scenario(sc, candidates)
        elif candidates is not None:
            from counterfault.diagnosis.mixed import explain_auto_cli

            result, mx = explain_auto_cli(
                sc,
                _read_log(sc, log, columns),
                healthy_log and _read_log(sc, healthy_log, columns),
                samples,
                out_dir,
                as_json,
                out,
                calibration_cache=_calibration_folder(calibration_cache, no_calibration_cache),
            )
            if as_json:
                print(_dumps(result))
            if out_dir is not None and pending is not None:
                path = _inside(out_dir, sc.name) / "report.html"
                pending.append(lambda: _html_report(mx, path, sc, as_json, log=log))
            _write_reports(pending or [])
            return
        if log is not None:
            if dt is not None:
                raise ValueError("--dt cannot be combined with --log (the log fixes the run)")
            result = _explain_log_and_report(
                sc, log, columns, samples, out_dir, as_json, healthy_log, pending
            )
        elif columns is not None or healthy_log is not None:
            raise ValueError("--columns and --healthy-log need --log")
        else:
            result = _explain_and_report(sc, out_dir, as_json, dt, pending)
    if as_json:
        print(_dumps(result))
    _write_reports(pending or [])


def _calibration_folder(folder: Path | None, none: bool) -> Path | None:
    """Where a diagnosis keeps its detection threshold: ``folder``, the default one beside the
    kernel cache, or nowhere (``--no-calibration-cache``)."""
    from counterfault.diagnosis.calibration_cache import default_folder

    return None if none else (folder or default_folder())


def _read_log(sc, log: Path, columns: Path | None):
    from counterfault.api import _checked_log

    return _checked_log(log, sc.case(), columns)


def _abduction_options(sc) -> dict[str, Any]:
    from counterfault.api import _abduction_options

    return _abduction_options(sc)


def _explain_log_and_report(
    sc, log, columns, samples, out_dir, as_json, healthy_log=None, pending=None
) -> dict[str, Any]:
    from counterfault.abduction.counterfactual import explain_log
    from counterfault.abduction.estimate import abduce
    from counterfault.report.abduction import estimate_lines, write_estimate
    from counterfault.report.figures import comparison_figure
    from counterfault.report.tables import rich_tables, to_json, write_all

    t0 = time.perf_counter()
    case = sc.case()
    lg = _read_log(sc, log, columns)
    opts = _abduction_options(sc)
    if healthy_log is not None:
        opts["healthy_log"] = _read_log(sc, healthy_log, columns)
    with _progress(f"{sc.name}: estimating from {log.name}", not as_json):
        est = abduce(case, lg, **opts)
    if not as_json:
        for line in estimate_lines(est):
            out.print(line, highlight=False)
    with _progress(f"{sc.name}: MAP and {samples} posterior comparisons") as cb:
        ex = explain_log(case, lg, samples=samples, progress=cb, estimate=est)
    wall = time.perf_counter() - t0
    result = ex.to_dict() | {"wall_seconds": wall}
    written = []
    if out_dir is not None:
        d = out_dir / sc.name
        written = write_all(ex.explanation, d)
        (d / "result.json").write_text(to_json(result) + "\n")
        written.append(comparison_figure(ex.explanation, d / "figure.png"))
        written += write_estimate(est, d)
    if not as_json:
        for table in rich_tables(ex.explanation, out.width):
            out.print(table)
        out.print("[bold]verdicts[/] over the estimate (P: share of posterior samples)")
        for v in ex.verdicts:
            colour = "green" if v.verdict.necessary else "dim"
            out.print(f"  [{colour}]- {v.text}[/]", highlight=False)
            if v.note:
                out.print(f"    [dim]{v.note}[/]", highlight=False)
        out.print(
            f"[dim]{len(ex.branches)} + {samples} x posterior worlds in {wall:.2f} s wall"
            f" (fit {est.seconds:.2f} s)[/]"
        )
        for p in written:
            out.print(f"  wrote {p}")
    if out_dir is not None and pending is not None:
        pending.append(lambda: _html_report(ex, out_dir / sc.name / "report.html", sc, as_json))
    return result


@app.command()
def abduce(
    scenario: Annotated[str, typer.Argument(help="scenario TOML file or built-in name")],
    log: Annotated[Path, typer.Argument(help="measured log (CSV or Parquet)")],
    out_dir: Annotated[Path, typer.Option("--out", help="output folder")] = Path("out/abduce"),
    columns: Annotated[
        Path | None, typer.Option(help="column/unit map (TOML) for a foreign log")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the estimate as JSON")] = False,
    healthy_log: Annotated[
        Path | None,
        typer.Option(help="log of the same test while healthy: the healthy-value prior"),
    ] = None,
    html: HtmlOpt = True,
) -> None:
    """Estimate the factual plant from a measured log: parameters, fault sizes, hidden states.

    Writes estimate.json, hidden.csv (the hidden states over time with 95 % bands: the
    motor's T_w(t), T_h(t)) and fit.png.
    """
    from counterfault.abduction.estimate import abduce as _abduce
    from counterfault.report.abduction import estimate_lines, write_estimate

    _check_out(out_dir)
    with _user_errors():
        sc = _load(scenario)
        lg = _read_log(sc, log, columns)
        opts = _abduction_options(sc)
        if healthy_log is not None:
            opts["healthy_log"] = _read_log(sc, healthy_log, columns)
        with _progress(f"{sc.name}: estimating from {log.name}", not as_json):
            est = _abduce(sc.case(), lg, **opts)
        written = write_estimate(est, out_dir)
    if as_json:
        print(_dumps(est.to_dict()))
    else:
        for line in estimate_lines(est):
            out.print(line, highlight=False)
        for p in written:
            out.print(f"  wrote {p}")
    if html:
        with _user_errors():
            _html_report(est, out_dir / "report.html", sc, as_json)


class Experiment(str, Enum):
    angle_ripple = "angle-ripple"
    overheating = "overheating"
    all = "all"


@app.command()
def reproduce(
    experiment: Annotated[Experiment, typer.Argument(help="which experiment of the paper")],
    out_dir: Annotated[Path, typer.Option("--out", help="output folder")] = Path("out/reproduce"),
    as_json: Annotated[
        bool, typer.Option("--json", help="print one JSON object on stdout")
    ] = False,
    dt: Annotated[float | None, typer.Option(help=r"override the RK4 step \[s]")] = None,
    html: HtmlOpt = True,
) -> None:
    """Reproduce the paper's experiments (Tables 1-2, Figures 2-3) from the built-in scenarios."""
    names = ["angle-ripple", "overheating"] if experiment is Experiment.all else [experiment.value]
    results = []
    _check_out(out_dir)
    pending: list[Any] | None = [] if html else None
    with _user_errors():
        for n in names:
            results.append(_explain_and_report(_load(n), out_dir, as_json, dt, pending))
    if as_json:
        print(_dumps(results[0] if len(results) == 1 else {"experiments": results}))
    _write_reports(pending or [])


class Definition(str, Enum):
    modified = "modified"
    updated = "updated"
    original = "original"


@app.command()
def attribute(
    scenario: Annotated[
        str, typer.Argument(help=r"scenario TOML file (with \[analysis]) or built-in name")
    ],
    faults: Annotated[
        str | None,
        typer.Option("--faults", help="candidate faults, e.g. FEF4,FMF1 (default: the active)"),
    ] = None,
    windows: Annotated[
        bool, typer.Option("--windows", help="also points of no return and attribution over time")
    ] = False,
    as_json: Annotated[
        bool, typer.Option("--json", help="print one JSON object on stdout")
    ] = False,
    out_dir: Annotated[
        Path | None, typer.Option("--out", help="write JSON, CSV, Markdown and figures here")
    ] = None,
    definition: Annotated[
        Definition, typer.Option(help="Halpern-Pearl definition of actual cause")
    ] = Definition.modified,
    dt: Annotated[float | None, typer.Option(help=r"override the RK4 step \[s]")] = None,
    html: HtmlOpt = True,
) -> None:
    """Who is responsible, how much, since when: all-subsets attribution and actual causes."""
    from counterfault.report.attribution import command

    _check_out(out_dir)
    pending: list[Any] = []
    with _user_errors():
        sc = _load(scenario)
        d = _inside(out_dir, sc.name) if out_dir is not None else None
        result = command(
            sc,
            faults=faults,
            windows=windows,
            as_json=as_json,
            out_dir=d,
            dt=dt,
            definition=definition.value,
            console=out,
            progress=_progress,
            then=pending.append if d is not None and html else None,
        )
    if as_json:
        print(_dumps(result))
    if pending:  # the attribution, kept by `then`
        assert d is not None
        _write_reports([lambda: _html_report(pending[0], d / "report.html", sc, as_json)])


class Mode(str, Enum):
    perturbed = "perturbed"
    mismatch = "mismatch"
    abduction = "abduction"


class Backend(str, Enum):
    processes = "processes"
    dask = "dask"


@app.command()
def robustness(
    scenario: Annotated[str, typer.Argument(help="scenario TOML file or built-in name")],
    runs: Annotated[int, typer.Option("--runs", help="number of randomised runs")] = 100,
    spread: Annotated[float, typer.Option(help="half-width of the uniform draw, in (0, 1)")] = 0.25,
    mode: Annotated[
        Mode,
        typer.Option(
            help="perturbed: all worlds use the drawn motor; mismatch: the analyst's nominal"
            " model judges the drawn motor; abduction: the analyst estimates it from its log"
            " (mismatch and abduction are scored against the real motor's own worlds)"
        ),
    ] = Mode.perturbed,
    samples: Annotated[
        int, typer.Option(min=0, help="posterior samples per verdict (mode abduction)")
    ] = 12,
    seed: Annotated[int | None, typer.Option(help="root seed (default: the scenario's)")] = None,
    workers: Annotated[int, typer.Option(help="worker processes")] = 1,
    backend: Annotated[Backend, typer.Option(help="processes (local) or dask")] = Backend.processes,
    address: Annotated[
        str | None, typer.Option(help="Dask scheduler address (default: a LocalCluster)")
    ] = None,
    out_dir: Annotated[
        Path | None,
        typer.Option("--out", help="keep the per-run table here (appended as runs finish)"),
    ] = None,
    resume: Annotated[
        bool, typer.Option(help="complete the study in --out without recomputing a run")
    ] = False,
    as_json: Annotated[
        bool, typer.Option("--json", help="print one JSON object on stdout")
    ] = False,
    parquet: Annotated[bool, typer.Option(help="also write runs.parquet at the end")] = False,
    html: HtmlOpt = True,
) -> None:
    """Randomised-parameter robustness study: how often do the verdicts hold?"""
    from counterfault.experiments.robustness import run_study

    _check_out(out_dir)
    with _user_errors(), _interruptible(out_dir):
        sc = _load(scenario)
        with _progress(f"{sc.name}: {runs} runs ({mode.value})") as cb:
            res = run_study(
                sc,
                runs,
                spread=spread,
                mode=mode.value,
                seed=seed,
                workers=workers,
                backend=backend.value,
                address=address,
                out=out_dir,
                resume=resume,
                progress=cb,
                parquet=parquet,
                samples=samples,
            )
    if as_json:
        print(_dumps(res.to_dict()))
        if out_dir is not None and html:
            with _user_errors():
                _html_report(res, out_dir / "report.html", sc, quiet=True)
        raise typer.Exit(0 if res.finished else 1)  # no run finished: nothing was measured
    # wrapped here, so that a rate and its interval stay on one line
    out.print(res.text(out.width), highlight=False, markup=False, soft_wrap=True)
    if out_dir is not None:
        from counterfault.report.figures import robustness_figure

        with _user_errors():
            fig = robustness_figure(res, out_dir / "robustness.png", sc.case())
        out.print(f"  wrote {out_dir / 'runs.csv'}, {out_dir / 'summary.json'}, {fig}")
        if html:
            with _user_errors():
                _html_report(res, out_dir / "report.html", sc)

    if not res.finished:
        raise typer.Exit(1)


@app.command()
def isolability(
    target: Annotated[
        str,
        typer.Argument(
            help="plant (built-in name or plant file: structural part only) or scenario"
            " (built-in name or file: adds the quantitative part for its experiment)"
        ),
    ],
    sensors: Annotated[
        str | None, typer.Option(help="comma-separated sensors to use (default: all)")
    ] = None,
    unknown_inputs: Annotated[
        str | None,
        typer.Option("--unknown-inputs", help="comma-separated exogenous inputs not known"),
    ] = None,
    as_json: Annotated[
        bool, typer.Option("--json", help="print one JSON object on stdout")
    ] = False,
    out_dir: Annotated[
        Path | None, typer.Option("--out", help="write isolability.json and isolability.md here")
    ] = None,
    rate: Annotated[
        float | None,
        typer.Option(
            "--rate",
            help="sample rate [Hz] of the log the sizes are for (at most each sensor's own,"
            " the default), e.g. 1000 for a log kept at 1 kHz",
        ),
    ] = None,
) -> None:
    """Which faults the sensors can detect and tell apart: structural classes, the isolability
    matrix, one-sensor suggestions; for a scenario also minimum detectable sizes and the
    distinguishability of each pair in its experiment."""
    from counterfault.api import isolability as _isolability

    def names(v: str | None, what: str) -> list[str] | None:
        if v is None:
            return None
        got = [n.strip() for n in v.split(",")]
        if not all(got):
            raise ValueError(f"{what} {v!r}: an empty name; give names separated by commas")
        return got

    _check_out(out_dir)
    with _user_errors(), _progress("isolability", not as_json) as cb:
        result = _isolability(
            target,
            sensors=names(sensors, "--sensors"),
            unknown_inputs=names(unknown_inputs, "--unknown-inputs") or (),
            rates=rate,
            progress=cb,
        )
    with _user_errors():
        from counterfault.report.isolability import render, write_all

        if out_dir is not None:
            for p in write_all(result, out_dir):
                err.print(f"wrote {p}", highlight=False, markup=False)
    if as_json:
        print(_dumps(result.to_dict()))
    else:
        render(result, out)


@app.command()
def diagnose(
    scenario: Annotated[
        str, typer.Argument(help="scenario TOML file or built-in name: the test protocol")
    ],
    log: Annotated[Path, typer.Argument(help="measured log (CSV or Parquet)")],
    max_faults: Annotated[
        int, typer.Option("--max-faults", help="largest fault set tried (hypotheses)")
    ] = 2,
    healthy_log: Annotated[
        Path | None,
        typer.Option(help="log of the same test while healthy: the healthy-value prior"),
    ] = None,
    columns: Annotated[
        Path | None, typer.Option(help="column/unit map (TOML) for a foreign log")
    ] = None,
    calibration_logs: Annotated[
        int, typer.Option(help="simulated healthy logs the detection threshold is set on")
    ] = 20,
    calibration_cache: Annotated[
        Path | None,
        typer.Option(
            help="folder the detection threshold of each test protocol is kept in and reused"
            " from (default: calibrations/ beside the kernel cache)"
        ),
    ] = None,
    no_calibration_cache: Annotated[
        bool, typer.Option("--no-calibration-cache", help="calibrate afresh, keep nothing")
    ] = False,
    method: Annotated[
        str | None,
        typer.Option(
            help="estimator of every hypothesis: auto (the plant's reduced model where it has"
            " one), reduced, generic (all of the plant's faults, onsets estimated), replay;"
            " default: the scenario's \\[abduction] method"
        ),
    ] = None,
    onsets: Annotated[
        bool | None,
        typer.Option(
            "--onsets/--whole-log",
            help="estimate each fault's onset (default: the generic estimator does, the"
            " reduced model takes every fault over the whole log)",
        ),
    ] = None,
    as_json: Annotated[
        bool, typer.Option("--json", help="print one JSON object on stdout")
    ] = False,
    out_dir: Annotated[
        Path | None,
        typer.Option("--out", help="write diagnosis.json, diagnosis.txt and report.html here"),
    ] = None,
    html: HtmlOpt = True,
) -> None:
    """Diagnose a log: is anything wrong (a calibrated detection test), which of the plant's
    faults (a posterior over fault sets up to --max-faults), and what the sensors cannot tell
    apart.  The scenario gives the protocol; its faults are ignored (every fault of the plant
    is a candidate)."""
    from counterfault.diagnosis.diagnose import diagnose as _diagnose

    _check_out(out_dir)
    _check_out(calibration_cache, "--calibration-cache")
    cal_dir = _calibration_folder(calibration_cache, no_calibration_cache)
    with _user_errors():
        sc = _load(scenario)
        case = sc.case()
        lg = _read_log(sc, log, columns)
        hl = _read_log(sc, healthy_log, columns) if healthy_log is not None else None
        opts = _abduction_options(sc)
        with _progress(f"{sc.name}: diagnosing {log.name}", not as_json) as cb:
            result = _diagnose(
                case,
                lg,
                max_faults=max_faults,
                healthy_log=hl,
                calibration_logs_n=calibration_logs,
                tolerances=opts.get("tolerances"),
                bin_width=opts.get("bin_width", 1.0),
                adequacy_limit=opts.get("adequacy_limit", 3.0),
                method=method if method is not None else opts.get("method", "auto"),
                fit_onsets=onsets,
                progress=cb,
                calibration_cache=cal_dir,
            )
        lines = result.lines()
        if out_dir is not None:
            out_dir.mkdir(parents=True, exist_ok=True)
            (out_dir / "diagnosis.json").write_text(_dumps(result.to_dict()) + "\n")
            (out_dir / "diagnosis.txt").write_text("\n".join(lines) + "\n")
    if as_json:
        print(_dumps(result.to_dict()))
    else:
        for line in lines:
            out.print(line, highlight=False, markup=False)
        if out_dir is not None:
            out.print(f"  wrote {out_dir / 'diagnosis.json'}, {out_dir / 'diagnosis.txt'}")
    if out_dir is not None and html:
        d = out_dir
        _write_reports([lambda: _html_report(result, d / "report.html", sc, as_json, log=log)])


@app.command()
def plants(
    show: Annotated[
        str | None, typer.Option(help="print this built-in plant's complete plant file (TOML)")
    ] = None,
) -> None:
    """List the built-in plants (a scenario names one with plant = "NAME", or a plant file;
    copy one with --show NAME > my_plant.toml and edit it)."""
    from counterfault.io.plantfile import builtin_plants

    if show is not None:
        from counterfault.io.builtin import builtin_plant_file

        if show not in builtin_plants():
            _fail(f"no built-in plant {show!r}; built-in: {sorted(builtin_plants())}")
        p = builtin_plant_file(show)
        if p is None:  # an installation without the motor's file
            _fail(
                f"{show} is declared in Python (counterfault.plants.{show}); its plant file is"
                f" examples/plants/{show}.toml of the source distribution"
            )
        sys.stdout.write(p.read_text())
        return
    with _user_errors():
        for name, make in builtin_plants().items():
            p = make()
            loops = ", ".join(f"{lp.actuator} <- {lp.sensor}" for lp in p.loops)
            out.print(
                f"[bold]{name}[/]: {p.doc} ({len(p.states)} states, faults"
                f" {', '.join(p.fault_ids)}; loops {loops})",
                highlight=False,
            )


@app.command()
def scenarios(
    show: Annotated[str | None, typer.Option(help="print this built-in scenario's TOML")] = None,
) -> None:
    """List the built-in scenarios (copy one with --show NAME > my.toml and edit it)."""
    from counterfault.experiments import builtin_names, builtin_path

    if show is not None:
        p = builtin_path(show)
        if p is None:
            _fail(f"no built-in scenario {show!r}; built-in: {builtin_names()}")
        sys.stdout.write(p.read_text())
        return
    for n in builtin_names():
        out.print(n)


def main() -> None:
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
