"""Controllers: components that close a plant's loops, with a named interface to the kernel.

A plant declares its loops (:class:`counterfault.scm.model.Loop`: the actuator input, the
controlled sensor, the feed-forward design model).  A controller component closes one loop;
what the compiled kernel needs from it is one :class:`LoopGains` record (named fields, packed
in :data:`LoopGains.FIELDS` order), and the law itself is a compiled function of
:mod:`counterfault.control.laws` that the kernel calls by name.  The same :class:`PIController`
closes the motor's position loop (volts from the measured angle) and a tank's level loop
(pump flow from the measured level).

The discrete PI law runs at the controlled sensor's rate on the *measured* signal:

    e_k = r(t_k) - y_meas(t_k)
    u_k = sat(kp e_k + I_k + k_acc r''(t_k) + k_vel r'(t_k), [u_min, u_max])
    I_{k+1} = clip(I_k + ki Ts e_k, [u_min, u_max])   unless saturated and e_k pushes further out

(clamping anti-windup).  The command is held over the next control period.  Feed-forward
gains come from the plant's design model evaluated with the *nominal* parameters, so every
world runs the same law (for the motor: inertia feed-forward k_acc = R0 J / k [V s^2/rad], on
by default; back-EMF feed-forward k_vel = k [V s/rad], optional).

A run starts with the integrator at ``integrator0`` (default 0) and the command at 0, or, with
an initial actuator value ``u0``, at an operating point: the actuator holds ``u0`` at t0 (the
plant's initial-state rules read it there), and the integrator is set at the first control
tick so that the first command is ``u0`` in every world, whatever its first measurement
(a *bumpless* start: I_0 = u0 - kp e_0 - k_acc r''(t0) - k_vel r'(t0)).  Each loop of a plant
has its own controller (its own law, gains, limits and start).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import astuple, dataclass, fields
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from counterfault.control.profiles import Constant, Profile

if TYPE_CHECKING:  # pragma: no cover
    from counterfault.scm.model import Loop


@dataclass(frozen=True)
class LoopGains:
    """What the kernel reads of one loop's controller (one row of its gain table).

    ``kp`` [actuator unit / signal unit], ``ki`` [actuator unit / (signal unit s)],
    ``k_acc`` and ``k_vel`` the feed-forward gains, ``u_min`` / ``u_max`` the actuator limits,
    ``closed`` 1.0 for the PI law, 0.0 for the open-loop command profile; ``u0`` the initial
    actuator value and ``bumpless`` 1.0 where the kernel sets the integrator at the run's
    first control tick so that the first command is ``u0`` (0.0: the integrator starts where
    the engine put it); ``clamp`` 1.0 for clamping anti-windup, 0.0 for none.
    """

    kp: float
    ki: float
    k_acc: float
    k_vel: float
    u_min: float
    u_max: float
    closed: float
    u0: float = 0.0
    bumpless: float = 0.0
    clamp: float = 1.0

    FIELDS: ClassVar[tuple[str, ...]] = ()

    def row(self) -> np.ndarray:
        return np.array(astuple(self), dtype=float)

    @classmethod
    def index(cls, name: str) -> int:
        """The column of field ``name`` in the kernel's gain table."""
        return cls.FIELDS.index(name)


LoopGains.FIELDS = tuple(f.name for f in fields(LoopGains))


#: the anti-windup schemes of :class:`PIController`
ANTI_WINDUP = ("clamping", "none")


def _limits(u_max: float, u_min: float | None) -> tuple[float, float]:
    lo = -u_max if u_min is None else u_min
    if not (math.isfinite(u_max) and u_max > 0):
        raise ValueError(f"controller.u_max must be a finite number > 0, got {u_max!r}")
    if not (math.isfinite(lo) and lo < u_max):
        raise ValueError(f"controller.u_min must be finite and < u_max, got {u_min!r}")
    return lo, u_max


def _check_u0(u0: float | None, lo: float, hi: float) -> None:
    if u0 is not None and not (math.isfinite(u0) and lo <= u0 <= hi):
        raise ValueError(
            f"controller.u0 must be a finite number within the actuator limits [{lo:g}, {hi:g}],"
            f" got {u0!r}"
        )


