"""Folds: the CY101 object-based 5-fold of Tatiya & Sinapov (ICRA 2019) and the generic group k-fold."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from mmnet.data.splits import Fold, group_folds, object_folds, random_splits, short_categories

CY101_OBJECTS = (Path(__file__).parent / "cy101" / "cy101_objects.txt").read_text().split()
EXECUTIONS = 5

# The published fold lists: fold 0 tests the alphabetically first object of every category.
FOLD0_TEST = [
    "ball_base",
    "basket_cylinder",
    "bigstuffedanimal_bear",
    "bottle_fuse",
    "can_arizona",
    "cannedfood_chili",
    "cone_1",
    "cup_blue",
    "egg_cardboard",
    "eggcoloringcup_blue",
    "medicine_ampicillin",
    "metal_flower_cylinder",
    "noodle_1",
    "pasta_cremette",
    "pvc_1",
    "smallstuffedanimal_bunny",
    "timber_pentagon",
    "tin_pokemon",
    "tupperware_coffee_beans",
    "weight_1",
]
# Fold 0 validates on the second object of every category.
FOLD0_VAL = [
    "ball_basket",
    "basket_funnel",
    "bigstuffedanimal_bunny",
    "bottle_google",
    "can_coke",
    "cannedfood_cowboy_cookout",
    "cone_2",
    "cup_isu",
    "egg_plastic_wrap",
    "eggcoloringcup_green",
    "medicine_aspirin",
    "metal_food_can",
    "noodle_2",
    "pasta_macaroni",
    "pvc_2",
    "smallstuffedanimal_chick",
    "timber_rectangle",
    "tin_poker",
    "tupperware_ground_coffee",
    "weight_2",
]


def category(name: str) -> str:
    return name.split("_", 1)[0]


@pytest.fixture(scope="module")
def rows() -> tuple[list[str], list[str]]:
    """One row per recording, execution-major so that an object's rows are not contiguous."""
    objects = [obj for _ in range(EXECUTIONS) for obj in reversed(CY101_OBJECTS)]
    return objects, [category(o) for o in objects]


@pytest.fixture(scope="module")
def folds(rows) -> list[Fold]:
    return object_folds(*rows)


def test_cy101_has_20_categories_of_5():
    assert len(CY101_OBJECTS) == len(set(CY101_OBJECTS)) == 100
    assert set(Counter(category(o) for o in CY101_OBJECTS).values()) == {5}


def test_fold0_is_the_published_list(folds):
    assert list(folds[0].test_groups) == FOLD0_TEST
    assert list(folds[0].val_groups) == FOLD0_VAL


def test_each_object_tested_once_and_validated_once(folds):
    assert [f.index for f in folds] == [0, 1, 2, 3, 4]
    tested = Counter(o for f in folds for o in f.test_groups)
    validated = Counter(o for f in folds for o in f.val_groups)
    trained = Counter(o for f in folds for o in f.train_groups)
    assert tested == validated == Counter(CY101_OBJECTS)
    assert trained == Counter({o: 3 for o in CY101_OBJECTS})


def test_validation_object_is_the_next_folds_test_object(folds):
    for i, fold in enumerate(folds):
        assert fold.val_groups == folds[(i + 1) % 5].test_groups


def test_one_test_and_one_val_object_per_category(folds):
    categories = sorted({category(o) for o in CY101_OBJECTS})
    for fold in folds:
        assert sorted(category(o) for o in fold.test_groups) == categories
        assert sorted(category(o) for o in fold.val_groups) == categories
        assert Counter(category(o) for o in fold.train_groups) == Counter({c: 3 for c in categories})


def test_rows_follow_objects_and_are_disjoint(rows, folds):
    objects = np.array(rows[0])
    for fold in folds:
        assert (len(fold.train), len(fold.val), len(fold.test)) == (300, 100, 100)
        everything = np.concatenate([fold.train, fold.val, fold.test])
        assert sorted(everything.tolist()) == list(range(len(objects)))
        for split in ("train", "val", "test"):
            index = getattr(fold, split)
            assert np.all(np.diff(index) > 0)
            assert set(objects[index]) == set(getattr(fold, f"{split}_groups"))
        assert not set(objects[fold.train]) & set(objects[fold.test])
        assert not set(objects[fold.val]) & (set(objects[fold.test]) | set(objects[fold.train]))


def test_a_category_with_an_object_fewer_is_tested_in_fewer_folds(rows):
    objects, categories = rows
    keep = [i for i, o in enumerate(objects) if o != "tin_tea"]
    objects, categories = [objects[i] for i in keep], [categories[i] for i in keep]
    full = object_folds(*rows)
    folds = object_folds(objects, categories)
    tins = sorted({o for o in objects if o.startswith("tin_")})
    assert len(tins) == 4
    for fold, reference in zip(folds, full, strict=True):
        # every other category keeps the published folds
        assert {o for o in fold.test_groups if not o.startswith("tin_")} == {
            o for o in reference.test_groups if not o.startswith("tin_")
        }
        assert set(objects[i] for i in fold.test) == set(fold.test_groups)
    tested = [[o for o in f.test_groups if o.startswith("tin_")] for f in folds]
    assert tested == [[t] for t in tins] + [[]]  # the fifth fold tests no tin
    validated = [[o for o in f.val_groups if o.startswith("tin_")] for f in folds]
    assert validated == [[t] for t in tins[1:]] + [[], [tins[0]]]
    assert short_categories(categories, objects, 5) == {"tin": 4}


