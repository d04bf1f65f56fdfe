"""Abduction: estimate the factual plant, its hidden states and its fault sizes from a log.

The three steps of a counterfactual (DoWhy gcm's abduction -> action -> prediction) with a
measured log in place of the simulated factual state:

1. **abduction** (this module chooses the estimator, :func:`abduce_problem`; a plant without
   a reduced model goes to the generic one, :mod:`counterfault.abduction.generic`): here a
   MAP output-error fit of the plant's *reduced model* (bin means; for the motor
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

A fault that begins inside the log (a window, or an onset to estimate) is a change, not a
value: the bins before its onset determine the healthy value (fitted with its prior), those
after it the effective one, so its size is data-determined wherever the log shows the step;
its onset is estimated by a scan (the generalised likelihood ratio of a change at each bin)
refined by the fit, with an sd (the fit's within its bin, or the scan's profile where that
is wider than a bin).  A fault from the start remains a healthy value the prior calls
unlikely.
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
    ONSET,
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
    simulated, ``"auto"`` the reduced model where the plant has one, else the generic
    estimator.  A candidate fault with a window inside the log acts there only (the reduced
    model: on the bins after its onset, its share of the onset's bin).  ``fit_onsets``:
    candidate faults whose onset is estimated too (the reduced model: from a scan of the
    log, see :func:`_scan_onset`; the generic estimator: from a grid, the template's start
    the first guess).  ``feature_cache``: a dict the caller owns for the fits of one log (a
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
    if method == "reduced" or (method == "auto" and rm is not None):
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
    additive = [fid for fid in rm.ADDITIVE_FAULTS if fid in cands]
    # a fault with a window inside the log, or an onset to estimate, acts on the bins after
    # its onset only (share_after): a linked one as healthy value (fitted, with its prior)
    # plus sign x magnitude, an additive one as magnitude; faults the reduced model does not
    # see (UNSEEN) keep the scenario's magnitude and window
    t_end = t0 + duration
    timed = {
        fid: f
        for fid, f in cands.items()
        if (fid in rm.LINKS or fid in additive)
        and (f.start > t0 or f.end < t_end or fid in problem.fit_onsets)
    }
    onset_ids = [fid for fid in timed if fid in problem.fit_onsets]
    links = {fid: rm.LINKS[fid] for fid in cands if fid in rm.LINKS and fid not in timed}
    tlinks = {fid: rm.LINKS[fid] for fid in timed if fid in rm.LINKS}
    linked_params = {par for par, _ in links.values()}
    # a parameter the log cannot move from its prior (the reduced model says which: the
    # motor's J without acceleration in the log) keeps its nominal value: fitted, its
    # posterior draws would only spread the analyst's worlds over the prior
    held = set(rm.held_parameters(F, nominal, tol)) if hasattr(rm, "held_parameters") else set()
    timed_params = {par for par, _ in tlinks.values()}  # healthy values the log before fixes
    held -= timed_params
    fitted = [
        p
        for p in (*rm.PARAMETERS, *extra)
        if p in linked_params or p in timed_params or (p in priors and p not in held)
    ]
    # what a timed fault moves besides its modelled effect (the reduced model says: the
    # motor's sector drop aliases into the bin means), fitted from 0 with a normal prior
    extra_of = rm.timed_extra(F) if hasattr(rm, "timed_extra") else {}
    extra_sd = {q: float(sd) for fid in timed for q, sd in extra_of.get(fid, {}).items()}
    timed_extra = list(extra_sd)
    names = tuple(
        fitted + additive + list(tlinks) + [ONSET + fid for fid in onset_ids] + timed_extra
    )
    start = rm.start_values(F, fnom, fitted)

    def magnitudes() -> list[float]:
        return [max(cands[f].magnitude, 1e-3) for f in additive] + [
            float(cands[f].magnitude) for f in tlinks
        ]

    onset0 = [float(min(max(cands[f].start, t0), cands[f].end)) for f in onset_ids]
    extra0 = [0.0] * len(timed_extra)
    x0 = np.array([math.log(start[n] / fnom[n]) for n in fitted] + magnitudes() + onset0 + extra0)
    x_warm = None
    if warm is not None and warm.method == "reduced":
        ws = dict(start)
        for n in fitted:
            pe = warm.parameters.get(n)
            if pe is not None and pe.estimate > 0 and math.isfinite(pe.estimate):
                ws[n] = pe.estimate
        x_warm = np.array(
            [math.log(ws[n] / fnom[n]) for n in fitted] + magnitudes() + onset0 + extra0
        )
    # prior residuals in log space (sd of the uniform prior, relative)
    prior_idx = [j for j, n in enumerate(fitted) if n in priors and n not in linked_params]
    prior_sd = np.array(
        [priors[fitted[j]].tolerance / math.sqrt(3.0) for j in prior_idx]
        + [extra_sd[q] for q in timed_extra]
    )
    prior_idx += [names.index(q) for q in timed_extra]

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

    def onset_of(v: Mapping[str, float], fid: str) -> float:
        # inside the log and before the fault's end (an onset the fit ran past the log's
        # end with a fault the log does not show was reported at 2e8 s)
        f = timed[fid]
        return min(max(v.get(ONSET + fid, f.start), t0), f.end, t_end)

    def model(x: np.ndarray) -> dict[str, Any]:
        # the values the reduced model reads: a timed fault's parameter or size per bin
        v: dict[str, Any] = values(x)
        for fid, f in timed.items():
            s = share_after(F.t, F.B, onset_of(v, fid), f.end)
            if fid in tlinks:
                # held within e^6 of nominal, as values() holds the whole-log effective
                # values (a runaway size must not overflow the thermal network)
                par, sign = tlinks[fid]
                lo, hi = fnom[par] * math.exp(-6.0), fnom[par] * math.exp(6.0)
                v[par] = np.clip(v[par] + sign * v[fid] * s, min(lo, hi), max(lo, hi))
            else:
                v[fid] = v[fid] * s
        return v

    r_start = rm.residuals(model(x0), F)
    channels = tuple(r_start)  # rm.CHANNELS, and any the offsets add
    # the rows of each channel's residuals, and the priors' (the onset scan's blocks)
    blocks = [0, *np.cumsum([r_start[c].size for c in channels]).tolist()]
    blocks.append(blocks[-1] + len(prior_idx))

    def resid(x: np.ndarray) -> np.ndarray:
        # a trial step far out (a log the model cannot explain) must not overflow: effective
        # values are held within a factor e^6 of nominal, non-finite residuals made large
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            xc = x.copy()
            xc[: len(fitted)] = np.clip(xc[: len(fitted)], -6.0, 6.0)
            r = rm.residuals(model(xc), F)
            out = np.concatenate([r[c] for c in channels] + [x[prior_idx] / prior_sd])
        return np.where(np.isfinite(out), np.clip(out, -1e12, 1e12), 1e12)

    # the coordinates a scan makes the fault's signature orthogonal to (not the faults)
    scan_free = [j for j, n in enumerate(names) if n not in timed and not n.startswith(ONSET)]

    def scan(fid: str, base: np.ndarray, window: tuple[float, float] | None = None) -> tuple:
        return _scan_onset(
            resid,
            base,
            names.index(fid),
            names.index(ONSET + fid),
            scan_free,
            blocks,
            F.t,
            F.B,
            t0,
            timed[fid].end,
            plant.fault(fid).sign != "any",
            _guess_size(cands[fid], fnom, tlinks.get(fid)),
            window=window,
        )

    # each estimated onset starts where a scan of the log puts it (the fault's size profiled
    # at every onset of a grid, the other faults absent); its profile gives the onset's spread
    profile_sd: dict[str, float] = {}
    if onset_ids:
        mag_j = {fid: names.index(fid) for fid in timed}
        own_warm = x_warm is None
        if own_warm:
            # the scan needs a fit without the timed faults (about the closed-form start,
            # chi-square 1e7-1e8 on 300 s logs, a motor-constant step came out at 0 s and
            # ten times its size): fitted first for WARM_NFEV evaluations (uncapped it took
            # 880 iterations in the friction / heat valley of a 1200 s log), it starts the
            # fit too
            x_warm = _without_faults(resid, x0, [mag_j[f] for f in timed], names)
        base = x_warm.copy()
        base[[mag_j[f] for f in timed]] = 0.0
        for fid in onset_ids:
            jo = names.index(ONSET + fid)
            # the scan depends on the log's features, the fitted parameters' values and the
            # fault, not on the hypothesis' other faults (absent in its base): kept in the
            # log's cache, a double-fault hypothesis reuses its singles' scans
            untimed = [n for n in additive if n not in timed]
            skey = (
                "onset-scan",
                sector,
                F.goff is not None,
                form,
                fid,
                tuple(fitted),
                base[: len(fitted)].tobytes(),
                tuple(float(base[names.index(n)]) for n in untimed),
            )
            hit = cache.get(skey) if cache is not None else None
            if hit is None:
                hit = scan(fid, base)
                if cache is not None:
                    cache[skey] = hit
            t_best, m_best, profile_sd[fid] = hit
            for xs in (x0, x_warm):
                if xs is not None:
                    xs[jo], xs[mag_j[fid]] = t_best, m_best

    def from_start(x: np.ndarray) -> list[np.ndarray]:
        out = []
        vs = values(x)
        for fid in onset_ids:
            if fid not in tlinks:
                continue
            par, sign = tlinks[fid]
            jp = names.index(par)
            if not (jp in prior_idx and abs(x[jp]) > prior_sd[prior_idx.index(jp)]):
                continue
            xs = x.copy()
            xs[jp] = math.log(nominal[par] / fnom[par])
            xs[names.index(fid)] = (vs[par] - nominal[par]) / sign
            xs[names.index(ONSET + fid)] = t0
            out.append(xs)
        return out

    jac: Any = "2-point"  # scipy's forward differences
    onset_cols = {names.index(ONSET + f) for f in onset_ids}
    if onset_cols:

        def jac(x: np.ndarray) -> np.ndarray:
            # scipy's forward differences, but central ones of ONSET_STEP bins for an onset:
            # a bin's share is linear in the onset inside the bin and flat beyond, so a
            # one-sided difference at a bin edge sees one side only (the fit stopped there)
            r0 = resid(x)
            out = np.empty((r0.size, x.size))
            for j in range(x.size):
                xp = x.copy()
                if j in onset_cols:
                    h = ONSET_STEP * F.B
                    xm = x.copy()
                    xp[j] += h
                    xm[j] -= h
                    out[:, j] = (resid(xp) - resid(xm)) / (2.0 * h)
                else:
                    xp[j] += _EPS_STEP * max(1.0, abs(float(x[j])))
                    out[:, j] = (resid(xp) - r0) / (xp[j] - x[j])
            return out

    # unbounded: trf with bounds stalls in the tau_C / k_r / eta_h valley (measured); an
    # additive fault estimated below zero is reported as 0 and inactive
    with one_blas_thread():
        if not onset_ids:
            sol = None
            if x_warm is not None:
                # from the warm start for a few evaluations; the closed form where that did
                # not converge (a real fault's optimum can be far from the healthy one: FMF1
                # at 30 k_r0 took 104 evaluations from the healthy fit, 8 from the closed form)
                sol = least_squares(resid, x_warm, method="trf", x_scale="jac", max_nfev=WARM_NFEV)
                if sol.status <= 0:
                    sol = None
            if sol is None:
                sol = least_squares(resid, x0, method="trf", x_scale="jac")
        else:
            sol = _fit_with_onsets(
                resid,
                jac,
                x0,
                x_warm,
                own_warm,
                len(fitted),
                names,
                onset_ids,
                scan,
                F.B,
                # a fault from the start beyond its healthy value's prior shows no change in
                # the log, only an effective value the prior calls unlikely: the scan sees
                # just the prior's relief (a few chi-square, below what noise gives at some
                # onset), and the fit puts the fault at a noise onset with its size in the
                # healthy value; where that value sits beyond a prior sd, the fault from the
                # start (healthy value at the prior's centre) is fitted too
                from_start,
            )
        for fid in onset_ids if band_samples > 0 else ():
            # the onset's spread: the scan again, about the fit (the fault absent, the rest
            # at its values), over the whole log (not for a fit whose bands are left open,
            # a calibration's: it reads the chi-square only; the first scan's profile
            # stands there: 13 % of a calibration's fitting time, profiled)
            base = sol.x.copy()
            base[names.index(fid)] = 0.0
            profile_sd[fid] = scan(fid, base)[2]
    r = rm.residuals(model(sol.x), F)
    fit = {c: float(np.sqrt(np.mean(r[c] ** 2))) for c in channels}
    structure = {c: residual_structure(r[c]) for c in channels}
    n_data = sum(r[c].size for c in channels)
    chi2 = float(sum(np.sum(r[c] ** 2) for c in channels))
    if not math.isfinite(chi2):  # a fit that left the physical range (said by diagnose)
        chi2 = 1e300
    s2 = max(1.0, chi2 / max(n_data - len(names), 1))
    Jm = sol.jac
    cov = np.linalg.pinv(structure_weighted_information(Jm, r, channels, structure)) * s2
    cov = 0.5 * (cov + cov.T)  # symmetric (sampled by eigendecomposition: PSD suffices)
    sd_x = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    v = values(sol.x)
    vm = model(sol.x)  # per bin where a fault is timed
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
        elif fid in timed:
            j = names.index(fid)
            raw = v[fid]
            sd = float(sd_x[j])
            onset = onset_sd = None
            if fid in onset_ids:
                # the local sd within the onset's bin, or the scan's profile where the log
                # leaves it spread over more than a bin (a small fault; the profile over
                # bin centres cannot resolve less)
                onset = onset_of(v, fid)
                onset_sd = float(sd_x[names.index(ONSET + fid)])
                if profile_sd[fid] > F.B:
                    onset_sd = max(onset_sd, profile_sd[fid])
                # inside the start-up bins the electromechanical residuals leave out only
                # the heat sees the onset: anywhere in them (a fault from the start came out
                # at 0.13 +- 0.0002 s)
                use = getattr(F, "use", None)
                if use is not None and np.any(use):
                    t_use = float(F.t[int(np.argmax(use))])
                    if onset < t_use:
                        onset_sd = max(onset_sd, (t_use - t0) / math.sqrt(12.0))
            if fid in tlinks:
                par, sign = tlinks[fid]
                healthy = v[par]
                eff = healthy + sign * raw
                # the healthy value is the parameter before the onset: the log's bins before
                # it determine it, or (a fault from the start) its prior does
                sd_h = parameters[par].sd
                by = "prior" if sd_h > max(abs(raw), abs(f.magnitude)) / 3.0 else "data"
            else:
                par, healthy, eff, by = None, 0.0, max(raw, 0.0), "data"
            active = not (by == "data" and abs(raw) < 2.0 * sd)
            if plant.fault(fid).sign != "any" and raw <= 0.0:
                active = False
            mag = max(raw, 0.0)
            faults[fid] = FaultEstimate(
                fid, eff, healthy, mag, sd, by, active, par, onset, onset_sd
            )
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
    map_hidden = rm.hidden(vm, F)
    draws = {k: [] for k in map_hidden}
    if band_samples > 0:
        for xs in rng.multivariate_normal(sol.x, cov, size=band_samples, method="eigh"):
            hs = rm.hidden(model(xs), F)  # values() holds a wild draw within e^6 of nominal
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
    unseen = [f for f in problem.fit_onsets if f not in timed]
    if unseen:
        notes.append(
            f"{', '.join(unseen)}: the reduced model does not see these faults in bin means, so"
            " their onsets are not estimated (their magnitudes and windows are the scenario's;"
            " method='generic' estimates them)"
        )
    if {"FMF1", "FMF2"} & set(cands):
        note = rm.single_speed_note(F)
        if note:
            notes.append(note)
    information = Jm.T @ Jm
    # the evidence's Occam factor over the coordinates every form shares the meaning of;
    # an estimated onset is left out (its column is zero where it sits in unused bins)
    kept = [j for j, n in enumerate(names) if not n.startswith(ONSET)]
    prior_chi2 = float(np.sum((sol.x[prior_idx] / prior_sd) ** 2)) if prior_idx else 0.0
    # Laplace: log p(log | form) = -chi2/2 - prior_chi2/2 - logdet(J^T J)/2 + k/2 log(2 pi)
    # - sum over the prior-carrying coordinates of log(sqrt(2 pi) sd); the flat directions
    # (faults, linked parameters) are common to every form and left out
    sign, logdet = np.linalg.slogdet(information[np.ix_(kept, kept)])
    logz = (
        -0.5 * (chi2 + prior_chi2)
        - 0.5 * logdet
        + 0.5 * len(kept) * math.log(2.0 * math.pi)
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
        series=rm.predict(vm, F),
        notes=tuple(notes),
        seconds=time.perf_counter() - t_start,
        nfev=int(sol.nfev),
        bin_width=bin_width,
        _links=links,
        chi2=chi2,
        prior_chi2=prior_chi2,
        n_data=int(n_data),
        information=information,
        patterns=_patterns(rm, vm, F),
    )
    return est, draws, logz


def share_after(t: np.ndarray, B: float, start: float, end: float) -> np.ndarray:
    """The share of each bin ``[t, t + B)`` that lies inside a fault's window [start, end)
    (continuous in both: an onset estimated inside a bin moves that bin's share)."""
    return np.clip((np.minimum(t + B, end) - np.maximum(t, start)) / B, 0.0, 1.0)


#: an onset's central-difference step [bins]; bins either side the fit's onset is scanned
#: again over, and how often (ONSET_POLISH)
ONSET_STEP = 0.05
POLISH_BINS = 12
ONSET_POLISH = 2
#: evaluations of the last fit, onsets free (central differences in them)
ONSET_NFEV = 20
_EPS_STEP = float(np.finfo(float).eps) ** 0.5

#: onsets tried by a first, coarse pass of the onset scan (the second tries every bin
#: between the coarse best's neighbours)
ONSET_SCAN = 48


def _fit_with_onsets(
    resid: Any,
    jac: Any,
    x0: np.ndarray,
    x_warm: np.ndarray,
    own_warm: bool,
    n_log: int,
    names: tuple[str, ...],
    onset_ids: Sequence[str],
    scan: Any,
    B: float,
    from_start: Any,
) -> Any:
    """The least-squares fit of a reduced model with estimated onsets: first with the onsets
    held where the scan put them (a fit that also moves them takes ~60 iterations where a
    fault is absent: its onset then follows the noise over bin edges), polished by a local
    rescan of each onset (:data:`POLISH_BINS` about the fit; fitted again where an onset
    moves by more than half a bin; without a warm start the first rescan covers the whole
    log), the faults from the start tried (``from_start``: the
    starts, or none); last, all coordinates together for :data:`ONSET_NFEV` evaluations from
    the best (the onsets inside their bins, and the Jacobian the covariance needs)."""
    from scipy.optimize import least_squares

    jo = {fid: names.index(ONSET + fid) for fid in onset_ids}
    free = [j for j in range(len(names)) if j not in jo.values()]

    def solve(xs: np.ndarray, nfev: int | None = None) -> tuple[np.ndarray, float, int]:
        def r(z: np.ndarray) -> np.ndarray:
            x = xs.copy()
            x[free] = z
            return resid(x)

        sol = least_squares(r, xs[free], method="trf", x_scale="jac", max_nfev=nfev)
        x = xs.copy()
        x[free] = sol.x
        return x, float(sol.cost), int(sol.status)

    # from the warm start for a few evaluations (as without onsets: a caller's, or this
    # fit's own fault-free one), and where that did not converge from the closed form too
    # (the own start, itself stopped after WARM_NFEV evaluations, can sit where the e^6
    # clip leaves a parameter flat, of the first ``n_log`` coordinates: then not used):
    # the better of the two
    status = 0
    if not (own_warm and np.any(np.abs(x_warm[:n_log]) > 5.5)):  # not at the clip
        x, cost, status = solve(x_warm, WARM_NFEV)
    if status <= 0:
        x1, c1, _ = solve(x0)
        if status == 0 or not c1 >= cost:
            x, cost = x1, c1
    for k in range(ONSET_POLISH):
        # the scan's linearisation about the fit without the faults can be a few bins off
        # (a viscous-friction step 20x the healthy value: 97 s for 90 s), or anywhere where
        # it was the closed-form start's (a motor-constant step put at 0 s): scanned again
        # about this fit, over the whole log first, then the neighbourhood
        x1 = x.copy()
        moved = False
        for fid in onset_ids:
            jm = names.index(fid)
            base = x1.copy()
            base[jm] = 0.0
            here = float(x1[jo[fid]])
            near = (here - POLISH_BINS * B, here + POLISH_BINS * B)
            t_best, m_best, _ = scan(fid, base, None if k == 0 and own_warm else near)
            if abs(t_best - here) > 0.5 * B:
                x1[jo[fid]], x1[jm], moved = t_best, m_best, True
        if not moved:
            break
        x1, c1, _ = solve(x1, WARM_NFEV)
        if not c1 < cost:
            break
        x, cost = x1, c1
    for xs in from_start(x):
        x1, c1, _ = solve(xs, WARM_NFEV)
        if c1 < cost:
            x, cost = x1, c1
    return least_squares(resid, x, method="trf", x_scale="jac", jac=jac, max_nfev=ONSET_NFEV)


def _without_faults(resid: Any, x0: np.ndarray, faults: list[int], names: tuple) -> np.ndarray:
    """``x0`` with the timed faults' sizes at 0 and everything else but the onsets fitted."""
    from scipy.optimize import least_squares

    free = [j for j, n in enumerate(names) if j not in faults and not n.startswith(ONSET)]
    x = x0.copy()
    x[faults] = 0.0

    def r(z: np.ndarray) -> np.ndarray:
        xs = x.copy()
        xs[free] = z
        return resid(xs)

    with one_blas_thread():
        # a start for the onset scan, not an estimate: the log's faults bend this fit into
        # the friction / heat valley, where trf took 880 iterations on a 1200 s log
        sol = least_squares(r, x0[free], method="trf", x_scale="jac", max_nfev=WARM_NFEV)
    x[free] = sol.x
    return x


def _guess_size(f: Any, nominal: Mapping[str, float], link: tuple[str, float] | None) -> float:
    """The size the onset scan probes a fault with: the scenario's guess, else a twentieth
    of the parameter it shifts (any size serves: the scan is linear in it)."""
    if f.magnitude != 0.0 and math.isfinite(f.magnitude):
        return abs(float(f.magnitude))
    return 0.05 * abs(nominal[link[0]]) if link is not None else 1e-3


def _scan_onset(
    resid: Any,
    base: np.ndarray,
    jm: int,
    jo: int,
    free: Sequence[int],
    blocks: Sequence[int],
    t: np.ndarray,
    B: float,
    t0: float,
    t_end: float,
    positive: bool,
    delta: float,
    window: tuple[float, float] | None = None,
) -> tuple[float, float, float]:
    """Where a fault's onset is most likely, the rest of the fit linearised about ``base``
    (its faults absent): at each onset tried, the fault's signature g = d(residuals)/d(size)
    (a difference of ``delta``), made orthogonal to what the ``free`` coordinates can take
    (their Jacobian at ``base``: a healthy value that absorbed part of a late fault, or the
    prior of one a fault from the start moves), and the drop of the chi-square its best size
    gives, (r.g)^2 / g.g, summed over the residual blocks (rows ``blocks[i]`` to
    ``blocks[i + 1]``: each channel, the priors), each with a size of its own: the
    generalised likelihood ratio of a change at that time (a sign-restricted fault only
    where the size comes out positive; the size returned: the block's that drops most).
    Returns the best onset [s], its size, and the sd of the onset under the profile
    exp(drop / 2) (a flat profile: a small fault whose onset the log hardly fixes).
    ``window``: every bin inside it is tried (no coarse pass)."""
    r0 = resid(base)
    cols = []
    for j in free:
        h = 1e-6 * max(1.0, abs(float(base[j])))
        x = base.copy()
        x[j] += h
        cols.append((resid(x) - r0) / h)
    Q = np.linalg.qr(np.column_stack(cols))[0] if cols else np.zeros((r0.size, 0))
    r_perp = r0 - Q @ (Q.T @ r0)
    tried: dict[float, tuple[float, float]] = {}

    def drop(ts: float) -> tuple[float, float]:
        if ts not in tried:
            x = base.copy()
            x[jm], x[jo] = delta, ts
            g = (resid(x) - r0) / delta
            g = g - Q @ (Q.T @ g)
            # per residual block (channel, and the priors): a channel that the healthy fit
            # bent its parameters to follow (a housing temperature, 30x more sensitive than
            # the current to a viscous-friction step) must not outweigh the one that shows
            # the change (the current's step)
            total, top, m_top = 0.0, 0.0, 0.0
            for lo_, hi_ in zip(blocks[:-1], blocks[1:], strict=True):
                gg = float(g[lo_:hi_] @ g[lo_:hi_])
                rg = float(r_perp[lo_:hi_] @ g[lo_:hi_])
                m = -rg / gg if gg > 0.0 and math.isfinite(gg) else 0.0
                if gg > 0.0 and math.isfinite(m) and (m > 0.0 or not positive):
                    d = rg * rg / gg
                    total += d
                    if d > top:
                        top, m_top = d, m
            tried[ts] = (total, m_top)
        return tried[ts]

    mid = t + 0.5 * B
    cand = np.concatenate([[t0], mid[(mid > t0) & (mid < t_end)]])
    if window is not None:
        cand = cand[(cand >= window[0]) & (cand <= window[1])]
        if cand.size == 0:
            return float(window[0]), 0.0, 0.0
    step = 1 if window is not None else max(1, int(math.ceil(cand.size / ONSET_SCAN)))
    coarse = cand[::step]
    best = int(np.argmax([drop(float(ts))[0] for ts in coarse]))
    lo = coarse[max(best - 1, 0)]
    hi = coarse[min(best + 1, coarse.size - 1)]
    fine = cand[(cand >= lo) & (cand <= hi)]
    for ts in fine:
        drop(float(ts))
    # the best onset inside its bins: the drop is smooth between bin edges (a step of
    # 2600 sd per bin placed half a bin off leaves one bin 1300 sd out, which bends the fit)
    ts_all = np.array(sorted(tried))
    d = np.array([tried[float(ts)][0] for ts in ts_all])
    j = int(np.argmax(d))
    from scipy.optimize import minimize_scalar

    lo_r, hi_r = max(t0, float(ts_all[j]) - B), min(t_end, float(ts_all[j]) + B)
    if hi_r > lo_r:
        ref = minimize_scalar(
            lambda ts: -drop(float(ts))[0],
            bounds=(lo_r, hi_r),
            method="bounded",
            options={"xatol": 1e-3 * B},
        )
        t_ref = float(ref.x)
        if drop(t_ref)[0] > d[j]:
            return t_ref, tried[t_ref][1], _profile_sd(tried, lo, hi, step, d[j])
    t_best = float(ts_all[j])
    return t_best, float(tried[t_best][1]), _profile_sd(tried, lo, hi, step, d[j])


def _profile_sd(tried: Mapping[float, tuple[float, float]], lo, hi, step, top) -> float:
    """The sd of the onset under exp(drop / 2) over the grid tried (each onset standing for
    the bins around it it was the only one tried for)."""
    ts_all = np.array(sorted(tried))
    d = np.array([tried[float(ts)][0] for ts in ts_all])
    inside = (ts_all >= lo) & (ts_all <= hi)
    weight = np.where(inside, 1.0, float(step)) * np.exp(0.5 * (d - max(top, d.max())))
    mean = float(np.sum(weight * ts_all) / np.sum(weight))
    return float(math.sqrt(np.sum(weight * (ts_all - mean) ** 2) / np.sum(weight)))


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
