"""The data of an estimation from a log: the problem handed to an estimator and the estimate.

Both estimators (the plant's hand-written reduced model, :mod:`counterfault.abduction.estimate`,
and the generic one, :mod:`counterfault.abduction.generic`) take a :class:`Problem` and return
an :class:`Estimate`; everything downstream (``explain --log``, ``abduce``, abduction studies,
the figures) reads the estimate only, never which estimator made it.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from counterfault.scm.interventions import Fault, World
from counterfault.scm.model import Plant

#: the prefix of a fitted initial state, and of a fitted fault onset, in ``Estimate.names``
INITIAL = "initial."
ONSET = "onset."


class AbductionError(ValueError):
    """An estimate that cannot be made (no reduced model for the plant, too short a log)."""


#: bins per batch of the residual-structure statistic, and its default limit
STRUCTURE_WINDOW = 30
STRUCTURE_LIMIT = 3.0


class InadequateModel(AbductionError):
    """The fitted model does not explain the log: no verdict is given."""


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
    #: the estimated onset [s] and its sd (None: the onset was given, not estimated)
    onset: float | None = None
    onset_sd: float | None = None

    def to_dict(self) -> dict[str, Any]:
        d = {
            "effective": self.effective,
            "healthy": self.healthy,
            "magnitude": self.magnitude,
            "sd": self.sd,
            "determined_by": self.determined_by,
            "active": self.active,
        }
        if self.onset is not None:
            d.update(onset=self.onset, onset_sd=self.onset_sd)
        return d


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
    #: "reduced" (the plant's hand-written reduced model) or "generic" (its mechanisms)
    method: str = "reduced"
    #: how each fitted name maps to a value: "log" (nominal * exp(x)), "linear", "fault"
    #: (a magnitude), "initial" (an initial state, named ``initial.<state>``); by default a
    #: parameter is "log" and anything else "linear"
    coords: Mapping[str, str] = field(default_factory=dict, repr=False)
    engine_calls: int = 0
    #: the fit's residual cost for a model comparison (diagnosis): ``chi2`` the sum of the
    #: squared normalised data residuals at the MAP, ``prior_chi2`` that of the prior residuals
    #: (each fitted parameter's healthy-value prior), ``n_data`` the number of data residuals,
    #: ``information`` J^T J of all residuals in the fit's coordinates (not scaled by the
    #: reduced chi-square); NaN / 0 / None where an estimate was built without them
    chi2: float = math.nan
    prior_chi2: float = math.nan
    n_data: int = 0
    information: np.ndarray | None = field(default=None, repr=False, compare=False)
    #: what the reduced model's extra channels show at the MAP before any protocol offset
    #: (the motor: "gate", its sector-gate contrast per bin), for a calibration to average
    patterns: Mapping[str, np.ndarray] = field(default_factory=dict, repr=False, compare=False)
    #: channel -> the structure of its normalised residuals over time (residual_structure:
    #: about 1 for white residuals), and the largest accepted
    structure: Mapping[str, float] = field(default_factory=dict)
    structure_limit: float = STRUCTURE_LIMIT
    #: the model-form alternatives weighed for the hidden states' bands (the reduced model's
    #: MODEL_FORMS): name -> {"description", "probability" (posterior, even prior odds),
    #: "log_bayes_factor" (against this model), "parameters" {name: (estimate, sd)}, "fit",
    #: "structure"}; empty where none was fitted
    model_forms: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)

    @property
    def adequate(self) -> bool:
        return all(v <= self.adequacy_limit for v in self.fit.values()) and not any(
            v > self.structure_limit for v in self.structure.values()
        )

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
        shaped = {k: v for k, v in self.structure.items() if v > self.structure_limit}
        if not bad and not shaped:
            worst = max(self.fit, key=lambda k: self.fit[k], default=None)
            shown = f" (worst: {worst} {self.fit[worst]:.3g})" if worst is not None else ""
            return (
                f"the fitted model explains the log: every normalised RMS residual is at most"
                f" {self.adequacy_limit:g}{shown}"
            )
        why = []
        if bad:
            worst = ", ".join(f"{k}: {v:.3g}" for k, v in bad.items())
            why.append(
                f"normalised RMS residual {worst}; at most {self.adequacy_limit:g} is accepted"
            )
        if shaped:
            worst = ", ".join(f"{k}: {v:.3g}" for k, v in shaped.items())
            why.append(
                f"the residuals follow a course in time the model lacks (structure {worst}:"
                f" the variance of their {STRUCTURE_WINDOW}-bin means over that of white"
                f" noise; at most {self.structure_limit:g} is accepted)"
            )
        return (
            f"the fitted model does not explain the log ({'; '.join(why)}): the log may come"
            " from another plant, carry a corrupted channel, or a fault that is not among the"
            " scenario's candidates. No verdict is given."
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
            kind = self.coords.get(n, "log" if n in self.nominal else "linear")
            v[n] = float(self.nominal[n] * math.exp(xi)) if kind == "log" else float(xi)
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
            if self.method == "generic":
                x = self.draw(rng)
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
            if fe.parameter is not None and f.id in self._links:  # a whole-log linked fault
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
                mag = v[f.id] if self.plant.fault(f.id).sign == "any" else max(v[f.id], 0.0)
            else:
                mag = fe.magnitude
            if rng is None and not fe.active:
                mag = 0.0
            start = min(max(v.get(ONSET + f.id, f.start), 0.0), f.end)
            faults.append(Fault(f.id, mag, start, f.end))
        for p in list(params):
            try:
                self.plant.parameter(p).check(params[p])
            except ValueError:
                params[p] = self.nominal[p]
        initial = dict(self.template.initial) if self.template.initial else None
        fitted = {n[len(INITIAL) :]: v[n] for n in self.names if n.startswith(INITIAL)}
        if fitted:
            initial = {**(initial or {}), **fitted}
        return World(
            name,
            params,
            tuple(faults),
            self.template.interventions,
            group=group,
            initial=initial,
        )

    def draw(self, rng: np.random.Generator, tries: int = 100) -> np.ndarray:
        """One posterior sample of the fitted coordinates: the Laplace posterior truncated
        to the faults' signs (a non-negative fault drawn below 0 is drawn again, so that a
        fault and the parameter it trades off with move together: clamping the fault alone
        would move the effective value the data fixed) and, for the generic estimator, whose
        parameters are healthy values, to their uniform priors' support (the posterior has no
        mass outside it; the Gaussian that stands in for a prior-determined direction does).

        Parameters
        ----------
        rng : numpy.random.Generator
            The source of the draw.
        tries : int, default 100
            Draws before the last one is clamped to the signs instead.

        Returns
        -------
        numpy.ndarray
            A point in the fit's coordinates (as ``x``).

        Examples
        --------
        >>> est.draw(np.random.default_rng(0)).shape == est.x.shape   # doctest: +SKIP
        True
        """
        upper = self.upper_bounds() if self.method == "generic" else None
        lower = self.lower_bounds()
        if self.method == "generic":
            lower = np.maximum(lower, prior_support(self.names, self.coords, self.priors)[0])
        return truncated_draw(rng, self.x, self.cov, lower, tries, upper=upper)

    def upper_bounds(self) -> np.ndarray:
        """The upper bound of each fitted coordinate: the prior's support for a generic
        estimate's parameter with a uniform healthy-value prior, else ``inf``.

        Returns
        -------
        numpy.ndarray
            Per name in ``names``.

        Examples
        --------
        >>> est.upper_bounds()   # doctest: +SKIP
        array([0.22314355, ..., inf])
        """
        if self.method != "generic":
            return np.full(len(self.names), np.inf)
        return prior_support(self.names, self.coords, self.priors)[1]

    def lower_bounds(self) -> np.ndarray:
        """The lower bound of each fitted coordinate: 0 for a fault that cannot be negative.

        Returns
        -------
        numpy.ndarray
            ``-inf`` or 0 per name in ``names``.

        Examples
        --------
        >>> est.lower_bounds()   # doctest: +SKIP
        array([-inf, ..., 0.])
        """
        lo = np.full(len(self.names), -np.inf)
        for j, n in enumerate(self.names):
            if n in self.plant.fault_ids and self.plant.fault(n).sign != "any":
                lo[j] = 0.0
        return lo

    def to_dict(self) -> dict[str, Any]:
        """The estimate as ``estimate.json`` holds it.

        Returns
        -------
        dict
            ``parameters``, ``faults``, ``fit``, ``adequate``, ``adequacy_limit``,
            ``bin_width_s``, ``notes``, ``fit_seconds``, ``nfev``, and ``model_forms``
            where alternatives were weighed for the hidden states' bands.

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
            # NaN (a channel under 20 bins) as null: estimate.json is strict JSON
            "structure": {k: (v if math.isfinite(v) else None) for k, v in self.structure.items()},
            "structure_limit": self.structure_limit,
            "bin_width_s": self.bin_width,
            "notes": list(self.notes),
            "fit_seconds": self.seconds,
            "nfev": self.nfev,
            "method": self.method,
        } | (
            {"model_forms": {k: dict(v) for k, v in self.model_forms.items()}}
            if self.model_forms
            else {}
        )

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

    def hidden_unit(self, name: str) -> str:
        """The unit of hidden state ``name`` as the frames show it.

        Parameters
        ----------
        name : str
            A hidden state.

        Returns
        -------
        str
            The plant's unit of the state; ``"C"`` for a temperature (shown in degC).

        Examples
        --------
        >>> est.hidden_unit("T_w")   # doctest: +SKIP
        'C'
        """
        unit = {s.name: s.unit for s in self.plant.states}.get(name, "")
        return "C" if unit == "K" else unit

    def hidden_frame(self):
        """The hidden states over time, with their 95 % band.

        Returns
        -------
        pandas.DataFrame
            ``t_s`` (bin start [s]) and per hidden state its bin means with the band: a
            temperature in degrees Celsius (``T_w_C``, ``T_w_lo_C``, ``T_w_hi_C``), anything
            else in the plant's unit (``h1``, ``h1_lo``, ``h1_hi``); units in ``attrs``.

        Examples
        --------
        >>> est.hidden_frame().columns[0]   # doctest: +SKIP
        't_s'
        """
        import pandas as pd

        data: dict[str, Any] = {"t_s": self.hidden_t}
        units = {"t_s": "s"}
        for name, arr in self.hidden.items():
            if self.hidden_unit(name) == "C":
                off, suf = 273.15, "_C"
            else:
                off, suf = 0.0, ""
            for col, row in ((f"{name}{suf}", 1), (f"{name}_lo{suf}", 0), (f"{name}_hi{suf}", 2)):
                data[col] = arr[row] - off
                units[col] = self.hidden_unit(name)
        df = pd.DataFrame(data)
        df.attrs["units"] = units
        return df


