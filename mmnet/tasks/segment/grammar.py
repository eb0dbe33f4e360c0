"""The order constraints of 'making cereal', as a label network for the composite HMM.

The paper (section VII-C) proposes, as future work, "constraints in the transition matrix (i.e. open milk
box cannot happen after pour milk as the box is already open)". A first-order matrix between labels cannot
say this once garbage may come between two sub-actions, so the constraint is a finite-state automaton
instead: its state is the stage of each box, ``closed -> open -> poured -> closed again``; from a stage a
box can be opened (closed), poured (open or poured: pouring may pause and resume) or closed (poured).
Garbage is allowed in every state and changes nothing. Every state is final: a subject may leave a box
open, and a recording may end at any point.

The network has one node per (automaton state, label allowed there); node ``(q, l)`` leads to every node
``(q', l')`` with ``q'`` the state after ``l`` in ``q``. It starts in the nodes of the initial state
(both boxes closed). Expanding each node into its label's left-to-right HMM gives the grammar-constrained
composite; the free loop is the one-state automaton that allows every label.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product

CLOSED, OPEN, POURED, CLOSED_AGAIN = range(4)
BOXES = ("milk", "cereal")
_ACTIONS = {"open": (CLOSED,), "pour": (OPEN, POURED), "close": (POURED,)}
_AFTER = {"open": OPEN, "pour": POURED, "close": CLOSED_AGAIN}


@dataclass(frozen=True)
class LabelNetwork:
    """A network of label instances.

    Attributes:
        labels: the label index of each node.
        edges: ``(from node, to node)`` pairs: the label instances that may follow each other.
        starts: the nodes a recording may start in.
    """

    labels: tuple[int, ...]
    edges: tuple[tuple[int, int], ...]
    starts: tuple[int, ...]


def _parse(label: str) -> tuple[str, str] | None:
    """``("pour", "milk")`` for ``"pour milk"``, ``("open", "cereal")`` for ``"open cereal box"``."""
    words = label.split()
    if words and words[0] in _ACTIONS:
        box = "milk" if "milk" in words else "cereal" if any(w.startswith("cereal") for w in words) else None
        if box is not None:
            return words[0], box
    return None


def free_loop_network(n_labels: int) -> LabelNetwork:
    """One node per label, every node leading to every node (the paper's Fig. 4)."""
    nodes = tuple(range(n_labels))
    return LabelNetwork(nodes, tuple(product(nodes, nodes)), nodes)


def cereal_grammar(classes: tuple[str, ...]) -> LabelNetwork:
    """The automaton of the module docstring over ``classes`` (sub-actions by name; other labels, such as
    garbage, are allowed everywhere).

    Raises:
        ValueError: when ``classes`` has no open, pour and close for some box.
    """
    parsed = [_parse(c) for c in classes]
    for box in BOXES:
        for action in _ACTIONS:
            if (action, box) not in parsed:
                raise ValueError(f"cereal_grammar: no '{action}' label for the {box} box among {classes}")

    def allowed(state, label: int) -> tuple[int, ...] | None:
        """The state after ``label`` in ``state``, or None when not allowed."""
        if parsed[label] is None:
            return state
        action, box = parsed[label]
        b = BOXES.index(box)
        if state[b] not in _ACTIONS[action]:
            return None
        return tuple(_AFTER[action] if i == b else s for i, s in enumerate(state))

    initial = (CLOSED,) * len(BOXES)
    states, frontier = {initial}, [initial]
    while frontier:  # the states reachable from the initial one
        q = frontier.pop()
        for l in range(len(classes)):
            after = allowed(q, l)
            if after is not None and after not in states:
                states.add(after)
                frontier.append(after)
    nodes = [(q, l) for q in sorted(states) for l in range(len(classes)) if allowed(q, l) is not None]
    index = {node: i for i, node in enumerate(nodes)}
    edges = []
    for i, (q, l) in enumerate(nodes):
        after = allowed(q, l)
        edges.extend((i, index[(after, m)]) for m in range(len(classes)) if (after, m) in index)
    starts = tuple(index[(initial, l)] for l in range(len(classes)) if (initial, l) in index)
    return LabelNetwork(tuple(l for _, l in nodes), tuple(edges), starts)
