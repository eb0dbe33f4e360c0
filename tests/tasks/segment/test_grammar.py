"""The 'making cereal' order constraints as a label network, and the free loop."""

from __future__ import annotations

import pytest

from mmnet.data.cereal.layout import CLASSES
from mmnet.tasks.segment.grammar import cereal_grammar, free_loop_network


def _accepts(network, names: list[str]) -> bool:
    """Whether some path of label instances in ``network`` spells ``names``."""
    labels = [CLASSES.index(n) for n in names]
    current = {n for n in network.starts if network.labels[n] == labels[0]}
    for label in labels[1:]:
        current = {b for a, b in network.edges if a in current and network.labels[b] == label}
    return bool(current)


GOOD = [
    ["garbage", "open milk box", "garbage", "pour milk", "garbage", "close milk box", "garbage"],
    ["open cereal box", "pour cereals", "close cereal box", "open milk box", "pour milk", "close milk box"],
    ["open milk box", "pour milk", "open cereal box", "pour milk", "pour cereals", "close cereal box"],
    ["open milk box", "pour milk", "garbage"],  # the milk box left open
]
BAD = [
    ["pour milk"],  # poured before opened
    ["open milk box", "close milk box"],  # closed without pouring
    ["open milk box", "pour milk", "close milk box", "pour milk"],  # poured after closing
    ["open cereal box", "garbage", "open cereal box"],  # opened twice
]


@pytest.mark.parametrize("names", GOOD)
def test_the_grammar_accepts_the_orders_subjects_perform(names):
    assert _accepts(cereal_grammar(CLASSES), names)


@pytest.mark.parametrize("names", BAD)
def test_the_grammar_rejects_what_the_boxes_forbid(names):
    assert not _accepts(cereal_grammar(CLASSES), names)


def test_the_free_loop_accepts_every_order():
    network = free_loop_network(len(CLASSES))
    for names in GOOD + BAD:
        assert _accepts(network, names)
    assert len(network.edges) == len(CLASSES) ** 2


def test_the_grammar_needs_every_action_of_both_boxes():
    with pytest.raises(ValueError, match="close"):
        cereal_grammar(tuple(c for c in CLASSES if c != "close cereal box"))