@dataclass(frozen=True)
class PIController:
    """PI control with feed-forward and saturation; ``u_min`` defaults to ``-u_max``.

    Gains in actuator units per unit of the controlled signal (the motor: V/rad, V/(rad s)).
    ``u0`` [actuator unit]: the initial actuator value, with a bumpless start (module doc);
    ``integrator0`` [actuator unit]: the integrator's initial value instead (default 0); give
    one or neither.  ``anti_windup``: ``"clamping"`` (no integration while saturated and
    pushing further out, the integrator kept within the limits) or ``"none"`` (it winds up).
    """

    kp: float = 6.0
    ki: float = 60.0
    u_max: float = 24.0
    inertia_feedforward: bool = True
    velocity_feedforward: bool = False
    u_min: float | None = None
    u0: float | None = None
    integrator0: float | None = None
    anti_windup: str = "clamping"

    def __post_init__(self) -> None:
        if self.anti_windup not in ANTI_WINDUP:
            raise ValueError(
                f"controller.anti_windup must be one of {list(ANTI_WINDUP)},"
                f" got {self.anti_windup!r}"
            )
        if not (math.isfinite(self.kp) and self.kp > 0):
            raise ValueError(f"controller.kp must be a finite number > 0, got {self.kp!r}")
        if not (math.isfinite(self.ki) and self.ki >= 0):
            raise ValueError(f"controller.ki must be a finite number >= 0, got {self.ki!r}")
        lo, hi = _limits(self.u_max, self.u_min)
        _check_u0(self.u0, lo, hi)
        if self.integrator0 is not None:
            if self.u0 is not None:
                raise ValueError(
                    "controller: give u0 (a bumpless start at that command) or integrator0,"
                    " not both"
                )
            if not math.isfinite(self.integrator0):
                raise ValueError(
                    f"controller.integrator0 must be a finite number, got {self.integrator0!r}"
                )

    @property
    def initial_command(self) -> float:
        """The actuator's value at the start [actuator unit] (0 unless ``u0`` is given)."""
        return 0.0 if self.u0 is None else float(self.u0)

    @property
    def initial_integrator(self) -> float:
        """The integrator the engine starts with (a bumpless start replaces it in the kernel)."""
        return 0.0 if self.integrator0 is None else float(self.integrator0)

    def gains(self, loop: Loop, nominal: Mapping[str, float]) -> LoopGains:
        """The kernel's record for ``loop``, feed-forward from the nominal design model."""
        lo, hi = _limits(self.u_max, self.u_min)
        k_acc = loop.feedforward_gain("acceleration", nominal) if self.inertia_feedforward else 0.0
        k_vel = loop.feedforward_gain("velocity", nominal) if self.velocity_feedforward else 0.0
        bumpless = 0.0 if self.u0 is None else 1.0
        clamp = 1.0 if self.anti_windup == "clamping" else 0.0
        return LoopGains(
            self.kp, self.ki, k_acc, k_vel, lo, hi, 1.0, self.initial_command, bumpless, clamp
        )


@dataclass(frozen=True)
class OpenLoop:
    """Open-loop actuator command ``command(t)`` (in the actuator's unit), clipped to
    [u_min, u_max].  ``u0``: the actuator's value at t0 that the plant's initial-state rules
    read (default 0; the command profile drives it from the first control tick on)."""

    command: Profile = Constant(24.0)
    u_max: float = 24.0
    u_min: float | None = None
    u0: float | None = None

    def __post_init__(self) -> None:
        lo, hi = _limits(self.u_max, self.u_min)
        _check_u0(self.u0, lo, hi)

    @property
    def voltage(self) -> Profile:
        """The command profile under the motor's name for it (the armature voltage)."""
        return self.command

    @property
    def initial_command(self) -> float:
        return 0.0 if self.u0 is None else float(self.u0)

    @property
    def initial_integrator(self) -> float:
        return 0.0

    def gains(self, loop: Loop, nominal: Mapping[str, float]) -> LoopGains:
        lo, hi = _limits(self.u_max, self.u_min)
        return LoopGains(0.0, 0.0, 0.0, 0.0, lo, hi, 0.0, self.initial_command, 0.0)


Controller = PIController | OpenLoop
