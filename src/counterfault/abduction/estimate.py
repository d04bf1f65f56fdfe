"""Abduction: estimate the factual plant, its hidden states and its fault sizes from a log.

The three steps of a counterfactual (DoWhy gcm's abduction -> action -> prediction) with a
measured log in place of the simulated factual state:

1. **abduction** (this module chooses the estimator, :func:`abduce_problem`; a plant without
   a reduced model, or a candidate fault with a window or an onset to estimate, goes to the
   generic one, :mod:`counterfault.abduction.generic`): here a MAP output-error fit of the
   plant's *reduced model* (bin means; for the motor
   ``counterfault.plants.dc_motor_abduction``, the plant's ``estimation.reduced_model``) with
   ``scipy.optimize.least_squares`` (trf, ``x_scale="jac"``, log-parameters, prior residuals)
   to the log, a Laplace covariance ``s^2 (J^T J)^-1`` (``s^2`` the reduced chi-square when
   above 1), and the healthy values a removal needs from their priors;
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
from dataclasses import replace
from types import ModuleType
from typing import Any

import numpy as np

from counterfault.abduction.problem import (
    STRUCTURE_LIMIT,
    AbductionError,
    Estimate,
    FaultEstimate,
    InadequateModel,
    ParameterEstimate,
    Prior,
    Problem,
    _sensor_table,
    one_blas_thread,
    residual_structure,
    structure_weighted_information,
)
from counterfault.scm.interventions import World
from counterfault.scm.model import Plant

__all__ = [
    "AbductionError",
    "Estimate",
    "FaultEstimate",
    "InadequateModel",
    "ParameterEstimate",
    "Prior",
    "Problem",
    "abduce",
    "abduce_problem",
    "posterior_worlds",
    "reduced_model",
]


def reduced_model(plant: Plant) -> ModuleType | None:
    """The plant's hand-written reduced model for estimation (the fast path its
    ``estimation.reduced_model`` names), or None: the generic estimator serves it."""
    path = plant.estimation.reduced_model
    if path is None:
        return None
    try:
        return importlib.import_module(path)
    except ModuleNotFoundError:
        raise AbductionError(
            f"plant {plant.name!r}: its reduced model for estimation {path!r} cannot be imported"
        ) from None


#: the estimators a problem can be handed to
METHODS = ("auto", "reduced", "generic", "replay")


#: evaluations a reduced fit from a warm start may take before the closed-form start serves
WARM_NFEV = 30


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
    dt: float = 1e-4,
    method: str = "auto",
    max_iterations: int | None = None,
    fit_onsets: tuple[str, ...] = (),
    structure_limit: float = STRUCTURE_LIMIT,
    feature_cache: dict | None = None,
    warm_start: Estimate | None = None,
    protocol_offsets: Mapping[str, Any] | None = None,
    model_forms: bool = True,
) -> Estimate:
    """Estimate the factual plant from ``log`` (see :class:`Problem` for the arguments).

    ``method``: ``"reduced"`` the plant's hand-written reduced model (bin means of a
    quasi-static model; the motor's), ``"generic"`` the output-error fit of the plant's own
    mechanisms replayed from the log's commands (:mod:`counterfault.abduction.generic`; every
    plant), with the states the plant's ``estimation.substitute`` names taken from the log
    (:mod:`counterfault.abduction.decoupled`), ``"replay"`` the same with every state
    simulated, ``"auto"`` the reduced model where the plant has one and every candidate fault
    acts over the whole log, else the generic estimator.  ``fit_onsets``: candidate faults
    whose onset is estimated too (the generic estimator; the template's start the first
    guess).  ``feature_cache``: a dict the caller owns for the fits of one log (a
    diagnosis fits many hypotheses to it): the reduced model's bin features, which depend
    on the log and the problem's settings but not on the hypothesis, are computed once per
    distinct setting and kept there (keyed on everything they read).  ``warm_start``: an
    estimate of the same log (a diagnosis' healthy fit) whose parameter values start a second
    onset grid of the generic fit, or the reduced fit for up to :data:`WARM_NFEV`
    evaluations, the closed-form start values where that does not converge (the hypotheses
    of one log share most of their optimum: a healthy-like fit from the closed form spends
    about 170 evaluations in the tau_C / k_r / eta_h valley, from the healthy fit 4-11 on
    the overheating log).  ``model_forms``: where the hidden states' bands are drawn, also
    fit the reduced model's model-form alternatives (:func:`_fit_reduced`; the motor: a third
    thermal node) and mix the bands by their evidence.
    """
    if method not in METHODS:
        raise AbductionError(f"method must be one of {list(METHODS)}, got {method!r}")
    problem = Problem(
        plant,
        template,
        dict(nominal),
        dict(profiles),
        sensors,
        log,
        duration,
        t0,
        dict(tolerances or {}),
        bin_width,
        adequacy_limit,
        band_samples,
        seed,
        dt,
        max_iterations,
        tuple(fit_onsets),
        structure_limit,
        dict(protocol_offsets or {}),
        bool(model_forms),
    )
    rm = reduced_model(plant)
    if method == "reduced" and rm is None:
        raise AbductionError(
            f"plant {plant.name!r} has no reduced model for estimation (its"
            " estimation.reduced_model is not set); the generic estimator serves it"
        )
    simple = not problem.timed and not problem.fit_onsets
    if method == "reduced" or (method == "auto" and rm is not None and simple):
        return _fit_reduced(problem, rm, feature_cache, warm_start)
    from counterfault.abduction import generic

    start = None
    decouple = method != "replay"
    if decouple and problem.plant.estimation.substitute:
        from counterfault.abduction.decoupled import substitution

        # the decoupled fit is cheap from the nominal start (15 evaluations on the motor's
        # 1200 s log); the reduced model's start would cost more than it saves
        rm = None if substitution(problem).pairs else rm
    if rm is not None and simple:  # the fast path starts the generic fit near its optimum
        try:
            start = _fit_reduced(problem, rm)
        except (AbductionError, ValueError):
            start = None
    return generic.fit(problem, start=start, decouple=decouple, warm=warm_start)


def _fit_reduced(
    problem: Problem, rm: ModuleType, cache: dict | None = None, warm: Estimate | None = None
) -> Estimate:
    """Fit the plant's reduced model to the log (see the module docstring).

    Where the hidden states' bands are drawn and the reduced model declares model-form
    alternatives (``MODEL_FORMS``: name -> ({extra quantity: (prior centre, relative
    tolerance)}, description); the motor's: a third thermal node), each is fitted too, from
    this fit's values, and the bands are those of the Bayesian model average at even prior
    odds (Laplace evidences, the plain chi-square and J^T J): a hidden state the log sees only
    through the model's form (the motor's T_w, through a two-node thermal network) is then no
    surer than the forms the log cannot tell apart.  The parameters, faults, adequacy and fit
    stay this model's; ``Estimate.model_forms`` says what each alternative gave."""
    est, draws, logz = _reduced_fit(problem, rm, cache, warm)
    forms = getattr(rm, "MODEL_FORMS", None) or {}
    if not (forms and problem.model_forms and problem.band_samples > 0 and draws):
        return est
    fits = {"": (est, draws, logz)}
    report: dict[str, dict[str, Any]] = {}
    notes = list(est.notes)
    for name, (_, description) in forms.items():
        try:
            fits[name] = _reduced_fit(problem, rm, cache, est, form=name)
        except (AbductionError, ValueError, np.linalg.LinAlgError) as exc:
            notes.append(f"model form {name} ({description}) could not be fitted: {exc}")
    lz = {k: v[2] for k, v in fits.items() if math.isfinite(v[2])}
    if "" not in lz or len(lz) < 2:
        return replace(est, notes=tuple(notes))
    top = max(lz.values())
    tot = sum(math.exp(z - top) for z in lz.values())
    prob = {k: math.exp(z - top) / tot for k, z in lz.items()}
    for name, (extra, description) in forms.items():
        if name not in lz:
            continue
        ev = fits[name][0]
        report[name] = {
            "description": description,
            "probability": prob[name],
            "log_bayes_factor": float(lz[name] - lz[""]),
            "parameters": {q: (ev.parameters[q].estimate, ev.parameters[q].sd) for q in extra},
            "fit": dict(ev.fit),
            "structure": dict(ev.structure),
            "adequate": ev.adequate,
        }
        shown = ", ".join(f"{q} = {ev.parameters[q].estimate:.3g}" for q in extra)
        if prob[name] >= 0.05:
            notes.append(
                f"the hidden states' bands mix this model with {description}, {shown}, which"
                f" the log favours with probability {prob[name]:.2f} (log Bayes factor"
                f" {lz[name] - lz['']:.3g}, even prior odds): the log does not fix the form"
                " they are seen through; the parameters, faults and fit are this model's"
            )
        if not est.adequate and ev.adequate:
            notes.append(
                f"with {description}, {shown}, the reduced model would fit this log: a sign"
                " of where the plant's model falls short"
            )
    best = max(prob, key=lambda k: prob[k])
    hidden = {}
    for k, arr in est.hidden.items():
        stack, wts = [], []
        for name, p in prob.items():
            d = fits[name][1].get(k) or []
            if d:
                stack.append(np.vstack(d))
                wts.append(np.full(len(d), p / len(d)))
        with np.errstate(invalid="ignore", over="ignore"):
            lo, hi = np.percentile(
                np.vstack(stack),
                [2.5, 97.5],
                axis=0,
                method="inverted_cdf",
                weights=np.concatenate(wts),
            )
        mid = arr[1] if best == "" else fits[best][0].hidden[k][1]
        hidden[k] = np.vstack([lo, mid, hi])
    return replace(est, hidden=hidden, model_forms=report, notes=tuple(notes))


