"""Bottle-contents protocol: the 5:1 split by trial, the 5-segment augmentation, examples and targets."""

from __future__ import annotations

from collections import Counter
from types import SimpleNamespace

import numpy as np
import pytest

from mmnet.data.bottles.protocol import (
    ACTION_ORDER,
    ClipTable,
    Example,
    all_action_examples,
    assemble,
    content_fill_classes,
    content_fill_label,
    content_label,
    encode,
    segments,
    single_action_examples,
)
from mmnet.data.splits import split_per_class

CONTENTS = ("alcohol", "capsule", "empty", "pill")
FILLS = ("1/4", "2/4", "3/4")
TRIALS = 20
FRAMES = 401


def _table(contents=CONTENTS, fills=FILLS, trials=TRIALS) -> ClipTable:
    """Every content at every fill, ``trials`` trials each (the empty bottle: ``3 * trials`` trials with
    fill ``None``), every action: 60 trials per content for 20 trials per bottle."""
    rows = []
    for content in contents:
        bottles = (
            [(content, None, t) for t in range(len(fills) * trials)]
            if content == "empty"
            else [(content, f, t) for f in fills for t in range(trials)]
        )
        rows += [(c, f, a, t) for c, f, t in bottles for a in ("shake", "pitch", "roll", "yaw")]
    return ClipTable(*zip(*rows, strict=True))


def _split(table: ClipTable, seed: int = 0):
    return split_per_class([content_label(b) for b in table.bottles], table.trials, seed=seed)


def test_split_is_five_to_one_per_class_by_whole_trials():
    table = _table()
    train, test = _split(table)
    assert np.intersect1d(train, test).size == 0
    np.testing.assert_array_equal(np.union1d(train, test), np.arange(len(table)))
    trials = table.trials
    train_trials, test_trials = {trials[i] for i in train}, {trials[i] for i in test}
    assert not train_trials & test_trials
    for content in CONTENTS:
        n_train = sum(t[0] == content for t in train_trials)
        n_test = sum(t[0] == content for t in test_trials)
        assert (n_train, n_test) == (50, 10)
    assert Counter(table.action[i] for i in test) == dict.fromkeys(ACTION_ORDER, 40)


def test_split_is_seeded():
    table = _table(trials=6)
    a, b, c = _split(table, 3), _split(table, 3), _split(table, 4)
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[1], c[1])


def test_split_rounds_and_keeps_both_sides():
    train, test = split_per_class(["a"] * 20 + ["b"] * 2)
    assert (test < 20).sum() == 3  # round(20 / 6)
    assert (test >= 20).sum() == 1
    assert train.size + test.size == 22


