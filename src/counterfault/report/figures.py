"""Figures: trajectories of one world, and factual-vs-counterfactual overlays (paper Figs. 2-3)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from counterfault.responsibility.analysis import Explanation
    from counterfault.sim.result import BatchResult


def _figure(figsize: tuple[float, float]) -> Any:
    """A new figure outside pyplot (the session's matplotlib backend stays as it is)."""
    from matplotlib.figure import Figure

    return Figure(figsize=figsize)


def trajectory_figure(res: BatchResult, path: str | Path, world: int | str = 0) -> Path:
    """The panels the plant declares (``Plant.panels``) for one world, written to ``path``
    (the figure itself: ``res.plot(world)``)."""
    from counterfault.display.plots import saved, trajectory_plot

    path = Path(path)
    saved(trajectory_plot(res, world), path)
    return path


def comparison_figure(ex: Explanation, path: str | Path) -> Path:
    """Factual against counterfactual worlds, in the panels of the plant's symptom set,
    written to ``path`` (the figure itself: ``ex.plot()``)."""
    from counterfault.display.plots import comparison_plot, saved

    path = Path(path)
    saved(comparison_plot(ex), path)
    return path


def graph_figure(g, path: Path) -> Path:
    """The causal graph, laid out by kind (inputs/faults, algebraics, states)."""
    import networkx as nx

    # inputs and faults on the left, algebraics by depth of their algebraic parents, states
    # on the right
    kind = nx.get_node_attributes(g, "kind")
    alg = g.subgraph([n for n in g if kind[n] == "algebraic"])
    depth: dict[str, int] = {}
    for n in nx.topological_sort(alg):
        depth[n] = 1 + max((depth[p] for p in alg.predecessors(n)), default=0)
    last = max(depth.values(), default=0) + 1
    # the loops after the states: sensors, then controllers (whose edges run back to the
    # actuators on the left)
    after = {"state": last, "sensor": last + 1, "controller": last + 2}
    for n in g:
        g.nodes[n]["layer"] = depth.get(n, after.get(kind[n], 0))
    pos = nx.multipartite_layout(g, subset_key="layer", align="vertical")
    colors = {
        "fault": "#e06666",
        "input": "#93c47d",
        "parameter": "#cccccc",
        "algebraic": "#ffd966",
        "state": "#6fa8dc",
        "sensor": "#b4a7d6",
        "controller": "#f6b26b",
    }
    fig = _figure((14, 8))
    ax = fig.subplots()
    nx.draw_networkx(
        g,
        pos,
        ax=ax,
        node_color=[colors[g.nodes[n]["kind"]] for n in g.nodes],
        node_size=900,
        font_size=8,
        arrowsize=10,
        edge_color="#555555",
        width=0.8,
        connectionstyle="arc3,rad=0.08",
    )
    ax.set_axis_off()
    ax.set_title(f"causal graph of {g.graph.get('name', '')} (derived from the mechanisms)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def to_dot(g) -> str:
    """The graph in Graphviz DOT (pydot is not a dependency; the format is this simple)."""
    shapes = {
        "state": "box",
        "algebraic": "ellipse",
        "input": "diamond",
        "fault": "octagon",
        "parameter": "plaintext",
        "sensor": "invhouse",
        "controller": "doublecircle",
    }
    lines = [f'digraph "{g.graph.get("name", "plant")}" {{', "  rankdir=LR;"]
    for n, d in g.nodes(data=True):
        lines.append(f'  "{n}" [shape={shapes[d["kind"]]}, tooltip="{d.get("doc", "")}"];')
    for a, b in g.edges:
        lines.append(f'  "{a}" -> "{b}";')
    lines.append("}")
    return "\n".join(lines) + "\n"


def robustness_figure(res, path: Path, case: Any) -> Path:
    """Distributions over the runs of a study: the factual world's headline score and its drop
    under each removal, with the limits the verdicts use (the plant's symptom set says which:
    ``study_figure``; ``case`` is the study's case)."""
    t = res.table
    sym = case.plant.symptoms
    spec = sym.study_figure(case.settings, sym.scored_events(case.symptoms))
    drops = [c for c in t.columns if c.startswith(f"{spec.drop}[")]
    n = 1 + len(drops)
    fig = _figure((4.2 * n, 3.6))
    ax = np.atleast_1d(fig.subplots(1, n))
    ax[0].hist(t[f"{spec.score}[factual]"].dropna(), bins=20, color="#6fa8dc")
    if spec.limit is not None:
        ax[0].axvline(spec.limit[0], color="red", ls="--", lw=1, label=spec.limit[1])
        ax[0].legend(fontsize=8)
    ax[0].set_xlabel(spec.score_label)
    ax[0].set_ylabel("runs")
    for a, c in zip(ax[1:], drops, strict=True):
        a.hist(t[c].dropna(), bins=20, color="#93c47d")
        if spec.drop_line is not None:
            a.axvline(spec.drop_line[0], color="orange", ls="--", lw=1, label=spec.drop_line[1])
            a.legend(fontsize=8)
        a.set_xlabel(spec.drop_label.format(c[len(spec.drop) + 1 : -1]))
    ok = int(t["success"].sum())
    fig.suptitle(f"{res.scenario} ({res.mode}, +-{res.spread:.0%}): {ok}/{res.runs} runs succeed")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path