def _reduced_fit(
    problem: Problem,
    rm: ModuleType,
    cache: dict | None = None,
    warm: Estimate | None = None,
    form: str | None = None,
) -> tuple[Estimate, dict[str, list[np.ndarray]], float]:
    """One fit of the reduced model, or of its model form ``form``: the estimate, the hidden
    states' posterior draws and the Laplace log evidence (up to terms common to all forms;
    NaN where J^T J is not positive definite)."""
    plant, template, nominal = problem.plant, problem.template, problem.nominal
    profiles, sensors, log = problem.profiles, problem.sensors, problem.log
    duration, t0, tolerances = problem.duration, problem.t0, problem.tolerance_overrides
    bin_width, adequacy_limit = problem.bin_width, problem.adequacy_limit
    band_samples, seed = problem.band_samples, problem.seed
    import time

    from scipy.optimize import least_squares

    t_start = time.perf_counter()
    rm = reduced_model(plant)
    if problem.fit_onsets:
        raise AbductionError(
            f"fit_onsets {list(problem.fit_onsets)}: the reduced model cannot estimate an onset"
            " (method='generic' does)"
        )
    for f in problem.timed:
        raise AbductionError(
            f"fault {f.id}: a candidate fault with a time window ({f.start:g} s to"
            f" {f.end:g} s): the reduced model assumes each fault acts over the whole log"
            " (method='generic' estimates it)"
        )
    tol = rm.tolerances()
    for p, v in (tolerances or {}).items():
        if p not in plant.parameter_names:
            raise AbductionError(f"prior for unknown parameter {p!r}")
        tol[p] = float(v)
    # a model form's extra quantities: fitted like parameters, about their prior centres
    extra = rm.MODEL_FORMS[form][0] if form is not None else {}
    fnom = {**nominal, **{q: float(c) for q, (c, _) in extra.items()}}
    tol.update({q: float(t) for q, (_, t) in extra.items()})
    priors = {p: Prior(float(fnom[p]), t) for p, t in tol.items() if t > 0.0}
    init = dict(template.initial or {})
    if not init:
        u0 = {n: float(prof(t0)) for n, prof in profiles.items()}
        u0[plant.actuator] = 0.0
        init = {s: float(plant.initial[s](nominal, u0)) for s in plant.state_names}
    sig, quanta = _sensor_table(plant, sensors)
    # with protocol offsets (the sector gate's) every hypothesis reads the sector features, so
    # that all of one diagnosis fit the same data
    sector = bool(problem.protocol_offsets) or any(
        f.id in getattr(rm, "SECTOR_FAULTS", ()) for f in template.faults
    )
    key = (
        id(log),
        sector,
        tuple(sorted(nominal.items())),
        tuple(sorted(sig.items())),
        tuple(sorted(quanta.items())),
        duration,
        bin_width,
        t0,
        tuple(sorted(init.items())),
        tuple(sorted(profiles)),
    )
    hit = cache.get(key) if cache is not None else None
    if (
        hit is not None and hit[0] is log and all(hit[1][n] is profiles[n] for n in profiles)
    ):  # the very log and profiles (an id alone may be reused)
        F = hit[2]
    else:
        F = rm.features(
            log,
            profiles,
            nominal,
            sig,
            quanta=quanta,
            sector=sector,
            duration=duration,
            bin_width=bin_width,
            t0=t0,
            initial=init,
        )
        if cache is not None:
            cache[key] = (log, dict(profiles), F)
    if problem.protocol_offsets and hasattr(rm, "with_offsets"):
        F = rm.with_offsets(F, problem.protocol_offsets)
    cands = {f.id: f for f in template.faults}
    links = {fid: rm.LINKS[fid] for fid in cands if fid in rm.LINKS}
    linked_params = {par for par, _ in links.values()}
    # a parameter the log cannot move from its prior (the reduced model says which: the
    # motor's J without acceleration in the log) keeps its nominal value: fitted, its
    # posterior draws would only spread the analyst's worlds over the prior
    held = set(rm.held_parameters(F, nominal, tol)) if hasattr(rm, "held_parameters") else set()
    fitted = [
        p for p in (*rm.PARAMETERS, *extra) if p in linked_params or (p in priors and p not in held)
    ]
    additive = [fid for fid in rm.ADDITIVE_FAULTS if fid in cands]
    names = tuple(fitted + additive)
    start = rm.start_values(F, fnom, fitted)
    x0 = np.array(
        [math.log(start[n] / fnom[n]) for n in fitted]
        + [max(cands[f].magnitude, 1e-3) for f in additive]
    )
    x_warm = None
    if warm is not None and warm.method == "reduced":
        ws = dict(start)
        for n in fitted:
            pe = warm.parameters.get(n)
            if pe is not None and pe.estimate > 0 and math.isfinite(pe.estimate):
                ws[n] = pe.estimate
        x_warm = np.array(
            [math.log(ws[n] / fnom[n]) for n in fitted]
            + [max(cands[f].magnitude, 1e-3) for f in additive]
        )
    # prior residuals in log space (sd of the uniform prior, relative)
    prior_idx = [j for j, n in enumerate(fitted) if n in priors and n not in linked_params]
    prior_sd = np.array([priors[fitted[j]].tolerance / math.sqrt(3.0) for j in prior_idx])

    def values(x: np.ndarray) -> dict[str, float]:
        # effective values held within a factor e^6 of nominal, as resid holds them: a fit that
        # ran off along a direction the log does not determine (x unbounded) must not overflow
        v = dict(fnom)
        for n, xi in zip(names, x, strict=True):
            if n in fnom:
                v[n] = float(fnom[n] * math.exp(min(max(float(xi), -6.0), 6.0)))
            else:
                v[n] = float(xi)
        return v

    channels = tuple(rm.residuals(values(x0), F))  # rm.CHANNELS, and any the offsets add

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
    with one_blas_thread():
        sol = None
        if x_warm is not None:
            # from the warm start for a few evaluations; the closed form where that did not
            # converge (a real fault's optimum can be far from the healthy one: FMF1 at 30
            # k_r0 took 104 evaluations from the healthy fit, 8 from the closed form)
            sol = least_squares(resid, x_warm, method="trf", x_scale="jac", max_nfev=WARM_NFEV)
            if sol.status <= 0:
                sol = None
        if sol is None:
            sol = least_squares(resid, x0, method="trf", x_scale="jac")
    r = rm.residuals(values(sol.x), F)
    fit = {c: float(np.sqrt(np.mean(r[c] ** 2))) for c in channels}
    structure = {c: residual_structure(r[c]) for c in channels}
    n_data = sum(r[c].size for c in channels)
    chi2 = float(sum(np.sum(r[c] ** 2) for c in channels))
    s2 = max(1.0, chi2 / max(n_data - len(names), 1))
    Jm = sol.jac
    cov = np.linalg.pinv(structure_weighted_information(Jm, r, channels, structure)) * s2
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
    # hidden states with a 95 % band from posterior samples of the fitted quantities (all
    # drawn at once: one eigendecomposition; the draws one at a time gave the same numbers to
    # the last bit or two); none (band_samples 0, a calibration's fits): the band left open
    rng = np.random.default_rng(seed)
    map_hidden = rm.hidden(v, F)
    draws = {k: [] for k in map_hidden}
    if band_samples > 0:
        for xs in rng.multivariate_normal(sol.x, cov, size=band_samples, method="eigh"):
            hs = rm.hidden(values(xs), F)  # values() holds a wild draw within e^6 of nominal
            for k in hs:
                draws[k].append(hs[k])
    # a draw from a poorly determined fit (one the adequacy check refuses) can leave the
    # physical range and diverge: its band edges are then infinite or NaN, not a warning
    with np.errstate(invalid="ignore", over="ignore"):
        hidden = {
            k: np.vstack(
                [
                    np.percentile(draws[k], 2.5, axis=0) if draws[k] else np.nan * map_hidden[k],
                    map_hidden[k],
                    np.percentile(draws[k], 97.5, axis=0) if draws[k] else np.nan * map_hidden[k],
                ]
            )
            for k in map_hidden
        }
    notes = []
    if {"FMF1", "FMF2"} & set(cands):
        note = rm.single_speed_note(F)
        if note:
            notes.append(note)
    information = Jm.T @ Jm
    prior_chi2 = float(np.sum((sol.x[prior_idx] / prior_sd) ** 2)) if prior_idx else 0.0
    # Laplace: log p(log | form) = -chi2/2 - prior_chi2/2 - logdet(J^T J)/2 + k/2 log(2 pi)
    # - sum over the prior-carrying coordinates of log(sqrt(2 pi) sd); the flat directions
    # (faults, linked parameters) are common to every form and left out
    sign, logdet = np.linalg.slogdet(information)
    logz = (
        -0.5 * (chi2 + prior_chi2)
        - 0.5 * logdet
        + 0.5 * len(names) * math.log(2.0 * math.pi)
        - float(np.sum(np.log(math.sqrt(2.0 * math.pi) * prior_sd)))
        if sign > 0 and chi2 < 1e20
        else math.nan
    )
    est = Estimate(
        plant=plant,
        names=names,
        x=sol.x,
        cov=cov,
        nominal=fnom,
        priors=priors,
        parameters=parameters,
        faults=faults,
        fit=fit,
        adequacy_limit=adequacy_limit,
        structure=structure,
        structure_limit=problem.structure_limit,
        hidden_t=F.t,
        hidden=hidden,
        template=template,
        series=rm.predict(v, F),
        notes=tuple(notes),
        seconds=time.perf_counter() - t_start,
        nfev=int(sol.nfev),
        bin_width=bin_width,
        _links=links,
        chi2=chi2,
        prior_chi2=prior_chi2,
        n_data=int(n_data),
        information=information,
        patterns=_patterns(rm, v, F),
    )
    return est, draws, logz


def _patterns(rm: ModuleType, v: Mapping[str, float], F: Any) -> dict[str, np.ndarray]:
    gp = getattr(rm, "gate_pattern", None)
    g = None if gp is None else gp(v, F)
    return {} if g is None else {"gate": g}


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
    common = dict(
        duration=case.options.duration, t0=case.options.t0, seed=case.seed, dt=case.options.dt
    )
    common.update(kw)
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
