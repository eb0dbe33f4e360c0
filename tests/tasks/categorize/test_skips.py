"""A recording skipped for bad input may take its object with it: the run goes on and says so."""

from __future__ import annotations

import json

from mmnet.run import train
from tests.configs import compose_train
from tests.data.cy101.test_bad_input import wav_of
from tests.test_train_entry import SMALL_MODEL, _tiny_overrides


def test_skipping_an_objects_only_recording_tests_its_category_in_fewer_folds(tiny_copy, tmp_path):
    wav_of(tiny_copy, "cup_yellow").unlink()  # one execution per object: the object is gone with it
    overrides = [
        *_tiny_overrides(tiny_copy, tmp_path / "cache"),
        *SMALL_MODEL,
        "behavior=hold",
        "model=audio",
        "trainer.max_epochs=1",
    ]
    results = train(compose_train(overrides), tmp_path / "run")
    skipped = json.loads((tmp_path / "run" / "skipped.json").read_text())
    assert [s["recording"] for s in skipped] == ["cup_yellow/trial_1/exec_1/hold"]
    summary = json.loads((tmp_path / "run" / "data_summary.json").read_text())
    assert summary["short_categories"] == {"cup": 4}
    tested = [[o for o in f["test_objects"] if o.startswith("cup_")] for f in results["folds"]]
    assert [len(t) for t in tested] == [1, 1, 1, 1, 0]
    assert "cup_yellow" not in {o for t in tested for o in t}
