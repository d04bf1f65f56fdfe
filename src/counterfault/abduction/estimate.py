"""Abduction: estimate the factual plant, its hidden states and its fault sizes from a log.

The three steps of a counterfactual (DoWhy gcm's abduction -> action -> prediction) with a
measured log in place of the simulated factual state:

1. **abduction** (this module): a MAP output-error fit of the plant's *reduced model* (bin
   means; for the motor ``counterfault.plants.dc_motor_abduction``) to the log with
   ``scipy.optimize.least_squares`` (trf, ``x_scale="jac"``, log-parameters, prior residuals),
   a Laplace covariance ``s^2 (J^T J)^-1`` (``s^2`` the reduced chi-square when above 1), and
   the healthy values a removal needs from their priors;
2. **action**: factual and removal worlds built from the estimate (the MAP and posterior
   samples) in :mod:`counterfault.abduction.counterfactual`;
3. **prediction**: all of them stepped together by the engine, sharing inputs and noise.

Effective vs healthy (ABDUCTION.md): keeping a fault in a world needs only its *effective*
value (k0 - FEF4, k_r0 + FMF1, ...), which the data give; removing it needs the *healthy* value,
which data cannot give: it comes from a prior (nominal +- tolerance, uniform).  A fault
magnitude is ``determined_by = "data"`` when the prior spread (sd) of its healthy value is below
a third of its size (the estimated magnitude, or the scenario's starting guess if larger), else
``"prior"``; a data-determined fault within two standard deviations of zero is reported
inactive.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from types import ModuleType
from typing import Any

import numpy as np

from counterfault.scm.interventions import Fault, World
from counterfault.scm.model import Plant


class AbductionError(ValueError):
    """An estimate that cannot be made (no reduced model for the plant, too short a log)."""


class InadequateModel(AbductionError):
    """The fitted model does not explain the log: no verdict is given."""


def reduced_model(plant: Plant) -> ModuleType:
    """The plant's reduced model for estimation (``counterfault.plants.<name>_abduction``)."""
    try:
        return importlib.import_module(f"counterfault.plants.{plant.name}_abduction")
    except ModuleNotFoundError:
        raise AbductionError(
            f"plant {plant.name!r} has no reduced model for estimation from logs"
            f" (counterfault.plants.{plant.name}_abduction); only dc_motor has one"
        ) from None


@dataclass(frozen=True)
class Prior:
    """Healthy value ``center * (1 +- tolerance)``, uniform (Gaussian sd = half-width/sqrt(3))."""

    center: float
    tolerance: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.center) and math.isfinite(self.tolerance)):
            raise ValueError(f"prior must be finite, got {self.center!r} +- {self.tolerance!r}")
        if not 0.0 <= self.tolerance < 1.0:
            raise ValueError(f"prior tolerance must be in [0, 1), got {self.tolerance!r}")

    @property
    def sd(self) -> float:
        return abs(self.center) * self.tolerance / math.sqrt(3.0)

    def draw(self, rng: np.random.Generator) -> float:
        return float(self.center * (1.0 + self.tolerance * rng.uniform(-1.0, 1.0)))


@dataclass(frozen=True)
class ParameterEstimate:
    estimate: float
    sd: float
    determined_by: str  # "data" or "prior"
    prior: Prior | None

    def to_dict(self) -> dict[str, Any]:
        return {"estimate": self.estimate, "sd": self.sd, "determined_by": self.determined_by}


@dataclass(frozen=True)
class FaultEstimate:
    """A candidate fault: effective and healthy value of the parameter it changes (for an
    additive fault: the effective value is the magnitude, the healthy one 0)."""

    id: str
    effective: float
    healthy: float
    magnitude: float
    sd: float
    determined_by: str
    active: bool
    parameter: str | None

    def to_dict(self) -> dict[str, Any]:
        return {
            "effective": self.effective,
            "healthy": self.healthy,
            "magnitude": self.magnitude,
            "sd": self.sd,
            "determined_by": self.determined_by,
            "active": self.active,
        }


_HINT = ".to_frame(), .hidden_frame(), .to_dict(), .plot()"


