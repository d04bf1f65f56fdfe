"""The field tables of docs/scenarios.md and docs/plants.md, generated from the pydantic models.

``python -m counterfault.io.fielddocs DOCS_DIR`` rewrites the tables between the markers
``<!-- fields:NAME -->`` and ``<!-- /fields:NAME -->`` of the documents; ``--check`` only says
whether they are current (tests/test_discoverable.py runs it).  A field's meaning is its
pydantic ``description``; for a field without one, the note below (a field with neither, or
a note for a field that no longer exists, fails the check).
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

from counterfault.io.fields import _models, field_rows, markdown_table

#: Meanings of the scenario fields whose model gives no description.
SCENARIO_NOTES = {
    "description": "free text: what the scenario shows",
    "edition": "the motor's datasheet edition (dc_motor only)",
    "parameters": "overrides of the plant's parameter defaults, by name [SI]",
    "initial": "initial values of states, by name [SI], instead of the plant's initial rules",
    "ambient_C": "ambient temperature profile [degC] (the plant's `ambient` role)",
    "reference": "reference of the first loop (the motor: the angle [rad])",
    "load": "load profile (the plant's `load` role; the motor: the load torque [N m])",
    "controller": "the controller of every loop: its law, gains and actuator limits",
    "controller.kind": "`pi`: a PI loop per plant loop; `open_loop`: the `voltage` profile",
    "controller.inertia_feedforward": "add the plant's `acceleration` design model to the command",
    "controller.velocity_feedforward": "add the plant's `velocity` design model to the command",
    "controller.loops.NAME.kind": "this loop's law (`pi` or `open_loop`; default:"
    " `[controller]`'s)",
    "controller.loops.NAME.inertia_feedforward": "this loop's inertia feed-forward (default:"
    " `[controller]`'s)",
    "controller.loops.NAME.velocity_feedforward": "this loop's back-EMF feed-forward (default:"
    " `[controller]`'s)",
    "controller.loops.NAME.anti_windup": "this loop's anti-windup (`clamping` or `none`;"
    " default: `[controller]`'s)",
    "sensors": "overrides of the plant's sensors",
    "sensors.noise": "false: every sensor without noise (quantisation stays)",
    "sensors.sigma": "noise standard deviation by sensor name, in the sensor's unit",
    "faults": "the factual world's faults ([[faults]], one table each); none is a valid"
    " scenario (a healthy run); only a command that compares worlds needs one",
    "faults[i].id": "a fault the plant declares (`counterfault plants`)",
    "interventions": "further interventions of the factual world (kept in every world)",
    "interventions[i].kind": "`set_variable` X := value, `replace_mechanism` X := expr,"
    " `set_parameter` P := value, over [start, end)",
    "interventions[i].target": "the variable or parameter intervened on",
    "interventions[i].value": "the value [SI] (set_variable, set_parameter)",
    "interventions[i].expr": "the new mechanism, an expression (replace_mechanism)",
    "simulation": "options of `simulate` (and of a study's runs)",
    "simulation.allow_unstable": "run even when dt exceeds the stability bound",
    "analysis": "the counterfactual comparison (explain, attribute, reproduce, robustness)",
    "analysis.removals": "the worlds compared: lists of faults removed together, or a rule",
    "analysis.candidates": "the faults `each_candidate` and `all_subsets` remove (default: the"
    " factual faults)",
    "analysis.thresholds": "limits of the events and scores",
    "analysis.thresholds.saturation_fraction": "a loop's command counts as saturated at or above"
    " this fraction of `controller.u_max`",
    "analysis.weights": "weights of the motor's total score J_total (eq. 17)",
    "analysis.weights.track": "weight of J_track (tracking error)",
    "analysis.weights.current": "weight of J_I (current)",
    "analysis.weights.saturation": "weight of J_sat (actuator saturation)",
    "analysis.weights.thermal": "weight of J_thermal",
    "analysis.weights.angle": "weight of J_angle (angle-synchronous ripple)",
    "analysis.sector": "the motor's diagnostic angle sector (eq. 14)",
    "analysis.sector.theta0": "sector centre [rad]",
    "analysis.sector.delta_deg": "sector half-width [deg]",
    "robustness": "randomised-parameter studies (`counterfault robustness`)",
    "abduction": "estimation from a measured log (`explain --log`, `abduce`)",
}

#: Meanings of the profile fields (a profile is an inline table with a `kind`).
PROFILE_NOTES = {
    "constant.kind": '"constant": `value` for all t',
    "constant.value": "the value",
    "step.kind": '"step": `before` until `time`, `after` from then on',
    "step.time": "switching time [s]",
    "step.after": "value from `time` on",
    "step.before": "value before `time`",
    "ramp.kind": '"ramp": `offset + slope (t - start)` from `start`, `offset` before',
    "ramp.slope": "slope [unit/s]",
    "ramp.start": "start time [s]",
    "ramp.offset": "value before and at `start`",
    "sine.kind": '"sine": `offset + amplitude sin(2 pi frequency t + phase)`',
    "sine.amplitude": "amplitude",
    "sine.frequency": "frequency [Hz]",
    "sine.phase": "phase [rad]",
    "sine.offset": "mean value",
    "piecewise_linear.kind": '"piecewise_linear": linear between the knots, held outside them',
    "piecewise_linear.times": "knot times [s], not decreasing",
    "piecewise_linear.values": "knot values, as many as `times`",
    "piecewise_linear.period": "repeat with this period [s] (at least the last knot time)",
    "sum.kind": '"sum": the sum of `terms`',
    "sum.terms": "the profiles added",
}

#: Meanings of the plant-file fields whose model gives no description.
PLANT_NOTES = {
    "estimation": 'what estimation from a log needs and reports (docs/plants.md, "Estimation'
    ' from logs"); every field has a default',
    "estimation.default_tolerance": "relative half-width of the healthy-value prior of every"
    " `uncertain` parameter not named in `priors`",
    "name": "the plant's name (kernels are cached by structure, not by name)",
    "doc": "one line on what the plant is",
    "parameters": "`[parameters.P]`, one table per parameter",
    "parameters.NAME.default": "the value [SI] a scenario may override",
    "parameters.NAME.unit": "its unit (SI)",
    "parameters.NAME.doc": "what it is",
    "parameters.NAME.sign": "the values allowed",
    "parameters.NAME.source": "where the value comes from",
    "inputs": "`[inputs.U]`: every input; the loops' actuators among them",
    "inputs.NAME.unit": "its unit (SI)",
    "inputs.NAME.doc": "what it is",
    "states": "`[states.X]`: the state variables",
    "states.NAME.unit": "its unit (SI)",
    "states.NAME.doc": "what it is",
    "algebraics": "`[algebraics.V]`: variables computed from the others at each instant",
    "algebraics.NAME.unit": "its unit (SI)",
    "algebraics.NAME.doc": "what it is",
    "algebraics.NAME.expr": "its mechanism, an expression",
    "algebraics.NAME.hold": "evaluate once per step instead of per RK4 stage",
    "faults": "`[faults.F]`: named magnitudes inside mechanisms, zero when absent",
    "faults.NAME.description": "what the fault is",
    "faults.NAME.mechanism": "the state or algebraic whose mechanism reads the fault",
    "faults.NAME.unit": "the unit of its magnitude",
    "faults.NAME.sign": "the magnitudes allowed",
    "faults.NAME.relative_to": "the parameter a scenario's `relative` magnitude is a fraction of",
    "faults.NAME.shape": "shape arguments (a scenario's `theta0`, `delta`) -> parameters",
    "faults.NAME.limit": "`[parameter, factor]`: the magnitude must stay below factor * parameter",
    "sensors": "`[sensors.S]`: what the controller and the log measure",
    "sensors.NAME.signal": "the state or input it reads",
    "sensors.NAME.rate": "sampling rate [Hz]; its period must be a whole number of steps dt",
    "sensors.NAME.sigma": "noise standard deviation, in the sensor's unit",
    "sensors.NAME.unit": "the unit of the reading (required: a log's columns are converted to it)",
    "sensors.NAME.quantum": "quantisation step in the sensor's unit (0: none)",
    "loops": "`[[loops]]`: the loops a controller closes, one table each",
    "loops[i].actuator": "the input the loop drives",
    "loops[i].sensor": "the sensor the loop reads; a scenario's `references.SENSOR` sets its"
    " reference",
    "loops[i].feedforward": "the controller's design models over parameters"
    " (`acceleration`, `velocity`)",
    "roles": "which input a scenario's `load` / `ambient_C` profile feeds",
    "uncertain": "the parameters a robustness study draws by default",
    "symptoms": "what `explain` scores: a built-in set or declared events",
    "symptoms.events": "declared threshold events, one inline table each",
    "symptoms.events[i].event": "the event's name (the verdicts and the table use it)",
    "symptoms.events[i].kind": "`above`/`below`: the peak/minimum of a state; `saturated`: the"
    " time a loop's command sits at or above `saturation_fraction * u_max`",
    "symptoms.events[i].signal": "a state (above, below) or a loop's actuator (saturated)",
    "symptoms.events[i].limit": "the event happens when the score passes it (a scenario"
    " overrides it by `name` in `[analysis.limits]`)",
    "symptoms.events[i].name": "the limit's name in `[analysis.limits]`",
    "symptoms.events[i].margin": "a removal adds severity when it moves the score back by more",
    "symptoms.events[i].symptom": "the symptom group a scenario's `analysis.symptoms` names",
    "symptoms.events[i].words": "the event in the verdicts' words",
    "symptoms.events[i].unit": "the score's unit",
    "panels": "`[[panels]]`: the trajectory figure, one panel each",
    "panels[i].ylabel": "the panel's axis label",
    "panels[i].channels": "`[[channel, label], ...]`: the trajectory columns drawn",
    "panels[i].offset": "subtracted from every channel drawn (e.g. 273.15 for degC)",
    "summary": 'what `simulate` reports: `key = ["max" or "rms", channel, offset]`',
}


def _tables() -> dict[str, str]:
    from counterfault.io.plantfile import PlantF
    from counterfault.io.scenario import ProfileSpec, Scenario

    profile_rows = []
    for m in _models(ProfileSpec):
        kind = m.model_fields["kind"].annotation.__args__[0]
        profile_rows += field_rows(m, f"{kind}.", PROFILE_NOTES)
    return {
        "scenario": markdown_table(field_rows(Scenario, "", SCENARIO_NOTES)),
        "profile": markdown_table(profile_rows),
        "plant": markdown_table(field_rows(PlantF, "", PLANT_NOTES)),
    }


def problems() -> list[str]:
    """Fields without a meaning, and notes for fields that no longer exist."""
    from counterfault.io.plantfile import PlantF
    from counterfault.io.scenario import ProfileSpec, Scenario

    out = []
    profile_rows = [
        r
        for m in _models(ProfileSpec)
        for r in field_rows(m, f"{m.model_fields['kind'].annotation.__args__[0]}.", PROFILE_NOTES)
    ]
    for what, rows, notes in (
        ("scenario", field_rows(Scenario, "", SCENARIO_NOTES), SCENARIO_NOTES),
        ("profile", profile_rows, PROFILE_NOTES),
        ("plant", field_rows(PlantF, "", PLANT_NOTES), PLANT_NOTES),
    ):
        paths = {r[0] for r in rows}
        out += [
            f"{what} field {r[0]}: no meaning (a description or a note)" for r in rows if not r[4]
        ]
        out += [f"{what} note {k}: no such field" for k in notes if k not in paths]
    return out


def _block(name: str) -> re.Pattern[str]:
    return re.compile(rf"(<!-- fields:{name} -->\n)(.*?)(<!-- /fields:{name} -->)", re.S)


def render(text: str) -> str:
    """``text`` with every marked table replaced by the current one."""
    for name, table in _tables().items():
        text = _block(name).sub(lambda m, t=table: m.group(1) + t + m.group(3), text)
    return text


def stale(docs: Path) -> list[str]:
    """The documents whose tables are not current, and the tables no document holds."""
    out = []
    found = set()
    for p in sorted(docs.glob("*.md")):
        text = p.read_text()
        found |= {n for n in _tables() if _block(n).search(text)}
        if render(text) != text:
            out.append(f"{p}: a field table is stale (python -m counterfault.io.fielddocs {docs})")
    out += [f"no document holds the {n} field table" for n in _tables() if n not in found]
    return out


def main(argv: list[str]) -> int:
    check = "--check" in argv
    args = [a for a in argv if a != "--check"]
    docs = Path(args[0] if args else "docs")
    bad = problems()
    if not check and not bad:
        for p in sorted(docs.glob("*.md")):
            text = p.read_text()
            if render(text) != text:
                p.write_text(render(text))
                print(f"wrote {p}")
    bad += stale(docs) if check else []
    for line in bad:
        print(line, file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main(sys.argv[1:]))