def residual_structure(z: np.ndarray, window: int = STRUCTURE_WINDOW) -> float:
    """How much a channel's normalised residuals (in time order) follow a course of their
    own: ``window`` times the variance of their means over consecutive batches of ``window``
    bins (fewer where the channel has under ten batches), about 1 for white residuals
    (chi-square over its degrees of freedom: with 40 batches it passes 2.1 once in a
    million), far more where the model lacks a dynamic (a third thermal node between
    winding and housing: 5.8 and 22 on the housing temperature of the motor's reduced and
    generic fits, measured before the division by the residuals' own variance).  A constant
    offset and the residuals' level are left to the RMS residual: the batch means' variance
    is divided by the residuals' own variance, or by 1 (the noise model's) where that is
    larger.  NaN below 20 bins."""
    z = np.asarray(z, dtype=float)
    z = z[np.isfinite(z)]
    if z.size < 20:
        return math.nan
    w = max(2, min(window, z.size // 10))
    m = z.size // w
    means = z[: m * w].reshape(m, w).mean(axis=1)
    # relative to the residuals' own spread where that exceeds the noise model's (1): a noise
    # level the sigma underrates is the RMS check's to judge, not a course in time (white
    # residuals at RMS 2.3 read 5.3 otherwise); where the sigma overrates it, a course is
    # judged against the sigma (a 0.29 V sector drop left the current's residuals at RMS 0.3
    # with a course of a tenth of a sigma: 4.1 against their own spread, 0.4 against 1)
    spread = max(float(np.var(z[: m * w])), 1.0)
    return float(np.var(means) * w / spread)


def structure_weighted_information(
    Jm: np.ndarray,
    r: Mapping[str, np.ndarray],
    channels: Sequence[str],
    structure: Mapping[str, float],
) -> np.ndarray:
    """J^T J with each channel's rows divided by the square root of its residuals' structure
    where that exceeds 1 (the rows after the channels, the priors', as they are).

    The structure statistic is a batch-means estimate of the residuals' long-run variance over
    their variance: residuals that follow a course of their own (a dynamic the model lacks)
    carry fewer independent data than they have bins, and the parameters they inform are
    uncertain by that factor more (the batch-means correction of the variance of a mean under
    autocorrelation).  White residuals read about 1 and keep their weight; the Laplace
    evidence and the adequacy checks use the plain J^T J and chi^2."""
    w = np.ones(Jm.shape[0])
    at = 0
    for c in channels:
        n = r[c].size
        s = structure.get(c, math.nan)
        if math.isfinite(s) and s > 1.0:
            w[at : at + n] = 1.0 / math.sqrt(s)
        at += n
    Jw = Jm * w[:, None]
    return Jw.T @ Jw


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """Hold BLAS to one thread inside a fit: its linear algebra is small (a few thousand rows,
    about ten columns) and fastest on one thread, while two OpenBLAS threads spin against the
    engine's on a 2-core machine (an SVD of 3616 x 16 took 155 ms inside the decoupled motor
    fit, against 2-10 ms alone)."""
    try:
        from threadpoolctl import threadpool_limits
    except ModuleNotFoundError:  # pragma: no cover - a declared dependency
        yield
        return
    # load scipy's own BLAS first: a limit reaches only the libraries loaded when it is set
    import scipy.linalg  # noqa: F401
    import scipy.optimize  # noqa: F401

    with threadpool_limits(limits=1, user_api="blas"):
        yield


def truncated_draw(
    rng: np.random.Generator,
    mean: np.ndarray,
    cov: np.ndarray,
    lower: np.ndarray,
    tries: int = 100,
    upper: np.ndarray | None = None,
) -> np.ndarray:
    """A draw of N(mean, cov) with every coordinate in [``lower``, ``upper``] (rejection;
    after ``tries`` draws the last one clipped)."""
    hi = np.full(len(mean), np.inf) if upper is None else upper
    x = mean
    for _ in range(max(1, tries)):
        x = rng.multivariate_normal(mean, cov, method="eigh")
        if np.all(x >= lower) and np.all(x <= hi):
            return x
    return np.clip(x, lower, hi)


def prior_support(
    names: tuple[str, ...], coords: Mapping[str, str] | None, priors: Mapping[str, Prior]
) -> tuple[np.ndarray, np.ndarray]:
    """Per fitted coordinate, the support of its uniform healthy-value prior (centre times
    1 -+ tolerance) in the fit's coordinates (``log``: the logarithm of the ratio to the
    centre; ``linear``: the value), and (-inf, inf) where there is no prior."""
    lo = np.full(len(names), -np.inf)
    hi = np.full(len(names), np.inf)
    for j, n in enumerate(names):
        pr = priors.get(n)
        if pr is None or not pr.tolerance > 0:
            continue
        kind = (coords or {}).get(n, "log")
        if kind == "log":
            lo[j], hi[j] = math.log1p(-pr.tolerance), math.log1p(pr.tolerance)
        elif kind == "linear":
            a, b = pr.center * (1 - pr.tolerance), pr.center * (1 + pr.tolerance)
            lo[j], hi[j] = min(a, b), max(a, b)
    return lo, hi


def _sensor_table(plant: Plant, sensors: Any) -> tuple[dict[str, float], dict[str, float]]:
    """Noise standard deviation and quantum of each sensor, as the engine uses them."""
    from counterfault.sensors.measurement import SensorConfig

    tab = (sensors if sensors is not None else SensorConfig()).table(plant)
    names = [s.name for s in plant.sensors]
    return (
        {n: float(tab[j, 0]) for j, n in enumerate(names)},
        {n: float(tab[j, 1]) for j, n in enumerate(names)},
    )


@dataclass(frozen=True)
class Problem:
    """One estimation: the plant, the analyst's view of the test and the log (data only).

    ``template`` is the scenario's factual world (its faults are the candidates: magnitudes
    the starting guesses, windows kept), ``nominal`` the analyst's parameters (the prior
    centres), ``profiles`` the scenario's known inputs, ``sensors`` the sensor suite,
    ``tolerance_overrides`` the relative half-widths of healthy-value priors that replace the
    plant's defaults (``Plant.estimation``), ``dt`` [s] the step of a simulating estimator.
    """

    plant: Plant
    template: World
    nominal: Mapping[str, float]
    profiles: Mapping[str, Any]
    sensors: Any
    log: Any
    duration: float
    t0: float = 0.0
    tolerance_overrides: Mapping[str, float] = field(default_factory=dict)
    bin_width: float = 1.0
    adequacy_limit: float = 3.0
    band_samples: int = 64
    seed: int = 0
    dt: float = 1e-4
    max_iterations: int | None = None
    #: candidate faults whose onset is estimated (the template's ``start`` the first guess)
    fit_onsets: tuple[str, ...] = ()
    #: the largest accepted residual structure per channel (:func:`residual_structure`)
    structure_limit: float = STRUCTURE_LIMIT
    #: what this test protocol leaves in a reduced model's extra channels on a healthy plant
    #: (measured on the calibration's simulated healthy logs; the motor: the sector-gate
    #: contrast, ``{"gate": per bin, "gate_var": its variance}``); empty: those channels unused
    protocol_offsets: Mapping[str, Any] = field(default_factory=dict)
    #: fit the reduced model's model-form alternatives (its ``MODEL_FORMS``) beside it and mix
    #: the hidden states' bands by their evidence (only where bands are drawn)
    model_forms: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "fit_onsets", tuple(self.fit_onsets))
        cands = [f.id for f in self.template.faults]
        bad = [f for f in self.fit_onsets if f not in cands]
        if bad:
            raise AbductionError(
                f"fit_onsets: {bad} are not candidate faults (the candidates: {cands})"
            )
        for p, v in self.tolerance_overrides.items():
            if p not in self.plant.parameter_names:
                raise AbductionError(f"prior for unknown parameter {p!r}")
            if isinstance(v, bool) or not (math.isfinite(v) and 0.0 <= v < 1.0):
                raise AbductionError(f"prior tolerance of {p!r} must be in [0, 1), got {v!r}")
        if isinstance(self.structure_limit, bool) or not self.structure_limit > 1.0:
            raise AbductionError(
                f"structure_limit must be a number > 1 (white residuals give about 1), got"
                f" {self.structure_limit!r}"
            )
        if not (math.isfinite(self.bin_width) and self.bin_width > 0):
            raise AbductionError(f"bin_width must be a finite number > 0 s, got {self.bin_width!r}")

    @property
    def tolerances(self) -> dict[str, float]:
        """The relative half-width of each healthy-value prior (the plant's, overridden)."""
        tol = self.plant.estimation.tolerances(self.plant)
        tol.update(self.tolerance_overrides)
        return tol

    @property
    def timed(self) -> list[Fault]:
        """The candidate faults with a window inside the log (an onset or an end)."""
        return [
            f for f in self.template.faults if f.start > self.t0 or f.end < self.t0 + self.duration
        ]
