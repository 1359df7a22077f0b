"""Gauss-Seidel ordering of one tick's data exchange from the declared output dependencies.

The graph has one node per exchanged variable: an *output* node per connection source that is
read from its FMU, an *input* node per input the master sets.  Edges:

* output -> input along every connection (SSD ``ssd:Connection``);
* input -> output inside a component when the output depends on that input at the same instant
  (FMI 3.0 Sec. 2.4.8 ``<Output dependencies=...>``, FMI 2.0 Sec. 2.2.8
  ``<Outputs><Unknown dependencies=...>``; no ``dependencies`` attribute = all inputs).

A topological order of this graph is a valid Gauss-Seidel sequence: every input is set from
values of the *same* tick, so a chain A -> B -> C propagates within one tick instead of one tick
per connection (Jacobi).  A cycle is a true algebraic loop -- nothing can be set before it is
computed -- and is refused with the loop spelled out.

Nodes are grouped into levels (longest path from a source); within a level no node depends on
another, so the level's gets of one component (and its sets) become ONE batched FMI call.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from graphlib import CycleError, TopologicalSorter

from flexobs.cosim.description import FmuDescription
from flexobs.cosim.ssp import Connection, Endpoint
from flexobs.errors import SSPError

__all__ = ["Step", "Schedule", "build_schedule"]

Node = tuple[str, Endpoint]  # ("get" | "set", endpoint)


@dataclass(frozen=True)
class Step:
    """One batched action of a tick: get outputs from or set inputs of one component."""

    action: str  # "get" or "set"
    component: str
    variables: tuple[str, ...]

    def __str__(self) -> str:
        names = ", ".join(f"{self.component}.{v}" for v in self.variables)
        return f"{self.action} {names}"


@dataclass(frozen=True)
class Schedule:
    """The ordered steps of one tick's exchange."""

    steps: tuple[Step, ...]

    def __str__(self) -> str:
        return "\n".join(f"{i}. {s}" for i, s in enumerate(self.steps, 1))


def build_schedule(
    fmus: Mapping[str, FmuDescription],
    connections: Sequence[Connection],
    overridden: Iterable[Endpoint] = (),
) -> Schedule:
    """Order the exchange of one tick.

    ``overridden`` endpoints take their values from given samples: an overridden output is not
    read from its FMU (and depends on nothing); an overridden input is set from the samples, so
    its connection (if any) is cut.
    """
    over = set(overridden)
    order = list(fmus)  # component order of the SSD, for deterministic batching
    succ: dict[Node, list[Node]] = {}

    def add(n: Node) -> None:
        succ.setdefault(n, [])

    for e in over:
        if fmus[e.component].variables[e.variable].causality == "input":
            add(("set", e))
    for c in connections:
        if c.target in over:
            continue
        dst: Node = ("set", c.target)
        add(dst)
        if c.source in over:
            continue
        src: Node = ("get", c.source)
        add(src)
        succ[src].append(dst)
    # feed-through inside each component, as declared in ModelStructure
    by_comp: dict[str, tuple[list[Endpoint], list[Endpoint]]] = {}
    for kind, e in succ:
        gets, sets = by_comp.setdefault(e.component, ([], []))
        (gets if kind == "get" else sets).append(e)
    for comp, (gets, sets) in by_comp.items():
        set_names = {e.variable for e in sets}
        for out in gets:
            for inp in fmus[comp].depends_on(out.variable):
                if inp in set_names:
                    succ[("set", Endpoint(comp, inp))].append(("get", out))

    steps: list[Step] = []
    for batch in _levels(succ):
        for action in ("get", "set"):
            for comp in order:
                names = tuple(
                    sorted(e.variable for a, e in batch if a == action and e.component == comp)
                )
                if names:
                    steps.append(Step(action, comp, names))
    return Schedule(tuple(steps))


def _levels(succ: Mapping[Node, list[Node]]) -> list[list[Node]]:
    """The nodes by level: level 0 depends on nothing, level i + 1 on levels <= i alone.

    The batches of :meth:`graphlib.TopologicalSorter.get_ready`, marking each batch done at
    once, are exactly these levels (the longest path from a source).  A cycle is an algebraic
    loop, refused with the loop spelled out.
    """
    graph: TopologicalSorter[Node] = TopologicalSorter()
    for n, nexts in succ.items():
        graph.add(n)
        for m in nexts:
            graph.add(m, n)
    try:
        graph.prepare()
    except CycleError as e:
        loop = e.args[1][:-1]  # [n0, n1, ..., n0]: each node a successor of the previous one
        raise SSPError(
            f"algebraic loop: {_describe(loop)}; break it with a delay "
            f"or declare the true output dependencies in ModelStructure"
        ) from None
    levels = []
    while graph.is_active():
        batch = list(graph.get_ready())
        graph.done(*batch)
        levels.append(batch)
    return levels


def _describe(loop: list[Node]) -> str:
    """``A.y -> B.u -> B.z -> A.x -> A.y``, starting at an output for readability."""
    starts = [i for i, (a, _) in enumerate(loop) if a == "get"] or list(range(len(loop)))
    k = min(starts, key=lambda i: str(loop[i][1]))  # deterministic: the first output by name
    ring = loop[k:] + loop[:k]
    return " -> ".join(str(e) for _, e in ring + ring[:1])
