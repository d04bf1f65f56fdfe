"""Simulation results: decimated trajectories, streamed reductions and final states per world."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np

from counterfault.scm.interventions import World
from counterfault.scm.model import Plant

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd


_HINT = ".frame(world), .to_pandas(), .to_xarray(), .summary(world), .plot(world)"


@dataclass(frozen=True)
class BatchResult:
    """What one batch run produced.

    ``records[w, c, j]`` is channel ``channels[c]`` of world ``w`` at ``time[j]`` (SI units:
    states, the actuators' commands, ``<sensor>_meas`` measurements as last sampled), for the
    first ``records.shape[0]`` worlds (all, unless the call recorded fewer:
    ``simulate(record_worlds=...)``); ``shared``
    gives the exogenous inputs and ``ref`` at the same times, once for all worlds (evaluated
    from the profiles when first asked for, so a long run does not hold them);
    ``reductions[name][w]`` the streamed reductions; ``sample_counts`` how many samples each
    sensor (and the controller) took; ``final_state`` the state at the end, from which a new
    run can start.  Data only: :func:`counterfault.report.figures.trajectory_figure` draws it.
    """

    plant: Plant
    worlds: tuple[World, ...]
    dt: float
    t0: float
    duration: float
    channels: tuple[str, ...]
    time: np.ndarray
    records: np.ndarray | None
    exogenous_channels: Mapping[str, Any]
    reference: Any
    control_divisor: int
    reductions: Mapping[str, np.ndarray]
    sample_counts: Mapping[str, int]
    final_state: Mapping[str, np.ndarray]
    controller_state: Mapping[str, np.ndarray]
    stiffest_dt_max: float
    closed_loop: bool = True
    loop_references: Mapping[str, Any] = field(default_factory=dict)

    @cached_property
    def shared(self) -> dict[str, np.ndarray]:
        """Exogenous inputs (held over each step) and the reference (held over each control
        period) at the recording times."""
        out = {name: prof(self.time) for name, prof in self.exogenous_channels.items()}
        k = np.round(self.time / self.dt).astype(np.int64)
        held = (k // self.control_divisor) * self.control_divisor * self.dt
        out["ref"] = self.reference(held)
        if len(self.loop_references) > 1:
            for sensor, prof in self.loop_references.items():
                out[f"ref_{sensor}"] = prof(held)
        return out

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(w.name for w in self.worlds)

    def index(self, world: str | int) -> int:
        """The position of a world in the batch.

        Parameters
        ----------
        world : str or int
            The world's name, or its index (negative from the end).

        Returns
        -------
        int
            Its index in ``worlds``.

        Raises
        ------
        KeyError
            No such world; the message lists the worlds (or the index range).

        Examples
        --------
        >>> import counterfault as cf
        >>> cf.simulate("overheating", duration=0.1).index("factual")
        0
        """
        if isinstance(world, int):
            n = len(self.worlds)
            if not -n <= world < n:
                raise KeyError(f"no world {world}: {n} worlds, indices 0..{n - 1}")
            return world % n
        try:
            return self.names.index(world)
        except ValueError:
            raise KeyError(f"no world {world!r}; worlds: {list(self.names)}") from None

    def recorded(self, world: str | int) -> bool:
        """Whether ``world``'s trajectory was recorded.

        Parameters
        ----------
        world : str or int
            The world's name or index.

        Returns
        -------
        bool
            False with ``record_rate=None``, or for a world after ``record_worlds``.

        Examples
        --------
        >>> import counterfault as cf
        >>> cf.simulate("overheating", duration=0.1, record_rate=None).recorded(0)
        False
        """
        return self.records is not None and self.index(world) < self.records.shape[0]

    def _row(self, world: str | int) -> int:
        if self.records is None:
            raise ValueError("nothing was recorded (record_rate=None)")
        w = self.index(world)
        if w >= self.records.shape[0]:
            n = self.records.shape[0]
            raise ValueError(
                f"world {self.names[w]!r} was not recorded: the call recorded its first {n}"
                f" world(s), {list(self.names[:n])} (record_worlds)"
            )
        return w

    def channel(self, name: str, world: str | int = 0) -> np.ndarray:
        """One recorded channel of one world.

        Parameters
        ----------
        name : str
            A channel (``T_w``, ``omega_meas``) or a shared input (``ref``, ``M_L``).
        world : str or int, default 0
            The world's name or index.

        Returns
        -------
        numpy.ndarray
            Its values at :attr:`time`, in the unit of :attr:`units`.

        Raises
        ------
        KeyError
            An unknown channel (the message lists them) or world.
        ValueError
            The world was not recorded.

        Examples
        --------
        >>> import counterfault as cf
        >>> cf.simulate("overheating", duration=0.1).channel("T_w").shape
        (100,)
        """
        w = self._row(world)
        if name in self.shared:
            return self.shared[name]
        if name not in self.channels:
            raise KeyError(
                f"no channel {name!r}; channels: {list(self.channels) + list(self.shared)}"
            )
        return self.records[w, self.channels.index(name)]

    def frame(self, world: str | int = 0) -> pd.DataFrame:
        """The recorded trajectory of one world (what ``counterfault simulate`` writes).

        Parameters
        ----------
        world : str or int, default 0
            The world's name or index.

        Returns
        -------
        pandas.DataFrame
            Column ``t`` [s] and one column per channel and shared input, SI units
            (temperatures in K; ``frame.attrs["units"]``); it reads back as a log.

        Raises
        ------
        ValueError
            The world was not recorded.

        Examples
        --------
        >>> import counterfault as cf
        >>> cf.simulate("overheating", duration=0.1).frame().columns[0]
        't'
        """
        import pandas as pd

        w = self._row(world)
        data = {"t": self.time}
        for c, name in enumerate(self.channels):
            data[name] = self.records[w, c]
        data.update(self.shared)
        df = pd.DataFrame(data)
        df.attrs["units"] = self.units
        return df

    @property
    def units(self) -> dict[str, str]:
        """The unit of every channel (SI: states, inputs and the actuators' commands as the
        plant declares them, ``<sensor>_meas`` and ``ref`` in the sensor's unit; ``t`` in s;
        temperatures in K)."""
        p = self.plant
        out = {"t": "s"}
        out.update({s.name: s.unit for s in p.states})
        out.update({u.name: u.unit for u in p.inputs})
        out.update({a.name: a.unit for a in p.algebraics})
        out.update({f"{s.name}_meas": s.unit for s in p.sensors})
        out["ref"] = p.sensor(p.controlled).unit
        for s in p.sensors:
            out[f"ref_{s.name}"] = s.unit
        names = set(self.channels) | set(self.shared) | {"t"}
        return {k: v for k, v in out.items() if k in names}

    def _recorded_rows(self, worlds: Any) -> list[int]:
        if self.records is None:
            raise ValueError("nothing was recorded (record_rate=None)")
        if worlds is None:
            return list(range(self.records.shape[0]))
        if isinstance(worlds, (str, int)):
            worlds = [worlds]
        if not isinstance(worlds, (list, tuple)):
            raise TypeError(
                "worlds must be a world name or index, a list of them, or None (every recorded"
                f" world), got {type(worlds).__name__}"
            )
        return [self._row(w) for w in worlds]

    def to_pandas(self, worlds: Any = None) -> pd.DataFrame:
        """The recorded trajectories of several worlds as one long frame.

        Parameters
        ----------
        worlds : str, int or list of them, optional
            The worlds (names or indices); default every recorded world.

        Returns
        -------
        pandas.DataFrame
            Indexed by (``world``, ``t`` [s]); one column per channel (true states, the
            actuators' commands, ``<sensor>_meas``, exogenous inputs, ``ref``), SI units
            (temperatures in K) listed in ``frame.attrs["units"]``.  ``.reset_index()``
            gives the long form with ``world`` and ``t`` columns.

        Raises
        ------
        ValueError
            Nothing recorded, or a world that was not recorded.
        KeyError
            An unknown world (the message lists the worlds).

        Examples
        --------
        >>> import counterfault as cf
        >>> df = cf.simulate("overheating", duration=0.5).to_pandas()
        >>> df.index.names
        FrozenList(['world', 't'])
        """
        import pandas as pd

        rows = self._recorded_rows(worlds)
        records = self.records
        assert records is not None  # _recorded_rows refuses a batch without records
        n = len(self.time)
        data: dict[str, Any] = {}
        for c, name in enumerate(self.channels):
            data[name] = np.concatenate([records[w, c] for w in rows])
        for name, v in self.shared.items():
            data[name] = np.tile(v, len(rows))
        index = pd.MultiIndex.from_arrays(
            [np.repeat([self.names[w] for w in rows], n), np.tile(self.time, len(rows))],
            names=["world", "t"],
        )
        df = pd.DataFrame(data, index=index)
        df.attrs["units"] = self.units
        df.attrs["temperatures"] = "K (SI), as every trajectory"
        return df

    def to_xarray(self, worlds: Any = None) -> Any:
        """The recorded trajectories as an :class:`xarray.Dataset` over world and time.

        Parameters
        ----------
        worlds : str, int or list of them, optional
            The worlds (names or indices); default every recorded world.

        Returns
        -------
        xarray.Dataset
            Dimensions ``world`` and ``t`` [s]; each channel a variable over (world, t), the
            shared inputs and ``ref`` over t alone; ``ds[name].attrs["units"]`` (SI,
            temperatures in K).

        Raises
        ------
        ImportError
            xarray is not installed (``pip install 'counterfault[xarray]'``).

        Examples
        --------
        >>> import counterfault as cf
        >>> ds = cf.simulate("overheating", duration=0.5).to_xarray()  # doctest: +SKIP
        >>> ds["T_w"].dims                                             # doctest: +SKIP
        ('world', 't')
        """
        try:
            import xarray as xr
        except ImportError:
            raise ImportError(
                "to_xarray needs xarray: pip install 'counterfault[xarray]'"
            ) from None
        rows = self._recorded_rows(worlds)
        records = self.records
        assert records is not None  # _recorded_rows refuses a batch without records
        units = self.units
        data: dict[str, Any] = {
            name: (("world", "t"), records[rows, c], {"units": units.get(name, "")})
            for c, name in enumerate(self.channels)
        }
        for name, v in self.shared.items():
            data[name] = (("t",), v, {"units": units.get(name, "")})
        return xr.Dataset(
            data,
            coords={
                "world": [self.names[w] for w in rows],
                "t": ("t", self.time, {"units": "s"}),
            },
            attrs={"plant": self.plant.name, "dt_s": self.dt, "temperatures": "K (SI)"},
        )

    def plot(self, world: str | int = 0, *, ax: Any = None, path: Any = None) -> Any:
        """The panels the plant declares for one recorded world.

        Parameters
        ----------
        world : str or int, default 0
            The world (name or index).
        ax : sequence of matplotlib Axes, optional
            One Axes per panel to draw into (default: a new figure).
        path : str or os.PathLike, optional
            Also save the figure there.

        Returns
        -------
        matplotlib.figure.Figure
            The figure (built without pyplot: the session's backend is unchanged).

        Raises
        ------
        ValueError
            The world was not recorded, or ``ax`` holds the wrong number of Axes.

        Examples
        --------
        >>> import counterfault as cf
        >>> fig = cf.simulate("overheating", duration=0.5).plot()
        >>> len(fig.axes)
        4
        """
        from counterfault.display.plots import saved, trajectory_plot

        return saved(trajectory_plot(self, world, ax=ax), path)

    def _tables(self) -> list[Any]:
        from counterfault.display.text import Table, fmt_number

        rows = []
        for w, world in enumerate(self.worlds):
            faults = ", ".join(f"{f.id}={fmt_number(f.magnitude)}" for f in world.faults) or "-"
            fin = self.final(w)
            rows.append(
                [world.name, faults, "yes" if self.recorded(w) else "no"]
                + [fmt_number(fin[s]) for s in self.plant.state_names]
            )
        head = ["world", "faults", "recorded"] + [
            f"{s} end [{self.units.get(s, '')}]" for s in self.plant.state_names
        ]
        return [Table(head, rows)]

    def _header(self) -> str:
        return (
            f"BatchResult of {self.plant.name}: {len(self.worlds)} world(s), {self.duration:g} s"
            f" at dt = {self.dt:g} s, {len(self.time)} recorded times, channels"
            f" {', '.join(self.channels)}"
        )

    def __repr__(self) -> str:
        from counterfault.display.text import short_text

        return short_text(self._header(), self._tables(), _HINT)

    def _repr_html_(self) -> str:
        from counterfault.display.text import html_block

        return html_block(self._header(), self._tables(), _HINT)

    def final(self, world: str | int = 0) -> dict[str, float]:
        """The state of one world at the end of the run.

        Parameters
        ----------
        world : str or int, default 0
            The world's name or index.

        Returns
        -------
        dict of str to float
            Each state's value [SI], from which a new run can start.

        Examples
        --------
        >>> import counterfault as cf
        >>> sorted(cf.simulate("overheating", duration=0.1).final())[:2]
        ['T_h', 'T_w']
        """
        w = self.index(world)
        return {k: float(v[w]) for k, v in self.final_state.items()}

    def summary(self, world: str | int = 0) -> dict[str, Any]:
        """Key figures of one world (``summary.json`` of ``counterfault simulate``).

        Parameters
        ----------
        world : str or int, default 0
            The world's name or index.

        Returns
        -------
        dict
            The world's name, fault magnitudes, dt, duration, final state and the figures the
            plant declares (``Plant.summary``: a key ending in ``_C`` is in degC), and the RMS
            tracking error of the controlled output.

        Examples
        --------
        >>> import counterfault as cf
        >>> cf.simulate("overheating", duration=0.1).summary()["world"]
        'factual'
        """
        w = self.index(world)
        out: dict[str, Any] = {
            "world": self.names[w],
            "faults": {f.id: f.magnitude for f in self.worlds[w].faults},
            "dt": self.dt,
            "duration": self.duration,
            "final_state": self.final(w),
        }
        if self.recorded(w):
            # what the plant asks for (plant.summary: key -> (max | rms, channel, offset)),
            # and the RMS tracking error of the first loop's measured signal
            ch = set(self.channels) | set(self.shared)
            for key, (kind, name, offset) in self.plant.summary.items():
                if name in ch:
                    x = self.channel(name, w)
                    v = np.max(x) if kind == "max" else np.sqrt(np.mean(x**2))
                    out[key] = float(v) - offset
            sensor = self.plant.sensor(self.plant.controlled)
            meas = f"{sensor.name}_meas"
            if self.closed_loop and meas in ch:
                e = self.channel("ref", w) - self.channel(meas, w)
                out[f"rmse_{sensor.name}_meas_{sensor.unit}"] = float(np.sqrt(np.mean(e**2)))
        return out