def test_segments_cover_the_clip_in_equal_parts():
    parts = segments(400)
    assert [(p.start, p.stop) for p in parts] == [(0, 80), (80, 160), (160, 240), (240, 320), (320, 400)]
    for n in (401, 96000, 7):
        parts = segments(n)
        assert parts[0].start == 0 and parts[-1].stop == n
        assert all(a.stop == b.start for a, b in zip(parts[:-1], parts[1:], strict=True))
        assert {p.stop - p.start for p in parts} <= {n // 5, n // 5 + 1}
    assert len(segments(10, k=3)) == 3


def test_single_action_examples_are_every_segment_of_every_clip_of_the_action():
    table = _table(trials=6)
    train, _ = _split(table)
    examples = single_action_examples(table, train, [FRAMES] * len(table), "roll")
    clips = [i for i in train if table.action[i] == "roll"]
    assert len(examples) == 5 * len(clips)
    assert [e.parts[0][0] for e in examples] == sorted(clips * 5)
    assert all(e.bottle == table.bottles[e.parts[0][0]] for e in examples)


@pytest.mark.parametrize("side", [0, 1])
def test_all_action_examples_keep_the_bottle_and_use_each_action_once(side):
    table = _table(trials=6)
    pool = _split(table)[side]
    examples = all_action_examples(table, pool, [FRAMES] * len(table), rounds=2, seed=1)
    pool_set = set(pool.tolist())
    for example in examples:
        clips = [i for i, _ in example.parts]
        assert [table.action[i] for i in clips] == list(ACTION_ORDER)
        assert {table.bottles[i] for i in clips} == {example.bottle}
        assert set(clips) <= pool_set
        assert all(part in segments(FRAMES) for _, part in example.parts)
    per_bottle = Counter(e.bottle for e in examples)
    assert set(per_bottle) == {table.bottles[i] for i in pool}
    for bottle, count in per_bottle.items():
        clips_per_action = sum(table.bottles[i] == bottle and table.action[i] == "yaw" for i in pool)
        assert count == 2 * 5 * clips_per_action  # two rounds, as many as the single-action segments
    bottle = examples[0].bottle
    first_round = [e for e in examples if e.bottle == bottle][: per_bottle[bottle] // 2]
    used = Counter((i, p.start) for e in first_round for i, p in e.parts)
    assert set(used.values()) == {1}  # a round uses every segment once
    assert len(used) == 5 * sum(table.bottles[i] == bottle for i in pool)  # ... and all of them


def test_all_action_examples_are_seeded():
    table = _table(trials=6)
    train, _ = _split(table)
    lengths = [FRAMES] * len(table)
    a = all_action_examples(table, train, lengths, seed=5)
    assert a == all_action_examples(table, train, lengths, seed=5)
    assert a != all_action_examples(table, train, lengths, seed=6)


def test_assemble_concatenates_the_parts_in_order():
    features = [np.full((10, 2), i, np.float32) for i in range(3)]
    example = Example(((2, slice(0, 3)), (0, slice(5, 10))), ("pill", "1/4"))
    out = assemble(features, example)
    assert out.shape == (8, 2)
    np.testing.assert_array_equal(out[:, 0], [2, 2, 2, 0, 0, 0, 0, 0])


def test_targets_and_the_empty_bottle():
    contents = ("alcohol", "empty", "pill")
    classes = content_fill_classes(contents, FILLS)
    assert len(classes) == 7
    assert classes[3] == ("empty", None)
    assert len(content_fill_classes(tuple(f"c{i}" for i in range(11)) + ("empty",), FILLS)) == 34
    bottles = [("pill", "2/4"), ("empty", "1/4"), ("empty", None), ("alcohol", "1/4")]
    np.testing.assert_array_equal(encode(map(content_fill_label, bottles), classes), [5, 3, 3, 0])
    np.testing.assert_array_equal(encode(map(content_label, bottles), contents), [2, 1, 1, 0])


def test_table_from_clip_objects():
    clips = [SimpleNamespace(content="pill", fill="1/4", action=a, trial=0) for a in ACTION_ORDER]
    table = ClipTable.from_clips(clips)
    assert len(table) == 4
    assert table.bottles == [("pill", "1/4")] * 4
    assert table.trials == [("pill", "1/4", 0)] * 4


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: ClipTable(["pill"], ["1/4"], ["yaw"], []), "equal lengths"),
        (lambda: ClipTable(["pill"] * 2, ["1/4"] * 2, ["yaw"] * 2, [0, 0]), "twice"),
        (lambda: split_per_class(["a", "b"], ratio=(5, 0)), "ratio"),
        (lambda: split_per_class(["a", "a", "b", "b"], [0, 0, 0, 1]), "groups"),
        (lambda: split_per_class(["a", "a"], [0]), "groups"),
        (lambda: split_per_class(["a", "a", "b"], [0, 1, 2]), "single group"),
        (lambda: segments(4), "n_frames"),
        (lambda: segments(10, k=0), "k"),
        (lambda: single_action_examples(_table(trials=1), [0], [FRAMES], "yaw"), "lengths"),
        (lambda: single_action_examples(_table(trials=1), [10**6], [FRAMES] * 48, "yaw"), "indices"),
        (lambda: all_action_examples(_table(trials=1), [0, 1, 2], [FRAMES] * 48), "no clips"),
        (lambda: all_action_examples(_table(trials=1), [0], [FRAMES] * 48, rounds=0), "rounds"),
        (
            lambda: all_action_examples(_table(trials=1), [0], [FRAMES] * 48, actions=("yaw", "yaw")),
            "actions",
        ),
        (lambda: encode(["x"], ["a"]), "labels"),
        (lambda: encode(["a"], ["a", "a"]), "classes"),
    ],
)
def test_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()