@dataclass(frozen=True)
class Estimate:
    """What a log says about the factual plant, with its uncertainty (data only)."""

    plant: Plant
    names: tuple[str, ...]  # fitted quantities (parameters and additive faults)
    x: np.ndarray  # MAP in the fit's coordinates (log for parameters)
    cov: np.ndarray
    nominal: Mapping[str, float]
    priors: Mapping[str, Prior]
    parameters: Mapping[str, ParameterEstimate]
    faults: Mapping[str, FaultEstimate]
    fit: Mapping[str, float]  # channel -> normalised RMS residual
    adequacy_limit: float
    hidden_t: np.ndarray  # bin starts [s]
    hidden: Mapping[str, np.ndarray]  # name -> (3, n): 2.5 %, MAP, 97.5 % [K]
    template: World  # the scenario's factual world (windows, shapes, interventions)
    series: Mapping[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    seconds: float = 0.0
    nfev: int = 0
    bin_width: float = 1.0
    _links: Mapping[str, tuple[str, float]] = field(default_factory=dict, repr=False)

    @property
    def adequate(self) -> bool:
        return all(v <= self.adequacy_limit for v in self.fit.values())

    def inadequacy(self) -> str:
        """Why no verdict is given: the channels the model does not explain.

        Returns
        -------
        str
            The refusal, naming each channel past ``adequacy_limit`` and its residual; for
            an adequate estimate, a sentence saying so, with its worst residual.

        Examples
        --------
        >>> est.inadequacy()   # doctest: +SKIP
        'the fitted model explains the log: every normalised RMS residual is at most 3 (...)'
        """
        bad = {k: v for k, v in self.fit.items() if v > self.adequacy_limit}
        if not bad:
            worst = max(self.fit, key=lambda k: self.fit[k], default=None)
            shown = f" (worst: {worst} {self.fit[worst]:.3g})" if worst is not None else ""
            return (
                f"the fitted model explains the log: every normalised RMS residual is at most"
                f" {self.adequacy_limit:g}{shown}"
            )
        worst = ", ".join(f"{k}: {v:.3g}" for k, v in bad.items())
        return (
            f"the fitted model does not explain the log (normalised RMS residual {worst};"
            f" at most {self.adequacy_limit:g} is accepted): the log may come from another plant,"
            " carry a corrupted channel, or a fault that is not among the scenario's candidates."
            " No verdict is given."
        )

    def values(self, x: np.ndarray | None = None) -> dict[str, float]:
        """Effective values of every parameter (nominal where not fitted) and additive faults.

        Parameters
        ----------
        x : numpy.ndarray, optional
            A point in the fit's coordinates (default: the MAP).

        Returns
        -------
        dict of str to float
            Values [SI] by name.

        Examples
        --------
        >>> est.values()["R0"]   # doctest: +SKIP
        0.299
        """
        x = self.x if x is None else x
        v = dict(self.nominal)
        for n, xi in zip(self.names, x, strict=True):
            v[n] = float(self.nominal[n] * math.exp(xi)) if n in self.nominal else float(xi)
        return v

    def world(
        self, name: str = "factual", rng: np.random.Generator | None = None, group: int = 0
    ) -> World:
        """The estimated factual world: the MAP or one posterior sample.

        Parameters
        ----------
        name : str, default "factual"
            The world's name.
        rng : numpy.random.Generator, optional
            None: the MAP, healthy values at their prior centres; a generator: one posterior
            sample (effective values from the Laplace posterior, healthy values and the
            unfitted uncertain parameters from their priors).
        group : int, default 0
            The world's noise group.

        Returns
        -------
        World
            Parameters and fault magnitudes of the estimated plant.

        Examples
        --------
        >>> est.world().faults[0].id   # doctest: +SKIP
        'FEF4'
        """
        if rng is None:
            v = self.values()
        else:
            x = rng.multivariate_normal(self.x, self.cov, method="eigh")
            v = self.values(x)
            for p, prior in self.priors.items():
                if p not in self.names:
                    v[p] = prior.draw(rng)
        params = {p: v[p] for p in self.plant.parameter_names}
        faults = []
        for f in self.template.faults:
            fe = self.faults.get(f.id)
            if fe is None:
                faults.append(f)
                continue
            if fe.parameter is not None:
                par, sign = self._links[f.id]
                eff = v[par]
                prior = self.priors.get(par)
                if rng is None or prior is None:
                    healthy = fe.healthy
                else:
                    healthy = prior.draw(rng)
                mag = (eff - healthy) / sign
                if mag <= 0.0 or (rng is None and not fe.active):
                    # absent (this sample, or the estimate says inactive): the healthy value
                    # is the effective one, so the factual world keeps what the data showed
                    mag, healthy = 0.0, eff
                params[par] = healthy
            elif f.id in self.names:
                mag = max(v[f.id], 0.0)
            else:
                mag = fe.magnitude
            if rng is None and not fe.active:
                mag = 0.0
            faults.append(Fault(f.id, mag, f.start, f.end))
        for p in list(params):
            try:
                self.plant.parameter(p).check(params[p])
            except ValueError:
                params[p] = self.nominal[p]
        return World(
            name,
            params,
            tuple(faults),
            self.template.interventions,
            group=group,
            initial=self.template.initial,
        )

    def to_dict(self) -> dict[str, Any]:
        """The estimate as ``estimate.json`` holds it.

        Returns
        -------
        dict
            ``parameters``, ``faults``, ``fit``, ``adequate``, ``adequacy_limit``,
            ``bin_width_s``, ``notes``, ``fit_seconds``, ``nfev``.

        Examples
        --------
        >>> est.to_dict()["adequate"]   # doctest: +SKIP
        True
        """
        return {
            "parameters": {k: p.to_dict() for k, p in self.parameters.items()},
            "faults": {k: f.to_dict() for k, f in self.faults.items()},
            "fit": dict(self.fit),
            "adequate": self.adequate,
            "adequacy_limit": self.adequacy_limit,
            "bin_width_s": self.bin_width,
            "notes": list(self.notes),
            "fit_seconds": self.seconds,
            "nfev": self.nfev,
        }

    def to_frame(self) -> Any:
        """The estimated parameters and candidate faults, one row each.

        Returns
        -------
        pandas.DataFrame
            Indexed by name; columns ``kind`` (parameter or fault), ``estimate`` (a fault: its
            magnitude), ``sd``, ``determined_by``, and for faults ``effective``,
            ``healthy``, ``active``; SI units of the plant (``frame.attrs["units"]``).

        Examples
        --------
        >>> est.to_frame().loc["FMF1", "active"]   # doctest: +SKIP
        True
        """
        import pandas as pd

        rows = []
        for n, p in self.parameters.items():
            rows.append(
                {"name": n, "kind": "parameter", "estimate": p.estimate, "sd": p.sd}
                | {"determined_by": p.determined_by}
            )
        for n, f in self.faults.items():
            rows.append(
                {"name": n, "kind": "fault", "estimate": f.magnitude, "sd": f.sd}
                | {"determined_by": f.determined_by, "effective": f.effective}
                | {"healthy": f.healthy, "active": f.active}
            )
        df = pd.DataFrame(rows).set_index("name")
        units = {n: self.plant.parameter(n).unit for n in self.parameters}
        units |= {n: self.plant.fault(n).unit for n in self.faults}
        df.attrs["units"] = units
        return df

    def plot(self, truth: Any = None, *, ax: Any = None, path: Any = None) -> Any:
        """Measured vs model bin means per channel with their residuals, and the hidden T_w
        estimate with its 95 % band.

        Parameters
        ----------
        truth : (array, array), optional
            (t [s], true T_w [degC]) to draw beside the estimate (a simulated log).
        ax : sequence of matplotlib Axes, optional
            ``2 * (channels + 1)`` Axes, row by row (default: a new figure).
        path : str or os.PathLike, optional
            Also save the figure there.

        Returns
        -------
        matplotlib.figure.Figure
            The figure (built without pyplot: the session's backend is unchanged).

        Raises
        ------
        ValueError
            ``ax`` holds the wrong number of Axes.

        Examples
        --------
        >>> fig = est.plot()   # doctest: +SKIP
        """
        from counterfault.display.plots import fit_plot, saved

        return saved(fit_plot(self, truth, ax=ax), path, dpi=100)

    def _tables(self) -> list[Any]:
        from counterfault.display.text import Table, fmt_number

        rows = [
            [n, "parameter", fmt_number(p.estimate), fmt_number(p.sd), p.determined_by, ""]
            for n, p in self.parameters.items()
        ]
        rows += [
            [n, "fault", fmt_number(f.magnitude), fmt_number(f.sd), f.determined_by]
            + ["active" if f.active else "INACTIVE"]
            for n, f in self.faults.items()
        ]
        fit = ", ".join(f"{k} {v:.3g}" for k, v in self.fit.items())
        notes = [f"fit (normalised RMS residual per channel): {fit}", self.inadequacy()]
        notes += list(self.notes)
        head = ["name", "kind", "estimate", "sd", "determined by", "state"]
        return [Table(head, rows, None, notes)]

    def _header(self) -> str:
        ok = "adequate" if self.adequate else "NOT ADEQUATE"
        return (
            f"Estimate of {self.plant.name} from a log: {len(self.parameters)} parameters,"
            f" {len(self.faults)} candidate faults, {ok} ({self.nfev} evaluations,"
            f" {self.seconds:.2f} s)"
        )

    def __repr__(self) -> str:
        from counterfault.display.text import short_text

        return short_text(self._header(), self._tables(), _HINT)

    def _repr_html_(self) -> str:
        from counterfault.display.text import html_block

        return html_block(self._header(), self._tables(), _HINT)

    def hidden_frame(self):
        """The hidden temperatures over time, with their 95 % band.

        Returns
        -------
        pandas.DataFrame
            ``t_s`` (bin start [s]) and ``T_w_C``, ``T_w_lo_C``, ``T_w_hi_C`` (and the same
            for ``T_h``) in degrees Celsius (the names say so).

        Examples
        --------
        >>> est.hidden_frame().columns[0]   # doctest: +SKIP
        't_s'
        """
        import pandas as pd

        data: dict[str, Any] = {"t_s": self.hidden_t}
        for name, arr in self.hidden.items():
            data[f"{name}_C"] = arr[1] - 273.15
            data[f"{name}_lo_C"] = arr[0] - 273.15
            data[f"{name}_hi_C"] = arr[2] - 273.15
        return pd.DataFrame(data)


def _sensor_table(plant: Plant, sensors: Any) -> tuple[dict[str, float], dict[str, float]]:
    """Noise standard deviation and quantum of each sensor, as the engine uses them."""
    from counterfault.sensors.measurement import SensorConfig

    tab = (sensors if sensors is not None else SensorConfig()).table(plant)
    names = [s.name for s in plant.sensors]
    return (
        {n: float(tab[j, 0]) for j, n in enumerate(names)},
        {n: float(tab[j, 1]) for j, n in enumerate(names)},
    )


def abduce_problem(
    plant: Plant,
    template: World,
    nominal: Mapping[str, float],
    profiles: Mapping[str, Any],
    sensors: Any,
    log: Any,
    *,
    duration: float,
    t0: float = 0.0,
    tolerances: Mapping[str, float] | None = None,
    bin_width: float = 1.0,
    adequacy_limit: float = 3.0,
    band_samples: int = 64,
    seed: int = 0,
) -> Estimate:
    """Fit the plant's reduced model to ``log`` (see the module docstring).

    ``template`` is the scenario's factual world: its faults are the candidates (their
    magnitudes the starting guesses, their windows kept), ``nominal`` the analyst's parameters
    (prior centres), ``tolerances`` the relative half-width of each healthy-value prior
    (default: the plant's reduced model's ``DEFAULT_TOLERANCE`` for its ``UNCERTAIN`` set).
    """
    import time

    from scipy.optimize import least_squares

    t_start = time.perf_counter()
    rm = reduced_model(plant)
    for f in template.faults:
        if f.start > t0 or f.end < t0 + duration:
            raise AbductionError(
                f"fault {f.id}: a candidate fault with a time window ({f.start:g} s to"
                f" {f.end:g} s) cannot be estimated yet: estimation assumes each fault acts over"
                " the whole log"
            )
    tol = {p: rm.DEFAULT_TOLERANCE for p in rm.UNCERTAIN}
    for p, v in (tolerances or {}).items():
        if p not in plant.parameter_names:
            raise AbductionError(f"prior for unknown parameter {p!r}")
        tol[p] = float(v)
    priors = {p: Prior(float(nominal[p]), t) for p, t in tol.items() if t > 0.0}
    init = dict(template.initial or {})
    if not init:
        u0 = {n: float(prof(t0)) for n, prof in profiles.items()}
        u0[plant.actuator] = 0.0
        init = {s: float(plant.initial[s](nominal, u0)) for s in plant.state_names}
    sig, quanta = _sensor_table(plant, sensors)
    F = rm.features(
        log,
        profiles,
        nominal,
        sig,
        quanta=quanta,
        sector=any(f.id in getattr(rm, "SECTOR_FAULTS", ()) for f in template.faults),
        duration=duration,
        bin_width=bin_width,
        t0=t0,
        initial=init,
    )
    cands = {f.id: f for f in template.faults}
    links = {fid: rm.LINKS[fid] for fid in cands if fid in rm.LINKS}
    linked_params = {par for par, _ in links.values()}
    fitted = [p for p in rm.PARAMETERS if p in linked_params or p in priors]
    additive = [fid for fid in rm.ADDITIVE_FAULTS if fid in cands]
    names = tuple(fitted + additive)
    start = rm.start_values(F, nominal, fitted)
    x0 = np.array(
        [math.log(start[n] / nominal[n]) for n in fitted]
        + [max(cands[f].magnitude, 1e-3) for f in additive]
    )
    # prior residuals in log space (sd of the uniform prior, relative)
    prior_idx = [j for j, n in enumerate(fitted) if n in priors and n not in linked_params]
    prior_sd = np.array([priors[fitted[j]].tolerance / math.sqrt(3.0) for j in prior_idx])

    def values(x: np.ndarray) -> dict[str, float]:
        v = dict(nominal)
        for n, xi in zip(names, x, strict=True):
            v[n] = float(nominal[n] * math.exp(xi)) if n in nominal else float(xi)
        return v

    channels = tuple(rm.CHANNELS)

    def resid(x: np.ndarray) -> np.ndarray:
        # a trial step far out (a log the model cannot explain) must not overflow: effective
        # values are held within a factor e^6 of nominal, non-finite residuals made large
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            xc = x.copy()
            xc[: len(fitted)] = np.clip(xc[: len(fitted)], -6.0, 6.0)
            r = rm.residuals(values(xc), F)
            out = np.concatenate([r[c] for c in channels] + [x[prior_idx] / prior_sd])
        return np.where(np.isfinite(out), np.clip(out, -1e12, 1e12), 1e12)

    # unbounded: trf with bounds stalls in the tau_C / k_r / eta_h valley (measured); an
    # additive fault estimated below zero is reported as 0 and inactive
    sol = least_squares(resid, x0, method="trf", x_scale="jac")
    r = rm.residuals(values(sol.x), F)
    fit = {c: float(np.sqrt(np.mean(r[c] ** 2))) for c in channels}
    n_data = sum(r[c].size for c in channels)
    chi2 = float(sum(np.sum(r[c] ** 2) for c in channels))
    s2 = max(1.0, chi2 / max(n_data - len(names), 1))
    Jm = sol.jac
    cov = np.linalg.pinv(Jm.T @ Jm) * s2
    cov = 0.5 * (cov + cov.T)  # symmetric (sampled by eigendecomposition: PSD suffices)
    sd_x = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    v = values(sol.x)
    parameters: dict[str, ParameterEstimate] = {}
    for j, n in enumerate(fitted):
        sd = v[n] * sd_x[j]
        pr = priors.get(n) if n not in linked_params else None
        by = "data" if pr is None or sd < 0.5 * pr.sd else "prior"
        parameters[n] = ParameterEstimate(v[n], float(sd), by, pr)
    faults: dict[str, FaultEstimate] = {}
    for fid, f in cands.items():
        if fid in links:
            par, sign = links[fid]
            pr = priors.get(par)
            healthy = float(nominal[par])
            eff = v[par]
            mag = (eff - healthy) / sign
            sd_h = pr.sd if pr is not None else 0.0
            sd_e = parameters[par].sd
            sd = math.hypot(sd_e, sd_h)
            # the prior decides when its spread is a third of the fault's size or more (the
            # size: the estimate, or the scenario's starting guess for a fault found absent)
            by = "prior" if sd_h > max(abs(mag), abs(f.magnitude)) / 3.0 else "data"
            fd = plant.fault(fid)
            active = not (by == "data" and abs(mag) < 2.0 * sd)
            if fd.sign != "any" and mag <= 0.0:
                active = False
            faults[fid] = FaultEstimate(fid, eff, healthy, max(mag, 0.0), sd, by, active, par)
        elif fid in additive:
            j = names.index(fid)
            mag = max(v[fid], 0.0)
            sd = float(sd_x[j])
            active = mag > 2.0 * sd
            faults[fid] = FaultEstimate(fid, mag, 0.0, mag, sd, "data", active, None)
        else:
            faults[fid] = FaultEstimate(
                fid, f.magnitude, 0.0, f.magnitude, float("nan"), "prior", True, None
            )
    # hidden states with a 95 % band from posterior samples of the fitted quantities
    rng = np.random.default_rng(seed)
    map_hidden = rm.hidden(v, F)
    draws = {k: [] for k in map_hidden}
    for _ in range(band_samples):
        xs = rng.multivariate_normal(sol.x, cov, method="eigh")
        hs = rm.hidden(values(xs), F)
        for k in hs:
            draws[k].append(hs[k])
    # a draw from a poorly determined fit (one the adequacy check refuses) can leave the
    # physical range and diverge: its band edges are then infinite or NaN, not a warning
    with np.errstate(invalid="ignore", over="ignore"):
        hidden = {
            k: np.vstack(
                [
                    np.percentile(draws[k], 2.5, axis=0),
                    map_hidden[k],
                    np.percentile(draws[k], 97.5, axis=0),
                ]
            )
            for k in map_hidden
        }
    notes = []
    if {"FMF1", "FMF2"} & set(cands):
        note = rm.single_speed_note(F)
        if note:
            notes.append(note)
    return Estimate(
        plant=plant,
        names=names,
        x=sol.x,
        cov=cov,
        nominal=dict(nominal),
        priors=priors,
        parameters=parameters,
        faults=faults,
        fit=fit,
        adequacy_limit=adequacy_limit,
        hidden_t=F.t,
        hidden=hidden,
        template=template,
        series=rm.predict(v, F),
        notes=tuple(notes),
        seconds=time.perf_counter() - t_start,
        nfev=int(sol.nfev),
        bin_width=bin_width,
        _links=links,
    )


def abduce(case: Any, log: Any, *, healthy_log: Any = None, **kw: Any) -> Estimate:
    """Estimate the factual plant of ``case`` (a :class:`~counterfault.responsibility.case.Case`)
    from a measured ``log`` (a :class:`counterfault.abduction.log.Log`); ``kw`` as
    :func:`abduce_problem` (``tolerances``, ``bin_width``, ``adequacy_limit``).

    ``healthy_log``: a log of the same test (the case's inputs) recorded while the plant was
    healthy.  It is fitted first, without faults; every parameter it determines becomes the
    prior of the healthy value (centre: its estimate, sd: its standard deviation), so a
    removal no longer rests on the datasheet tolerance.  :func:`counterfault.abduce` also takes
    a scenario in any form and log files."""
    plant = case.plant
    nominal = dict(case.nominal)
    tol = dict(kw.pop("tolerances", None) or {})
    common = dict(duration=case.options.duration, t0=case.options.t0, seed=case.seed, **kw)
    if healthy_log is not None:
        healthy = replace(case.factual, faults=(), name="healthy")
        ref = abduce_problem(
            plant,
            healthy,
            nominal,
            case.exogenous.profiles(plant),
            case.sensors,
            healthy_log,
            tolerances=tol,
            **common,
        )
        if not ref.adequate:
            raise InadequateModel("healthy reference log: " + ref.inadequacy())
        for p, pe in ref.parameters.items():
            if pe.determined_by == "data" and pe.estimate != 0.0:
                nominal[p] = pe.estimate
                tol[p] = min(max(math.sqrt(3.0) * pe.sd / abs(pe.estimate), 1e-9), 0.5)
    return abduce_problem(
        plant,
        case.factual,
        nominal,
        case.exogenous.profiles(plant),
        case.sensors,
        log,
        tolerances=tol,
        **common,
    )


def posterior_worlds(
    est: Estimate, sets: Sequence[tuple[str, ...]], samples: int, seed: int
) -> list[list[World]]:
    """``samples`` groups of [factual_s, do(S)_s for S in sets], one posterior sample each."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xABD]))
    out = []
    for s in range(samples):
        fact = est.world(f"sample{s}:factual", rng)
        out.append([fact] + [fact.without(S, name=f"sample{s}:{'+'.join(S)}") for S in sets])
    return out