def test_category_with_wrong_object_count_is_named(rows):
    objects, categories = rows
    with pytest.raises(ValueError, match=r"category 'ball' has 5 objects.*expected 4"):
        object_folds(objects, categories, k=4)
    two = [
        i for i, o in enumerate(objects) if not (o.startswith("tin_") and o not in ("tin_tea", "tin_snowman"))
    ]
    names = [objects[i] for i in two]
    assert sorted({o for o in names if o.startswith("tin_")}) == ["tin_snowman", "tin_tea"]
    with pytest.raises(ValueError, match=r"category 'tin' has 2 objects.*at least 3"):
        object_folds(names, [categories[i] for i in two])


def test_bad_object_fold_arguments(rows):
    objects, categories = rows
    with pytest.raises(ValueError, match="k >= 3"):
        object_folds(objects, categories, k=2)
    with pytest.raises(ValueError, match="rows"):
        object_folds(objects, categories[:-1])
    with pytest.raises(ValueError, match="'ball_base' is listed under two categories"):
        object_folds(objects + ["ball_base"], categories + ["weight"])


def test_group_folds_round_robin():
    groups = [s for s in ["s3", "s1", "s6", "s2", "s7", "s4", "s5"] for _ in range(2)]
    folds = group_folds(groups, k=3)
    assert [f.test_groups for f in folds] == [("s1", "s4", "s7"), ("s2", "s5"), ("s3", "s6")]
    assert [f.val_groups for f in folds] == [("s2", "s5"), ("s3", "s6"), ("s1", "s4", "s7")]
    assert folds[0].train_groups == ("s3", "s6")
    column = np.array(groups)
    for fold in folds:
        assert sorted(np.concatenate([fold.train, fold.val, fold.test]).tolist()) == list(range(len(groups)))
        for split in ("train", "val", "test"):
            assert set(column[getattr(fold, split)]) == set(getattr(fold, f"{split}_groups"))
    assert Counter(g for f in folds for g in f.test_groups) == Counter(set(groups))
    assert Counter(g for f in folds for g in f.val_groups) == Counter(set(groups))


def test_group_folds_bad_arguments():
    with pytest.raises(ValueError, match="at least 3 distinct groups"):
        group_folds(["a", "b", "a"], k=2)
    with pytest.raises(ValueError, match=r"5-fold cross-validation by group needs at least 5 .* got 4"):
        group_folds(["a", "b", "c", "d"], k=5)
    with pytest.raises(ValueError, match="got k=2"):
        group_folds(["a", "b", "c", "d"], k=2)


def test_fold_rejects_overlap():
    rows = np.arange(3)
    with pytest.raises(ValueError, match="train and test overlap"):
        Fold(0, rows, np.array([5]), np.array([2, 7]), ("a",), ("b",), ("c",))
    with pytest.raises(ValueError, match="val and test overlap"):
        Fold(0, rows, np.array([5]), np.array([7]), ("a",), ("b",), ("b",))
    with pytest.raises(ValueError, match="sorted"):
        Fold(0, rows[::-1].copy(), np.array([5]), np.array([7]), ("a",), ("b",), ("c",))


def test_random_splits_are_disjoint_seeded_and_differ_between_repeats():
    ids = [f"s{s}/r{r}" for s in range(8) for r in range(6)]
    folds = random_splits(ids, repeats=10, test_fraction=0.25, val_fraction=0.2, seed=3)
    assert len(folds) == 10
    for fold in folds:
        assert (len(fold.test), len(fold.val), len(fold.train)) == (12, 7, 29)
        assert sorted(np.concatenate([fold.train, fold.val, fold.test]).tolist()) == list(range(48))
    assert len({tuple(f.test) for f in folds}) == 10
    again = random_splits(ids, repeats=10, test_fraction=0.25, val_fraction=0.2, seed=3)
    assert all(
        np.array_equal(a.test, b.test) and np.array_equal(a.val, b.val)
        for a, b in zip(folds, again, strict=True)
    )
    other = random_splits(ids, repeats=1, test_fraction=0.25, val_fraction=0.2, seed=4)
    assert not np.array_equal(other[0].test, folds[0].test)


@pytest.mark.parametrize(
    ("ids", "kwargs", "message"),
    [
        (["a", "a", "b"], {}, "distinct"),
        (["a", "b", "c"], {"test_fraction": 1.0}, "test_fraction"),
        (["a", "b"], {}, "too few"),
        (["a", "b", "c"], {"repeats": 0}, "repeats"),
    ],
)
def test_random_splits_reject_bad_arguments(ids, kwargs, message):
    args = {"repeats": 2, "test_fraction": 0.3, "val_fraction": 0.3} | kwargs
    with pytest.raises(ValueError, match=message):
        random_splits(ids, **args)
