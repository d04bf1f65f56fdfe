"""Scoring harness for ``counterfault diagnose`` (issue 18, item 5): seeded simulated truth.

    python benchmarks/diagnose.py --quick [--json]
    python benchmarks/diagnose.py [--healthy 102] [--per-fault 15] [--doubles 80] [--oom 10]
        [--three-tank 10] [--duration 300] [--seed 0] [--calibration-logs 20] [--json]

What is simulated (every log with its own noise seed, the paper's sensor noise, recorded at
1 kHz; only the measured channels reach the diagnosis):

* **healthy** logs, the uncertain parameters drawn uniformly within the estimator's prior
  (nominal +- 25 %, the reduced model's ``DEFAULT_TOLERANCE``), spread over three operating
  profiles of the motor: ``load_steps`` (the overheating protocol: 2000 rpm, load 120 ->
  177 mNm at half time), ``constant`` (2000 rpm, 120 mNm throughout) and ``reversing`` (the
  angle reference a sine, 2000 rpm peak speed, reversing every 30 s, 120 mNm). No constant of
  the diagnosis was set by looking at the reversing profile: its detection threshold comes from
  its own simulated healthy logs by the unchanged calibration method, like every protocol's;
* **single** faults (``--per-fault`` per estimable fault, on ``load_steps``), sizes log-uniform
  between 1 and 10 times the fault's minimum detectable size from
  :mod:`counterfault.diagnosis.quantitative` for that protocol and the logs' 1 kHz rate
  (``--sizes estimator``: 1-10 times the larger of that and the estimator's own MDS,
  sqrt(lambda) times the sd of the fault's size in a single-fault fit to a nominal healthy
  log); FEF1 and FEF4 at most :data:`CAPS` of their parameter (the engine's and the plant's
  range), FEF4's cap below its MDS: those logs are scored apart, the targets count the logs
  with every fault at 1x its MDS or more;
* **double** faults (``--doubles``, random pairs, sizes as above);
* **three-tank** logs (the generic estimator, onsets estimated; one healthy log, the rest single
  faults with a random onset in the middle half of the log, sizes 1-10 x MDS);
* **out-of-model** logs (``--oom`` of each kind, on ``load_steps``, healthy parameters drawn):
  a 3 % current-sensor gain error; the load step 5 s later than declared; a brush drop growing
  with the current (0.04 V/A); a third thermal node between winding and housing (R_wh split in
  halves, a middle capacity of C_w / 2); a torque constant falling 0.12 %/K with T_w. The last
  three are test-only variants of the motor's plant file, declared here (never in ``src/``);
  the diagnosis always sees the declared motor.

Metrics (JSON summary and a table; the targets' on the logs at >= 1x the MDS, ``*_all_sizes``
on every log): false-alarm rate (per profile), detection rate against size / MDS, the mean
posterior of the true set (all, and where the set is isolable: structurally
and quantitatively distinguishable from every other candidate), exact-set accuracy (single,
double), per-fault sensitivity and precision, the confusion matrix of single faults, calibration
of the marginals P(fault active) (Brier score, expected calibration error with 10 bins,
coverage of the 90 % credible set of hypotheses), size errors (under the true hypothesis:
relative error and z = error / sd), onset errors (three-tank), out-of-model answers ("not
explained", or the true T_w inside the most probable hypothesis' 95 % band in >= 95 % of the
bins), wall time; and every confused pair checked against the isolability analysis.

The logs are shorter than the 1200 s protocol by default (``--duration 300``) so that a full run
takes about 12 minutes on 2 cores; ``--quick`` runs a few logs of each kind in minutes.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import platform
import subprocess
import sys
import time
from dataclasses import replace
from typing import Any

import numpy as np

RATE = 1000.0
#: logs whose simulation failed (a world out of the engine's range), reported
SKIPPED: list[dict] = []
#: the out-of-model kinds
OOM = ("gain_i", "late_load", "brush_current", "third_node", "k_temp")
BRUSH_V_PER_A = 0.04
K_PER_K = 0.0012


# -- protocols and plants -----------------------------------------------------------------------


def _scenarios(duration: float) -> dict[str, Any]:
    from counterfault.io.scenario import load_scenario, parse_scenario

    base = load_scenario("overheating").model_dump(mode="json")
    base.update(duration=duration, faults=[], robustness=None, name="bench")
    base["analysis"]["removals"] = "each_candidate"
    out = {}
    d = json.loads(json.dumps(base))
    d["load"] = {"kind": "step", "time": duration / 2, "before": 0.12, "after": 0.177}
    out["load_steps"] = parse_scenario(d)
    d = json.loads(json.dumps(base))
    d["load"] = {"kind": "constant", "value": 0.12}
    out["constant"] = parse_scenario(d)
    d = json.loads(json.dumps(base))
    w = 2000 * 2 * math.pi / 60  # peak speed [rad/s]
    f = 1.0 / 60.0  # a full cycle per minute: the speed reverses every 30 s
    d["reference"] = {"kind": "sine", "amplitude": w / (2 * math.pi * f), "frequency": f}
    d["load"] = {"kind": "constant", "value": 0.12}
    out["reversing"] = parse_scenario(d)
    return out


def _late_load(sc: Any, delay: float = 5.0) -> Any:
    return sc.model_copy(update={"load": sc.load.model_copy(update={"time": sc.load.time + delay})})


def _variant_plant(kind: str) -> tuple[Any, dict[str, float]]:
    """A test-only variant of the motor (its plant file, edited) and its extra parameters."""
    import tomllib

    from counterfault.io.builtin import builtin_plant_file
    from counterfault.io.plantfile import plant_from_data

    data = tomllib.loads(builtin_plant_file("dc_motor").read_text())
    data["name"] = f"dc_motor_{kind}"
    extra: dict[str, float] = {}
    P, S, A = data["parameters"], data["states"], data["algebraics"]
    if kind == "brush_current":
        P["bd_c"] = {"default": BRUSH_V_PER_A, "unit": "V/A", "doc": "brush drop per ampere"}
        A["u_drop"]["expr"] = "FEF2 + FEF3 * g_c + bd_c * abs(i_a)"
        extra["bd_c"] = BRUSH_V_PER_A
    elif kind == "third_node":
        p0 = data["parameters"]
        P["C_m"] = {"default": p0["C_w"]["default"] / 2, "unit": "J/K", "doc": "middle node"}
        S["T_m"] = {
            "unit": "K",
            "doc": "a node between winding and housing",
            "derivative": "((T_w - T_m) / (R_wh / 2) - (T_m - T_h) / (R_wh / 2)) / C_m",
            "initial": "T_a",
        }
        S["T_w"]["derivative"] = "(P_cu - (T_w - T_m) / (R_wh / 2)) / C_w"
        S["T_h"]["derivative"] = "(P_h + (T_m - T_h) / (R_wh / 2) - (T_h - T_a) / R_ha) / C_h"
        for probe in data.get("stiff_probes", []):
            probe["T_m"] = probe["T_w"]
        extra["C_m"] = p0["C_w"]["default"] / 2
    elif kind == "k_temp":
        P["beta_k"] = {"default": K_PER_K, "unit": "1/K", "doc": "torque constant drift"}
        A["k_m"]["expr"] = "(k - FEF4) * (1 - beta_k * (T_w - T_ref))"
        extra["beta_k"] = K_PER_K
    else:
        raise ValueError(kind)
    return plant_from_data(data, f"<benchmark variant {kind}>"), extra


# -- simulation -------------------------------------------------------------------------------


def _tolerances(case: Any) -> dict[str, float]:
    from counterfault.abduction.estimate import reduced_model

    rm = reduced_model(case.plant)
    if rm is not None:
        return rm.tolerances()
    return dict(case.plant.estimation.tolerances(case.plant))


def _draw_params(case: Any, rng: np.random.Generator) -> dict[str, float]:
    from counterfault.abduction.problem import Prior

    p = dict(case.factual.parameters)
    for name, t in sorted(_tolerances(case).items()):
        if t > 0 and name in p:
            p[name] = Prior(float(case.nominal.get(name, p[name])), t).draw(rng)
    return p


def _bin_truth(t: np.ndarray, x: np.ndarray, duration: float, B: float = 1.0) -> np.ndarray:
    n = int(math.floor(duration / B + 1e-9))
    k = np.floor(t / B).astype(np.int64)
    ok = (k >= 0) & (k < n)
    s = np.bincount(k[ok], weights=x[ok], minlength=n)
    c = np.bincount(k[ok], minlength=n)
    return s / np.maximum(c, 1)


def _simulate(case: Any, specs: list[dict], plant: Any = None, extra: dict | None = None) -> None:
    """Simulate ``specs`` (each: params, faults, seed) in batched engine calls; adds ``log``
    and ``Tw`` (1 s bin means of the true winding temperature) to each."""
    from counterfault.abduction.log import Log
    from counterfault.sim.engine import simulate

    plant = plant or case.plant
    nominal = {**case.nominal, **(extra or {})}
    chunk = 12
    for k in range(0, len(specs), chunk):
        part = specs[k : k + chunk]
        worlds = [
            replace(
                case.factual,
                name=f"w{j}",
                parameters={**s["params"], **(extra or {})},
                faults=tuple(s["faults"]),
                group=j,
            )
            for j, s in enumerate(part)
        ]

        def run(ws, ss):
            return simulate(
                plant,
                ws,
                controller=case.controller,
                exogenous=case.exogenous,
                options=replace(case.options, record_rate=RATE),
                sensors=case.sensors,
                seeds=tuple(s["seed"] for s in ss),
                nominal=nominal,
            )

        try:
            runs = [(run(worlds, part), list(range(len(part))), part)]
        except ValueError:  # a world left the engine's range: run them one by one, drop it
            runs = []
            for w, s in zip(worlds, part, strict=True):
                try:
                    runs.append((run([replace(w, group=0)], [s]), [0], [s]))
                except ValueError as exc:
                    s["skipped"] = str(exc).split(". ")[0]
        for res, idx, ss in runs:
            for j, s in zip(idx, ss, strict=True):
                s["log"] = Log.from_result(res, j)
                s["Tw"] = _bin_truth(res.time, res.channel("T_w", j), case.options.duration)
        del runs


# -- scoring one diagnosis ----------------------------------------------------------------------


def _credible(d: Any, mass: float) -> list[frozenset]:
    out, acc = [], 0.0
    for h in d.hypotheses:
        out.append(frozenset(h.faults))
        acc += h.posterior
        if acc >= mass - 1e-12:
            break
    return out


def _tw_cover(d: Any, truth: np.ndarray) -> float | None:
    if d.map is None:
        return None
    e = d.estimates["+".join(d.map) or "healthy"]
    band = e.hidden.get("T_w")
    if band is None:
        return None
    n = min(band.shape[1], truth.size)
    t = np.asarray(e.hidden_t)[:n]
    use = t >= 2.0
    lo, hi, tr = band[0, :n][use], band[2, :n][use], truth[:n][use]
    return float(np.mean((tr >= lo) & (tr <= hi)))


def _score(spec: dict, d: Any, wall: float) -> dict:
    truth = frozenset(spec["faults_id"])
    post = {frozenset(h.faults): h for h in d.hypotheses}
    ht = post.get(truth)
    rec = {
        "kind": spec["kind"],
        "profile": spec["profile"],
        "oom": spec.get("oom"),
        "truth": sorted(truth),
        "sizes": spec["sizes"],
        "ratio": spec["ratio"],
        "onsets": spec.get("onsets", {}),
        "detected": bool(d.detection.detected),
        "statistic": d.detection.statistic,
        "threshold": d.detection.threshold,
        "explained": bool(d.explained),
        "map": None if d.map is None else sorted(d.map),
        "p_true": 0.0 if ht is None else ht.posterior,
        "marginals": dict(d.marginals),
        "cred90": truth in _credible(d, 0.90),
        "cred95": truth in _credible(d, 0.95),
        "est": {}
        if ht is None
        else {
            f: {
                "size": ht.sizes[f][0],
                "sd": ht.sizes[f][1],
                "onset": None if ht.onsets.get(f) is None else list(ht.onsets[f]),
            }
            for f in ht.faults
        },
        "tw_cover": _tw_cover(d, spec["Tw"]),
        "wall_s": wall,
    }
    return rec


# -- the isolability verdicts the confusions are checked against ------------------------------


class _Iso:
    def __init__(self, case: Any, cands: list[str], onsets: float | None = None) -> None:
        from counterfault.diagnosis.isolability import analyse_case

        sensors = [s.name for s in case.plant.sensors]
        self.res = analyse_case(case, sensors=sensors, count_mso=False, onsets=onsets, rates=RATE)
        self.q = self.res.quantitative
        self.cands = cands

    def mds(self, f: str) -> float:
        return float(self.q.signature(f).mds)

    def why_confusable(self, a: str, b: str) -> str | None:
        """Why a and b may be confused (structure or this experiment), or None."""
        r = self.res
        if not (r.isolable(a, b) and r.isolable(b, a)):
            return "structurally not isolable"
        try:
            p = self.q.pair(a, b)
        except KeyError:
            return None
        if not p.distinguishable:
            return "numerically indistinguishable: " + (p.reason or f"cos {p.cos:.3f}")
        return None

    def isolable_set(self, S: frozenset) -> bool:
        others = [b for b in self.cands if b not in S]
        return all(self.why_confusable(a, b) is None for a in S for b in others)


# -- metrics ----------------------------------------------------------------------------------


def _rate(xs: list[bool]) -> float | None:
    return None if not xs else float(np.mean(xs))


def _ece(p: np.ndarray, y: np.ndarray, bins: int = 10) -> float:
    if p.size == 0:
        return float("nan")
    k = np.minimum((p * bins).astype(int), bins - 1)
    e = 0.0
    for b in range(bins):
        m = k == b
        if m.any():
            e += m.mean() * abs(p[m].mean() - y[m].mean())
    return float(e)


def _metrics(recs: list[dict], iso: _Iso, cands: list[str], emds: dict | None = None) -> dict:
    out: dict[str, Any] = {}
    healthy = [r for r in recs if r["kind"] == "healthy"]
    single = [r for r in recs if r["kind"] == "single"]
    double = [r for r in recs if r["kind"] == "double"]
    faulty = single + double
    inmodel = healthy + faulty
    oom = [r for r in recs if r["kind"] == "oom"]
    out["counts"] = {
        k: sum(r["kind"] == k for r in recs) for k in ("healthy", "single", "double", "oom")
    }
    out["false_alarm_rate"] = _rate([r["detected"] for r in healthy])
    out["false_alarm_by_profile"] = {
        p: _rate([r["detected"] for r in healthy if r["profile"] == p])
        for p in sorted({r["profile"] for r in healthy})
    }
    out["healthy_answered_healthy"] = _rate([r["map"] == [] for r in healthy])
    edges = [0.0, 1.0, 2.0, 5.0, 10.0, math.inf]
    det = {}
    for lo, hi in itertools.pairwise(edges):
        sel = [r for r in faulty if lo <= min(r["ratio"].values()) < hi]
        det[f"{lo:g}-{hi:g}x"] = {"n": len(sel), "rate": _rate([r["detected"] for r in sel])}
    out["detection_by_size_over_mds"] = det
    if emds:
        # against the estimator's own MDS (nuisance parameters free): where it can see a fault
        def er(r: dict) -> float:
            return min(r["sizes"][f] / emds[f] for f in r["truth"])

        out["detection_by_size_over_estimator_mds"] = {
            f"{lo:g}-{hi:g}x": {
                "n": len(sel := [r for r in faulty if lo <= er(r) < hi]),
                "rate": _rate([r["detected"] for r in sel]),
            }
            for lo, hi in itertools.pairwise(edges)
        }
        seen = [r for r in faulty if er(r) >= 1.0 - 1e-9]
        out["at_1x_estimator_mds_or_more"] = {
            kind: {
                "n": len(sel := [r for r in seen if r["kind"] == kind]),
                "detection": _rate([r["detected"] for r in sel]),
                "exact_set": _rate([r["map"] == r["truth"] for r in sel]),
                "mean_posterior_true_set": _rate([r["p_true"] for r in sel]),
                "not_explained": sum(r["map"] is None for r in sel),
            }
            for kind in ("single", "double")
        }
    # the targets' logs: every fault at 1x its MDS or more (the issue's 1-10x); a fault capped
    # below its MDS by the plant's range (CAPS) is scored apart
    at1 = [r for r in faulty if min(r["ratio"].values()) >= 1.0 - 1e-9]
    below = [r for r in faulty if r not in at1]
    out["below_mds"] = {
        "n": len(below),
        "by_truth": {
            k: sum("+".join(r["truth"]) == k for r in below)
            for k in sorted({"+".join(r["truth"]) for r in below})
        },
        "detection": _rate([r["detected"] for r in below]),
    }
    out["detection_rate_at_1x_mds_or_more"] = _rate([r["detected"] for r in at1])
    out["detection_rate_all_sizes"] = _rate([r["detected"] for r in faulty])
    out["detection_by_fault"] = {
        f: _rate([r["detected"] for r in single if r["truth"] == [f]]) for f in cands
    }
    out["mean_posterior_true_set"] = _rate([r["p_true"] for r in at1])
    out["mean_posterior_true_set_all_sizes"] = _rate([r["p_true"] for r in faulty])
    for tag, sel in (("", at1), ("_all_sizes", faulty)):
        iso_sel = [r for r in sel if iso.isolable_set(frozenset(r["truth"]))]
        out["mean_posterior_true_set_isolable" + tag] = {
            "n": len(iso_sel),
            "value": _rate([r["p_true"] for r in iso_sel]),
        }
        out["exact_set_accuracy" + tag] = {
            "healthy": _rate([r["map"] == [] for r in healthy]),
            "single": _rate([r["map"] == r["truth"] for r in sel if r["kind"] == "single"]),
            "double": _rate([r["map"] == r["truth"] for r in sel if r["kind"] == "double"]),
            "n_single": sum(r["kind"] == "single" for r in sel),
            "n_double": sum(r["kind"] == "double" for r in sel),
        }
    sens, prec = {}, {}
    for f in cands:
        tp = sum(1 for r in faulty if f in r["truth"] and r["map"] and f in r["map"])
        pos = sum(1 for r in faulty if f in r["truth"])
        called = sum(1 for r in inmodel if r["map"] and f in r["map"])
        sens[f] = None if not pos else tp / pos
        prec[f] = None if not called else tp / called
    out["sensitivity"], out["precision"] = sens, prec
    labels = ["healthy", *cands, "pair", "not explained"]
    conf = {f: dict.fromkeys(labels, 0) for f in cands}
    for r in single:
        m = r["map"]
        col = (
            "not explained"
            if m is None
            else "healthy"
            if not m
            else m[0]
            if len(m) == 1
            else "pair"
        )
        conf[r["truth"][0]][col] += 1
    out["confusion_single"] = conf
    # calibration of the marginals over the in-model logs
    for tag, sel in (("", healthy + at1), ("_all_sizes", inmodel)):
        ps, ys = [], []
        for r in sel:
            for f in cands:
                ps.append(r["marginals"].get(f, 0.0))
                ys.append(1.0 if f in r["truth"] else 0.0)
        p, y = np.array(ps), np.array(ys)
        out["brier_marginals" + tag] = float(np.mean((p - y) ** 2)) if p.size else None
        out["ece_marginals" + tag] = _ece(p, y)
    out["coverage_credible_90"] = _rate([r["cred90"] for r in inmodel])
    out["coverage_credible_95"] = _rate([r["cred95"] for r in inmodel])
    rel, z, onset_err = [], [], []
    for r in faulty + [r for r in recs if r["kind"] == "tank_single"]:
        for f, e in r["est"].items():
            true = r["sizes"][f]
            rel.append(abs(e["size"] - true) / abs(true))
            if e["sd"] > 0 and math.isfinite(e["sd"]):
                z.append((e["size"] - true) / e["sd"])
            if e["onset"] is not None and f in r["onsets"]:
                onset_err.append(e["onset"][0] - r["onsets"][f])
    out["size_error"] = {
        "n": len(rel),
        "median_relative": float(np.median(rel)) if rel else None,
        "fraction_within_2sd": _rate([abs(v) < 2 for v in z]),
    }
    out["onset_error_s"] = {
        "n": len(onset_err),
        "median_abs": float(np.median(np.abs(onset_err))) if onset_err else None,
        "max_abs": float(np.max(np.abs(onset_err))) if onset_err else None,
    }
    # out of model
    ok = []
    by = {}
    for r in oom:
        good = (not r["explained"]) or (r["tw_cover"] is not None and r["tw_cover"] >= 0.95)
        ok.append(good)
        by.setdefault(r["oom"], []).append(
            {
                "explained": r["explained"],
                "map": r["map"],
                "tw_cover": r["tw_cover"],
                "honest": good,
            }
        )
    out["out_of_model_honest_rate"] = _rate(ok)
    out["out_of_model"] = by
    tw = [r["tw_cover"] for r in inmodel if r["tw_cover"] is not None]
    out["in_model_tw_band_coverage_mean"] = _rate(tw)
    # confused pairs against the isolability analysis
    pairs: dict[str, dict] = {}
    for r in faulty:
        if not r["map"] or r["map"] == r["truth"]:
            continue
        # a truth below its minimum detectable size is one the analysis called not reliably
        # told from the healthy plant, so from any fault whose effect is as small
        weak = sorted(f for f, x in r["ratio"].items() if x < 1.0)
        for b in set(r["map"]) - set(r["truth"]):
            reasons = [(a, iso.why_confusable(a, b)) for a in r["truth"]]
            reasons += [(a, f"below its MDS ({r['ratio'][a]:.2f}x)") for a in weak]
            why = next((f"{a}: {w}" for a, w in reasons if w), None)
            key = f"{'+'.join(r['truth'])} -> {b}"
            e = pairs.setdefault(key, {"n": 0, "isolability": why})
            e["n"] += 1
    out["confused_pairs"] = pairs
    out["confusions_not_predicted"] = sorted(
        k for k, v in pairs.items() if v["isolability"] is None
    )
    walls = [r["wall_s"] for r in recs]
    out["wall_s"] = {"per_log_mean": _rate(walls), "diagnoses": len(walls)}
    return out


def _targets(m: dict, tank: dict | None) -> list[dict]:
    def row(name, value, target, ok):
        return {"figure": name, "value": value, "target": target, "met": ok}

    fa = m["false_alarm_rate"]
    det = m["detection_rate_at_1x_mds_or_more"]
    pi = m["mean_posterior_true_set_isolable"]["value"]
    es = m["exact_set_accuracy"]
    ece = m["ece_marginals"]
    oo = m["out_of_model_honest_rate"]
    return [
        row("false alarms on healthy logs", fa, "<= 0.01", fa is not None and fa <= 0.01),
        row("detection at >= 1x MDS", det, ">= 0.95", det is not None and det >= 0.95),
        row(
            "mean posterior of the true set, isolable", pi, ">= 0.90", pi is not None and pi >= 0.9
        ),
        row("exact-set accuracy, single", es["single"], ">= 0.95", (es["single"] or 0) >= 0.95),
        row("exact-set accuracy, double", es["double"], ">= 0.80", (es["double"] or 0) >= 0.80),
        row("ECE of the marginals", ece, "<= 0.05", ece is not None and ece <= 0.05),
        row("out-of-model answered honestly", oo, ">= 0.90", oo is not None and oo >= 0.9),
    ]


# -- the run ----------------------------------------------------------------------------------


def _diagnose_all(case, cal, specs, args, recs, progress) -> None:
    from counterfault.diagnosis.diagnose import diagnose

    for s in specs:
        if "log" not in s:  # its simulation failed (said in the output)
            SKIPPED.append({k: s[k] for k in ("kind", "faults_id", "sizes", "skipped")})
            continue
        t = time.perf_counter()
        d = diagnose(
            case,
            s["log"],
            max_faults=args.max_faults,
            calibration=cal,
            method=args.method,
            fit_onsets=args.onsets or None,
        )
        recs.append(_score(s, d, time.perf_counter() - t))
        s.pop("log", None)
        progress(recs[-1])


def _estimator_mds(case, cal, args) -> dict[str, float]:
    """Each fault's minimum detectable size as the diagnosis' own fit sees it: sqrt(lambda)
    times the sd of its size in the single-fault fit to a nominal healthy log (the sd carries
    the nuisance parameters and their healthy-value priors, which the quantitative MDS, all
    parameters known, does not); lambda = (z_{1-a/2} + z_b)^2 as there."""
    from scipy.stats import norm

    from counterfault.diagnosis.diagnose import diagnose

    lam = (norm.ppf(1 - 0.01 / 2) + norm.ppf(0.99)) ** 2
    s = {"params": dict(case.factual.parameters), "faults": [], "seed": 424242}
    _simulate(case, [s])
    d = diagnose(
        case,
        s["log"],
        max_faults=1,
        calibration=cal,
        method=args.method,
        fit_onsets=args.onsets or None,
    )
    return {h.faults[0]: math.sqrt(lam) * h.sizes[h.faults[0]][1] for h in d.hypotheses if h.faults}


#: the largest size of a linked fault (one that shifts a parameter), as a share of that
#: parameter's nominal value, that keeps the motor in the engine's and the plant's range:
#: FEF1 at +2.1 ohm (10x its MDS) puts the electrical pole beyond the RK4 bound at dt = 1e-4 s,
#: +2 R0 (0.6 ohm, 2.8x its MDS) does not; FEF4 at 50 % of k already drives the voltage to
#: its 24 V limit on the load step and some worlds diverge thermally, so a demagnetisation at
#: or beyond its MDS without a healthy reference log (71 % of k) is outside the plant
CAPS = {"FEF1": 2.0, "FEF4": 0.5}


def _sizes(rng, faults, iso, args, case, emds) -> tuple[dict, dict]:
    """Each fault's size, log-uniform in 1-10x its MDS, or up to its cap where that is lower
    (a cap below the MDS gives the cap itself: a log below the detectable size, scored apart
    from the targets' logs)."""
    from counterfault.abduction.estimate import reduced_model

    rm = reduced_model(case.plant)
    links = getattr(rm, "LINKS", {}) if rm is not None else {}
    sizes, ratio = {}, {}
    for f in faults:
        base = iso.mds(f)
        if args.sizes == "estimator":
            base = max(base, emds.get(f, base))
        hi = 10.0
        if f in links and f in CAPS:
            hi = min(hi, CAPS[f] * abs(case.nominal[links[f][0]]) / base)
        if hi >= 1.0:
            sizes[f] = float(np.exp(rng.uniform(0.0, math.log(hi)))) * base
        else:
            rng.uniform()  # the same draws follow whatever the cap
            sizes[f] = hi * base
        ratio[f] = sizes[f] / iso.mds(f)
    return sizes, ratio


def run(args: argparse.Namespace) -> dict:
    from counterfault.diagnosis.diagnose import _estimable, calibrate
    from counterfault.scm.interventions import Fault

    t_run = time.perf_counter()
    commit = _commit()  # the code this run loaded, not what HEAD is when it ends
    rng = np.random.default_rng(np.random.SeedSequence([args.seed, 0xBE7C]))
    seeds = iter(int(s) for s in np.random.SeedSequence([args.seed, 0x5EED]).generate_state(100000))
    scen = _scenarios(args.duration)
    cases = {k: v.case() for k, v in scen.items()}
    main = cases["load_steps"]
    cands, left_out, method = _estimable(main, args.method)
    timed = method != "reduced" or args.onsets  # onsets estimated: faults begin mid-log
    iso = _Iso(main, cands, onsets=0.5 * args.duration if timed else None)
    recs: list[dict] = []
    t_cal = {}
    cals = {}
    cache = args.calibration_cache
    for name, c in cases.items():
        t = time.perf_counter()
        cals[name] = calibrate(
            c,
            calibration_logs_n=args.calibration_logs,
            rate=RATE,
            calibration_cache=cache,
            method=args.method,
            fit_onsets=args.onsets or None,
        )
        t_cal[name] = time.perf_counter() - t

    def progress(r):
        what = r.get("oom") or "+".join(r["truth"]) or "healthy"
        got = "not explained" if r["map"] is None else "+".join(r["map"]) or "healthy"
        print(
            f"  {r['kind']:<8} {r['profile']:<10} {what:<14} -> {got:<14}"
            f" P(true) {r['p_true']:.3f} stat {r['statistic']:.3g}/{r['threshold']:.3g}"
            f" ({r['wall_s']:.1f} s)",
            file=sys.stderr,
            flush=True,
        )

    def spec(kind, profile, case, faults=(), sizes=None, ratio=None, oom=None, onsets=None):
        if timed and faults and onsets is None:  # the middle half, as the three-tank's
            onsets = {f: float(rng.uniform(0.25, 0.75) * args.duration) for f in faults}
        return {
            "kind": kind,
            "profile": profile,
            "oom": oom,
            "params": _draw_params(case, rng),
            "faults": [Fault(f, sizes[f], (onsets or {}).get(f, 0.0)) for f in faults],
            "faults_id": list(faults),
            "sizes": dict(sizes or {}),
            "ratio": dict(ratio or {}),
            "onsets": dict(onsets or {}),
            "seed": next(seeds),
        }

    # healthy, spread over the profiles
    names = list(cases)
    for name in names:
        k = args.healthy // len(names) + (1 if names.index(name) < args.healthy % len(names) else 0)
        specs = [spec("healthy", name, cases[name]) for _ in range(k)]
        _simulate(cases[name], specs)
        _diagnose_all(cases[name], cals[name], specs, args, recs, progress)
    # single and double faults on the load-step protocol
    emds = _estimator_mds(main, cals["load_steps"], args)
    specs = []
    for f in cands:
        for _ in range(args.per_fault):
            sz, ra = _sizes(rng, [f], iso, args, main, emds)
            specs.append(spec("single", "load_steps", main, [f], sz, ra))
    pairs = list(itertools.combinations(cands, 2))
    for _ in range(args.doubles):
        pr = pairs[int(rng.integers(len(pairs)))]
        sz, ra = _sizes(rng, pr, iso, args, main, emds)
        specs.append(spec("double", "load_steps", main, pr, sz, ra))
    for k in range(0, len(specs), 24):
        part = specs[k : k + 24]
        _simulate(main, part)
        _diagnose_all(main, cals["load_steps"], part, args, recs, progress)
    # out of model
    for kind in OOM if args.oom else ():
        specs = [spec("oom", "load_steps", main, oom=kind) for _ in range(args.oom)]
        if kind in ("gain_i", "late_load"):
            truth_case = _late_load(scen["load_steps"]).case() if kind == "late_load" else main
            _simulate(truth_case, specs)
            if kind == "gain_i":
                from counterfault.abduction.log import Channel

                for s in specs:
                    lg = s["log"]
                    c = lg.channels["i"]
                    s["log"] = replace(
                        lg, channels={**lg.channels, "i": Channel(c.t, 1.03 * c.values, c.unit)}
                    )
        else:
            plant, extra = _variant_plant(kind)
            _simulate(main, specs, plant=plant, extra=extra)
        _diagnose_all(main, cals["load_steps"], specs, args, recs, progress)
    metrics = _metrics(recs, iso, cands, emds)
    tank = _three_tank(args, rng, seeds, progress) if args.three_tank else None
    out = {
        "command": " ".join(["python", "benchmarks/diagnose.py", *sys.argv[1:]]),
        "commit": commit,
        "cpu": _cpu(),
        "load_average": os.getloadavg(),
        "settings": {
            "duration_s": args.duration,
            "rate_hz": RATE,
            "max_faults": args.max_faults,
            "method": method,
            "calibration_logs": args.calibration_logs,
            "sizes": args.sizes,
            "seed": args.seed,
            "candidates": cands,
            "left_out": left_out,
            "note": f"logs of {args.duration:g} s, not the 1200 s protocol, so that a run is"
            " feasible on 2 cores; "
            + (
                "onsets drawn in the middle half of the log, estimated, sizes against the"
                " MDS at mid-log"
                if timed
                else "onsets at 0 s on the motor (its reduced estimator takes every fault over"
                " the whole log)"
            ),
        },
        "mds": {f: iso.mds(f) for f in cands},
        "estimator_mds": emds,
        "thresholds": {k: c.threshold for k, c in cals.items()},
        "calibration_s": t_cal,
        "metrics": metrics,
        "three_tank": tank,
        "targets": _targets(metrics, tank),
        "skipped": SKIPPED,
        "wall_s": time.perf_counter() - t_run,
    }
    if args.records:
        out["records"] = [{k: v for k, v in r.items() if k != "marginals"} for r in recs]
    return out


def _three_tank(args, rng, seeds, progress) -> dict:
    """A few three-tank logs: the generic estimator, onsets estimated, single faults."""
    import tomllib

    from counterfault.abduction.log import Log
    from counterfault.diagnosis.diagnose import _estimable, calibrate, diagnose
    from counterfault.diagnosis.isolability import analyse_case
    from counterfault.io.builtin import builtin_path
    from counterfault.io.scenario import parse_scenario
    from counterfault.scm.interventions import Fault
    from counterfault.sim.engine import simulate

    data = tomllib.loads(builtin_path("three-tank").read_text())
    data["faults"] = []
    data["duration"] = args.tank_duration
    data.pop("robustness", None)
    data.setdefault("analysis", {})["removals"] = "each_candidate"
    case = parse_scenario(data).case()
    cands, _, _ = _estimable(case, "auto")
    mid = 0.5 * args.tank_duration
    # the sizes with priors depend on the onset (a fault from the start is a healthy parameter
    # to the estimator; from mid-log its onset sets it apart): measured at the middle of the
    # window the onsets are drawn from
    tank_iso = analyse_case(case, count_mso=False, onsets=mid)
    q = tank_iso.quantitative
    cal = calibrate(case, calibration_logs_n=3, rate=10.0, calibration_cache=args.calibration_cache)
    recs = []
    for j in range(args.three_tank):
        faults, sizes, ratio, onsets = [], {}, {}, {}
        if j > 0:
            f = cands[(j - 1) % len(cands)]
            r = float(np.exp(rng.uniform(0.0, math.log(10.0))))
            sizes[f] = r * float(q.signature(f).mds)
            ratio[f] = r
            onsets[f] = float(rng.uniform(0.25, 0.75) * args.tank_duration)
            faults = [f]
        params = _draw_params(case, rng)
        w = replace(
            case.factual,
            parameters=params,
            faults=tuple(Fault(f, sizes[f], onsets[f]) for f in faults),
        )
        res = simulate(
            case.plant,
            [w],
            controller=case.controller,
            exogenous=case.exogenous,
            options=replace(case.options, record_rate=10.0),
            sensors=case.sensors,
            seeds=(next(seeds),),
            nominal=case.nominal,
        )
        s = {
            "kind": "tank_single" if faults else "tank_healthy",
            "profile": "three_tank",
            "faults_id": faults,
            "sizes": sizes,
            "ratio": ratio,
            "onsets": onsets,
            "Tw": np.zeros(0),
        }
        t = time.perf_counter()
        d = diagnose(case, Log.from_result(res, 0), max_faults=1, calibration=cal)
        r = _score(s, d, time.perf_counter() - t)
        r["tw_cover"] = None
        recs.append(r)
        progress(r)
    single = [r for r in recs if r["kind"] == "tank_single"]
    onset_err = [
        r["est"][f]["onset"][0] - r["onsets"][f]
        for r in single
        for f in r["truth"]
        if f in r["est"] and r["est"][f]["onset"] is not None
    ]
    confused = {}
    for r in single:
        for b in set(r["map"] or ()) - set(r["truth"]):
            for a in r["truth"]:
                why = None
                if not (tank_iso.isolable(a, b) and tank_iso.isolable(b, a)):
                    why = "structurally not isolable"
                elif not q.pair(a, b).distinguishable:
                    why = "numerically indistinguishable: " + q.pair(a, b).reason
                e = confused.setdefault(f"{a} -> {b}", {"n": 0, "isolability": why})
                e["n"] += 1
    return {
        "confused_pairs": confused,
        "confusions_not_predicted": sorted(
            k for k, v in confused.items() if v["isolability"] is None
        ),
        "duration_s": args.tank_duration,
        "logs": len(recs),
        "threshold": cal.threshold,
        "false_alarms": sum(r["detected"] for r in recs if r["kind"] == "tank_healthy"),
        "healthy_logs": sum(r["kind"] == "tank_healthy" for r in recs),
        "detection_rate": _rate([r["detected"] for r in single]),
        "exact_set_accuracy": _rate([r["map"] == r["truth"] for r in single]),
        "mean_posterior_true_set": _rate([r["p_true"] for r in single]),
        "onset_errors_s": onset_err,
        "mds": {f: float(q.signature(f).mds) for f in cands},
        "records": [
            {
                k: r[k]
                for k in ("truth", "sizes", "ratio", "onsets", "map", "p_true", "est", "wall_s")
            }
            for r in recs
        ],
    }


def _commit() -> str:
    """HEAD, with "+changes" when src/ or benchmarks/ differ from it."""
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "src", "benchmarks"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+changes" if dirty else "")


def _cpu() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return f"{line.split(':', 1)[1].strip()} x {os.cpu_count()}"
    except OSError:
        pass
    return f"{platform.processor() or platform.machine()} x {os.cpu_count()}"


def _table(out: dict) -> list[str]:
    m = out["metrics"]
    L = [
        f"diagnose benchmark: commit {out['commit']}, {out['cpu']}, load average"
        f" {' '.join(f'{v:.1f}' for v in out['load_average'])}, {out['wall_s']:.0f} s",
        f"  {out['settings']['note']}",
        f"  skipped (simulation out of range): {out['skipped']}",
        f"  logs: {m['counts']}; thresholds"
        f" { ({k: round(v, 3) for k, v in out['thresholds'].items()}) }",
        f"  sizes 1-10x the {out['settings']['sizes']} basis; quantitative MDS: "
        + ", ".join(f"{f} {v:.3g}" for f, v in out["mds"].items()),
        "  the estimator's MDS (sqrt(lambda) sd of the single-fault fit, nuisance parameters"
        " free): " + ", ".join(f"{f} {v:.3g}" for f, v in out["estimator_mds"].items()),
        "",
        f"  {'figure':<44} {'value':>10} {'target':>9}  met",
    ]
    for t in out["targets"]:
        v = t["value"]
        vs = "n/a" if v is None else f"{v:.3f}"
        L.append(f"  {t['figure']:<44} {vs:>10} {t['target']:>9}  {'yes' if t['met'] else 'NO'}")
    L += [
        "",
        f"  false alarms by profile: {m['false_alarm_by_profile']}",
        f"  detection by size/MDS: {m['detection_by_size_over_mds']}",
        f"  detection by size/estimator MDS: {m.get('detection_by_size_over_estimator_mds')}",
        f"  at >= 1x the estimator's MDS: {m.get('at_1x_estimator_mds_or_more')}",
        f"  detection by fault: {m['detection_by_fault']}",
        "  the targets' logs hold every fault at >= 1x its MDS; below it (capped by the"
        f" plant's range): {m['below_mds']}",
        f"  mean posterior of the true set: {m['mean_posterior_true_set']} (all sizes:"
        f" {m['mean_posterior_true_set_all_sizes']})",
        f"  exact-set accuracy: {m['exact_set_accuracy']}",
        f"  exact-set accuracy, all sizes: {m['exact_set_accuracy_all_sizes']}",
        f"  detection, all sizes: {m['detection_rate_all_sizes']}; ECE, all sizes:"
        f" {m['ece_marginals_all_sizes']}",
        f"  sensitivity: {m['sensitivity']}",
        f"  precision: {m['precision']}",
        f"  Brier {m['brier_marginals']}, ECE {m['ece_marginals']}, coverage of the 90 %"
        f" credible set {m['coverage_credible_90']} (95 %: {m['coverage_credible_95']})",
        f"  size error: {m['size_error']}; onset error: {m['onset_error_s']}",
        f"  out of model: {json.dumps(m['out_of_model'])}",
        f"  confused pairs: {json.dumps(m['confused_pairs'])}",
        f"  confusions the isolability analysis did not predict: {m['confusions_not_predicted']}",
        "  confusion (single faults, rows truth):",
    ]
    for f, row in m["confusion_single"].items():
        L.append(f"    {f:<6} " + " ".join(f"{k}:{v}" for k, v in row.items() if v))
    if out["three_tank"]:
        t = out["three_tank"]
        L.append(
            f"  three-tank ({t['logs']} logs of {t['duration_s']:g} s): false alarms"
            f" {t['false_alarms']}/{t['healthy_logs']}, detection {t['detection_rate']}, exact"
            f" {t['exact_set_accuracy']}, P(true) {t['mean_posterior_true_set']}, onset errors"
            f" {t['onset_errors_s']}; confused {t['confused_pairs']}, not predicted by the"
            f" isolability analysis: {t['confusions_not_predicted']}"
        )
    return L


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--healthy", type=int, default=102, help="healthy logs over the 3 profiles")
    ap.add_argument("--per-fault", type=int, default=15, help="logs per estimable single fault")
    ap.add_argument("--doubles", type=int, default=80, help="double-fault logs")
    ap.add_argument("--oom", type=int, default=10, help="logs per out-of-model kind (5 kinds)")
    ap.add_argument("--three-tank", type=int, default=5, help="three-tank logs (first healthy)")
    ap.add_argument("--tank-duration", type=float, default=600.0)
    ap.add_argument("--duration", type=float, default=300.0, help="motor log length [s]")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-faults", type=int, default=2)
    ap.add_argument("--calibration-logs", type=int, default=20)
    ap.add_argument(
        "--sizes",
        choices=("mds", "estimator"),
        default="mds",
        help="size basis: the quantitative MDS, or the larger of it and the estimator's own",
    )
    ap.add_argument(
        "--method",
        choices=("auto", "generic"),
        default="auto",
        help="the motor's estimator: auto (its reduced model, six faults, onsets at 0 s) or"
        " generic (the decoupled model: all eight faults, onsets drawn and estimated)",
    )
    ap.add_argument(
        "--onsets",
        action="store_true",
        help="the motor's reduced model estimates onsets too (logs with onsets mid-log)",
    )
    ap.add_argument("--calibration-cache", default=None, help="folder to keep thresholds in")
    ap.add_argument("--records", action="store_true", help="every log's record in the JSON")
    ap.add_argument("--quick", action="store_true", help="a few logs of each kind (minutes)")
    ap.add_argument("--json", action="store_true", help="print the JSON summary only")
    args = ap.parse_args(argv)
    if args.quick:
        args.healthy, args.per_fault, args.doubles, args.oom = 6, 1, 3, 1
        args.three_tank, args.tank_duration, args.calibration_logs = 2, 300.0, 5
    out = run(args)
    if args.json:
        print(json.dumps(out, indent=1, default=float))
    else:
        print("\n".join(_table(out)))
        print(json.dumps(out, default=float))


if __name__ == "__main__":
    main()
