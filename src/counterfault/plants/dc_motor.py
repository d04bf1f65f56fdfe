"""The maxon RE 40 (148867) DC motor as a time-indexed SCM (paper eqs. 2-8, faults of §3.2).

States x = [i_a, omega, theta, T_w, T_h] (eq. 8); inputs u = [u_el, M_L, T_a].  Temperatures are
kelvin inside the model (SI); reports convert to degrees Celsius where the paper speaks in them.
Every number here is documented with its source and, where the datasheet is silent, the reason
for the choice in docs/model.md.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from counterfault.plants.dc_motor_symptoms import SYMPTOMS
from counterfault.scm.expr import Expression as E
from counterfault.scm.model import (
    Algebraic,
    Estimation,
    FaultDef,
    Input,
    Loop,
    Panel,
    Parameter,
    Plant,
    Sensor,
    State,
)
from counterfault.units import ZERO_C

#: Datasheet no-load friction k·I0, split 70 % Coulomb / 30 % viscous (docs/model.md).
_K = 0.0302
_I0 = 0.137
_W0 = (24.0 - 0.299 * _I0) / _K  # no-load speed the model itself reaches at 24 V [rad/s]
_TF0 = _K * _I0


def _editions() -> dict[str, dict[str, float]]:
    cur = {"R0": 0.299, "L": 0.082e-3, "J": 142e-7, "tau_w": 42.8, "tau_m": 809.0}
    old = {"R0": 0.316, "L": 0.080e-3, "J": 134e-7, "tau_w": 41.6, "tau_m": 1120.0}
    out = {}
    for name, e in (("current", cur), ("older", old)):
        out[name] = {
            "R0": e["R0"],
            "L": e["L"],
            "J": e["J"],
            "C_w": e["tau_w"] / 1.93,
            "C_h": e["tau_m"] / 4.65,
        }
    return out


EDITIONS = _editions()


def _params(edition: str) -> tuple[Parameter, ...]:
    e = EDITIONS[edition]
    ds = f"maxon RE 40 148867 datasheet ({edition} edition), shared/guide/MOTOR.md"
    w0 = (24.0 - e["R0"] * _I0) / _K
    return (
        Parameter("R0", e["R0"], "ohm", "terminal resistance at T_ref", source=ds),
        Parameter("L", e["L"], "H", "terminal inductance", source=ds),
        Parameter("k", _K, "V*s/rad", "torque / back-EMF constant (30.2 mNm/A)", source=ds),
        Parameter("J", e["J"], "kg*m^2", "rotor inertia (bare rotor)", source=ds),
        Parameter("alpha_cu", 0.00393, "1/K", "copper temperature coefficient", source=ds),
        Parameter("T_ref", 25.0 + ZERO_C, "K", "reference temperature of R0 (25 degC)", source=ds),
        Parameter(
            "chi_w",
            1.0,
            "1",
            "winding share of R0: the rest (graphite brushes, commutator, leads) stays at"
            " T_ref and heats no node of the thermal network",
            source="counterfault: all of R0 in the copper (a model-form allowance in estimation)",
        ),
        Parameter(
            "tau_C",
            0.7 * _TF0,
            "N*m",
            "Coulomb friction: 70 % of k*I0 at no load",
            source="choice: 70/30 split of datasheet no-load friction (docs/model.md)",
        ),
        Parameter(
            "k_r",
            0.3 * _TF0 / w0,
            "N*m*s/rad",
            "viscous friction: 30 % of k*I0 at no-load speed",
            source="choice: 70/30 split of datasheet no-load friction (docs/model.md)",
        ),
        Parameter(
            "tau_S",
            1.0e-3,
            "N*m",
            "Stribeck excess tau_max - tau_C (eq. 4)",
            sign="nonnegative",
            source="choice (not in datasheet): breakaway ~1.35x Coulomb level",
        ),
        Parameter(
            "omega_C",
            5.0,
            "rad/s",
            "Stribeck velocity of eq. 4",
            source="choice (not in datasheet)",
        ),
        Parameter(
            "eps",
            0.05,
            "rad/s",
            "tanh width of eq. 4 (sets a stiff eigenvalue, see dt check)",
            source="choice: 5x the RK4 bound for the nominal rotor at dt = 1e-4 s",
        ),
        Parameter("R_wh", 1.93, "K/W", "thermal resistance winding-housing", source=ds),
        Parameter("R_ha", 4.65, "K/W", "thermal resistance housing-ambient", source=ds),
        Parameter(
            "C_w",
            e["C_w"],
            "J/K",
            "winding thermal capacity tau_w / R_wh",
            source="derived: datasheet winding time constant / R_wh (maxon decoupled reading)",
        ),
        Parameter(
            "C_h",
            e["C_h"],
            "J/K",
            "housing thermal capacity tau_motor / R_ha",
            source="derived: datasheet motor time constant / R_ha (maxon decoupled reading)",
        ),
        Parameter(
            "eta_h",
            1.0,
            "1",
            "share of viscous loss heating the housing (P_h = eta_h k_r w^2)",
            sign="nonnegative",
            source="choice: all viscous loss heats the housing",
        ),
        Parameter("fef3_theta0", 0.0, "rad", "FEF3 sector centre theta0 (eq. 9)", sign="any"),
        Parameter("fef3_delta", math.radians(10.0), "rad", "FEF3 sector half-width delta"),
        Parameter("fmf4_theta0", 0.0, "rad", "FMF4 sector centre theta0 (eq. 9)", sign="any"),
        Parameter("fmf4_delta", math.radians(10.0), "rad", "FMF4 sector half-width delta"),
    )


#: The parameters a robustness study draws by default: the physical motor parameters (not
#: ``eps``, the tanh width of the friction model, not ``T_ref``, the reference temperature of
#: ``R0``, and not the fault shapes ``fef3_*`` / ``fmf4_*``).
UNCERTAIN: tuple[str, ...] = (
    "R0", "L", "k", "J", "alpha_cu", "tau_C", "k_r", "tau_S", "omega_C",
    "R_wh", "R_ha", "C_w", "C_h", "eta_h",
)  # fmt: skip


def _stiff_probes(p: Mapping[str, float], u: Mapping[str, float]) -> list[dict[str, float]]:
    """States where the linearisation is stiffest: omega = 0 (steepest tanh), hot and cold."""
    ta = u.get("T_a", p["T_ref"])
    hot = 155.0 + ZERO_C
    return [
        {"i_a": 0.0, "omega": 0.0, "theta": 1.0, "T_w": ta, "T_h": ta},
        {"i_a": 0.0, "omega": 0.0, "theta": 1.0, "T_w": hot, "T_h": hot},
    ]


def dc_motor(edition: str = "current") -> Plant:
    """The DC motor plant; ``edition`` picks the datasheet edition ("current" or "older")."""
    if edition not in EDITIONS:
        raise ValueError(f"edition must be one of {sorted(EDITIONS)}, got {edition!r}")
    ambient_start = {
        "i_a": lambda p, u: 0.0,
        "omega": lambda p, u: 0.0,
        "theta": lambda p, u: 0.0,
        "T_w": lambda p, u: u["T_a"],
        "T_h": lambda p, u: u["T_a"],
    }
    enc = 2.0 * math.pi / 1024.0
    return Plant(
        name="dc_motor",
        doc="maxon RE 40 (148867) with Stribeck friction and two-node thermal model",
        parameters=_params(edition),
        inputs=(
            Input("u_el", "V", "effective input (terminal) voltage"),
            Input("M_L", "N*m", "load torque required by the task"),
            Input("T_a", "K", "ambient temperature"),
        ),
        algebraics=(
            Algebraic(
                "R_c", "ohm", "armature resistance at T_ref (FEF1: R0 -> R0 + dR)", E("R0 + FEF1")
            ),
            Algebraic(
                "R_a",
                "ohm",
                "armature resistance, eq. 5 (the winding's share chi_w at T_w)",
                E("R_c * (1 + chi_w * alpha_cu * (T_w - T_ref))"),
            ),
            Algebraic("k_m", "V*s/rad", "motor constant (FEF4: k -> k - dk)", E("k - FEF4")),
            Algebraic("e_b", "V", "back-EMF k*omega", E("k_m * omega")),
            Algebraic(
                "g_c",
                "1",
                "commutator sector gate g(theta), eq. 9",
                E("gate(theta, fef3_theta0, fef3_delta)"),
            ),
            Algebraic(
                "u_drop", "V", "brush/commutator drop (FEF2 + FEF3 * g)", E("FEF2 + FEF3 * g_c")
            ),
            Algebraic("u_in", "V", "voltage at the winding u_el - u_drop", E("u_el - u_drop")),
            Algebraic("tau_m", "N*m", "motor torque k*i_a", E("k_m * i_a")),
            Algebraic(
                "k_v", "N*m*s/rad", "viscous coefficient (FMF1: k_r -> k_r + dk_r)", E("k_r + FMF1")
            ),
            Algebraic(
                "tau_f",
                "N*m",
                "Stribeck friction, eq. 4 (FMF2: tau_C -> tau_C + dtau_C)",
                E(
                    "(tau_C + FMF2 + tau_S * exp(-(omega / omega_C) ** 2)) * tanh(omega / eps)"
                    " + k_v * omega"
                ),
            ),
            Algebraic("J_eff", "kg*m^2", "effective inertia (FMF3: J -> J + dJ)", E("J + FMF3")),
            Algebraic(
                "g_p",
                "1",
                "periodic-disturbance sector gate",
                E("gate(theta, fmf4_theta0, fmf4_delta)"),
            ),
            Algebraic("M_p", "N*m", "angle-dependent disturbance torque (FMF4)", E("FMF4 * g_p")),
            Algebraic(
                "P_cu",
                "W",
                "copper loss in the winding: i_a^2 (R_a less the share of R_c outside it)",
                # at chi_w = 1 the share is exactly 0: the same bits as i_a^2 R_a (written as
                # R_a * share with a division it cost the engine about 5 % a step)
                E("i_a ** 2 * (R_a - (1 - chi_w) * R_c)"),
            ),
            Algebraic(
                "P_h", "W", "mechanical loss heating the housing", E("eta_h * k_v * omega ** 2")
            ),
        ),
        states=(
            State("i_a", "A", "armature current, eq. 2", E("(u_in - R_a * i_a - e_b) / L")),
            State(
                "omega",
                "rad/s",
                "angular velocity, eq. 3",
                E("(tau_m - M_L - M_p - tau_f) / J_eff"),
            ),
            State("theta", "rad", "rotor angle, d theta/dt = omega", E("omega")),
            State("T_w", "K", "winding temperature, eq. 6", E("(P_cu - (T_w - T_h) / R_wh) / C_w")),
            State(
                "T_h",
                "K",
                "housing temperature, eq. 7",
                E("(P_h + (T_w - T_h) / R_wh - (T_h - T_a) / R_ha) / C_h"),
            ),
        ),
        faults=(
            FaultDef(
                "FEF1", "armature resistance increase R0 -> R0 + dR", "R_c", "ohm", relative_to="R0"
            ),
            FaultDef("FEF2", "brush/commutator voltage drop", "u_drop", "V"),
            FaultDef(
                "FEF3",
                "localized commutator drop dV_s * g(theta)",
                "u_drop",
                "V",
                shape={"theta0": "fef3_theta0", "delta": "fef3_delta"},
            ),
            FaultDef(
                "FEF4",
                "partial demagnetisation k -> k - dk",
                "k_m",
                "V*s/rad",
                relative_to="k",
                limit=("k", 1.0),
            ),
            FaultDef(
                "FMF1",
                "increased viscous friction k_r -> k_r + dk_r",
                "k_v",
                "N*m*s/rad",
                relative_to="k_r",
            ),
            FaultDef(
                "FMF2",
                "increased Coulomb friction tau_C -> tau_C + dtau_C",
                "tau_f",
                "N*m",
                relative_to="tau_C",
            ),
            FaultDef("FMF3", "inertia change J -> J + dJ", "J_eff", "kg*m^2", relative_to="J"),
            FaultDef(
                "FMF4",
                "periodic disturbance torque dM_p * g(theta)",
                "M_p",
                "N*m",
                sign="any",
                shape={"theta0": "fmf4_theta0", "delta": "fmf4_delta"},
            ),
        ),
        sensors=(
            Sensor("u", "u_el", 10_000.0, 0.05, "V"),
            Sensor("i", "i_a", 10_000.0, 0.02, "A"),
            Sensor("theta", "theta", 1_000.0, 0.002, "rad", quantum=enc),
            Sensor("omega", "omega", 1_000.0, 0.5, "rad/s"),
            Sensor("T_h", "T_h", 1_000.0, 1.0, "K"),
        ),
        loops=(
            Loop(
                "u_el",
                "theta",
                # the design model: R0 J / k [V s^2/rad] (inertia), k [V s/rad] (back-EMF)
                feedforward={"acceleration": E("R0 * J / k"), "velocity": E("k")},
            ),
        ),
        initial=ambient_start,
        stiff_probes=_stiff_probes,
        roles={"load": "M_L", "ambient": "T_a"},
        uncertain=UNCERTAIN,
        gates=("g_c", "g_p"),
        # estimation from logs: the hand-written reduced model is the fast path; the generic
        # estimator (replaying the log's voltage) fits the current, the speed and the housing
        # temperature (the angle integrates the speed: replayed open loop it drifts), the
        # current and the speed taken from the log (decoupled: their equations in integral form)
        estimation=Estimation(
            channels=("i", "omega", "T_h"),
            report=("T_w",),
            reduced_model="counterfault.plants.dc_motor_abduction",
            substitute=("i", "omega"),
            # chi_w (the winding's share of R0) is neither drawn by a robustness study nor
            # fitted here: the reduced model fits it (its TOLERANCES); given a prior here, the
            # decoupled fit of a fault with its onset to find stopped in a valley of chi_w
            # (onset 205 s for 200 s, chi_w 1.09, the current's RMS residual 5.6)
        ),
        symptoms=SYMPTOMS,
        panels=(
            Panel("angle [rad]", (("ref", "reference"), ("theta_meas", "measured"))),
            Panel("current [A]", (("i_meas", "measured"), ("i_a", "true"))),
            Panel("voltage [V]", (("u_el", "u_el"),)),
            Panel(
                "temperature [degC]",
                (("T_w", "winding (model)"), ("T_h", "housing")),
                offset=ZERO_C,
            ),
        ),
        summary={
            "max_Tw_C": ("max", "T_w", ZERO_C),
            "max_Th_C": ("max", "T_h", ZERO_C),
            "rms_current_A": ("rms", "i_a", 0.0),
        },
    )
