"""Segmentation metrics: the reference vector, MS-TCN's matching rule, aggregation and edge cases."""

from __future__ import annotations

import numpy as np
import pytest

from mmnet.metrics import SegmentationScores, confusion, edit_score, f1_at, frame_accuracy, segments

A, B, C, BG = 0, 1, 2, 3


def run(*pieces: tuple[int, int]) -> np.ndarray:
    """Frame-wise labels from ``(label, length)`` pieces."""
    return np.concatenate([np.full(n, label) for label, n in pieces])


GT = run((A, 10), (B, 10), (BG, 5), (C, 10))
PRED = run((A, 8), (B, 14), (C, 3), (A, 2), (C, 8))


def test_reference_vector():
    scores = SegmentationScores.from_videos([(PRED, GT)], background=BG)
    assert round(scores.accuracy, 4) == 74.2857
    assert round(scores.edit, 4) == 60.0
    assert {o: round(f, 4) for o, f in scores.f1.items()} == {0.1: 75.0, 0.25: 75.0, 0.5: 75.0}
    assert scores.as_dict() == pytest.approx(
        {"accuracy": 74.285714, "edit": 60.0, "f1@10": 75.0, "f1@25": 75.0, "f1@50": 75.0}
    )
    assert f1_at(PRED, GT, 0.5, background=BG) == (3, 2, 0)


def test_segments_are_runs_with_exclusive_ends_without_background():
    assert segments(GT) == [(A, 0, 10), (B, 10, 20), (BG, 20, 25), (C, 25, 35)]
    assert segments(GT, background=BG) == [(A, 0, 10), (B, 10, 20), (C, 25, 35)]
    assert segments(np.array([], dtype=int)) == []


def test_identical_sequences_score_100():
    scores = SegmentationScores.from_videos([(GT, GT)], background=BG)
    assert scores.accuracy == scores.edit == 100.0
    assert scores.f1 == {0.1: 100.0, 0.25: 100.0, 0.5: 100.0}


def test_a_prediction_of_only_background():
    only_background = np.full_like(GT, BG)
    assert frame_accuracy(only_background, GT) == pytest.approx(500 / 35)
    assert edit_score(only_background, GT, background=BG) == 0.0
    assert f1_at(only_background, GT, 0.1, background=BG) == (0, 0, 3)
    scores = SegmentationScores.from_videos([(only_background, GT)], background=BG)
    assert scores.f1[0.1] == 0.0
    # Neither has a segment: the same (empty) sequences.
    assert edit_score(only_background, only_background, background=BG) == 100.0


def test_best_segment_already_matched_is_a_false_positive_as_in_ms_tcn():
    gt = run((A, 10), (BG, 2), (A, 8))  # A [0, 10), A [12, 20)
    pred = run((A, 6), (B, 1), (A, 7), (BG, 6))  # A [0, 6), B [6, 7), A [7, 14)
    # A [7, 14): IoU 3/14 with the matched A [0, 10), 2/13 with A [12, 20): it picks the first, a FP.
    assert f1_at(pred, gt, 0.1, background=BG) == (1, 2, 1)


def test_videos_sum_tp_fp_fn_before_f1():
    perfect = run((A, 5), (B, 5), (A, 5), (B, 5))
    poor = run((A, 5), (B, 5), (C, 5))
    poor_pred = run((C, 15))
    scores = SegmentationScores.from_videos([(perfect, perfect), (poor_pred, poor)], background=BG)
    assert scores.counts[0.5] == (4, 1, 3)  # the poor video's C has IoU 1/3 with the true C
    # Summed: P = 4/5, R = 4/7, F1 = 66.67; the mean of the videos' F1 (100 and 0) would be 50.
    assert scores.f1[0.5] == pytest.approx(2 * 0.8 * (4 / 7) / (0.8 + 4 / 7) * 100)
    assert scores.f1[0.5] == pytest.approx(200 / 3)
    assert scores.edit == pytest.approx((100.0 + (1 - 2 / 3) * 100) / 2)
    assert scores.accuracy == pytest.approx((20 + 5) / 35 * 100)
    assert scores.n_videos == 2


def test_accuracy_counts_background_frames():
    pred = run((A, 5), (BG, 5))
    assert frame_accuracy(pred, pred) == 100.0
    assert frame_accuracy(run((A, 5), (B, 5)), pred) == 50.0


def test_confusion_is_row_normalised_and_ignores_padding():
    gt = np.array([0, 0, 0, 1, 1, -1, -1])
    pred = np.array([0, 0, 1, 1, 1, 2, 0])
    np.testing.assert_allclose(
        confusion(pred, gt, n_classes=3), [[2 / 3, 1 / 3, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]]
    )
    np.testing.assert_array_equal(confusion(pred, gt, 3, normalize=None), [[2, 1, 0], [0, 2, 0], [0, 0, 0]])


def test_bad_input_names_the_argument():
    with pytest.raises(ValueError, match="overlap"):
        f1_at(PRED, GT, 0.0)
    with pytest.raises(ValueError, match="pred, gt"):
        frame_accuracy(PRED[:-1], GT)
    with pytest.raises(ValueError, match="pred"):
        confusion(np.array([0, 5]), np.array([0, 1]), n_classes=2)
    with pytest.raises(ValueError, match="normalize"):
        confusion(PRED, GT, 4, normalize="all")
    with pytest.raises(ValueError, match="labels"):
        segments(np.zeros((2, 2), dtype=int))


@pytest.mark.parametrize(("overlap", "length"), [(0.1, 1), (0.25, 4), (0.5, 8)])
def test_a_segment_whose_iou_sits_exactly_on_the_threshold_is_a_hit(overlap, length):
    total = round(length / overlap)
    gt = np.ones(total, dtype=int)
    pred = np.concatenate([np.ones(length, dtype=int), np.zeros(total - length, dtype=int)])
    assert f1_at(pred, gt, overlap, background=0) == (1, 0, 0)  # IoU = length / total = overlap
    shorter = np.concatenate([np.ones(length - 1, dtype=int), np.zeros(total - length + 1, dtype=int)])
    if length > 1:
        assert f1_at(shorter, gt, overlap, background=0) == (0, 1, 1)  # just under it: a miss
