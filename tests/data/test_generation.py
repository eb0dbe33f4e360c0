"""mmnet never writes into a dataset it did not generate, and leaves nothing but data in the ones it does."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from mmnet.data.bottles.synth.generate import BottleSettings
from mmnet.data.bottles.synth.generate import generate as generate_bottles
from mmnet.data.cereal.synth.generate import CerealSettings
from mmnet.data.cereal.synth.generate import generate as generate_cereal
from mmnet.data.cy101.behaviors import behavior
from mmnet.data.cy101.prepare import prepare_data
from mmnet.data.cy101.synth.generate import MANIFEST, ExploreSettings
from mmnet.data.cy101.synth.generate import generate as generate_cy101
from mmnet.data.problems import DatasetError
from tests.configs import compose_train
from tests.data.cy101.fixtures import TINY


def _digests(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture
def real_looking(tiny_copy) -> Path:
    """A CY101 root that mmnet did not generate: the tiny copy without its manifest."""
    (tiny_copy / MANIFEST).unlink()
    return tiny_copy


GENERATORS = {
    "cy101": lambda root: generate_cy101(
        root, ExploreSettings(objects_per_category=1, trials=1), [behavior("hold")], workers=1, progress=False
    ),
    "cereal": lambda root: generate_cereal(
        root, CerealSettings(subjects=1, recordings_per_subject=1), workers=1, progress=False
    ),
    "bottles": lambda root: generate_bottles(
        root, BottleSettings(trials=1, contents=("pill",), actions=("yaw",)), workers=1, progress=False
    ),
}


@pytest.mark.parametrize("name", sorted(GENERATORS))
def test_no_generator_writes_into_a_folder_it_did_not_make(real_looking, name):
    before = _digests(real_looking)
    with pytest.raises(DatasetError, match="never writes into a dataset it did not generate") as error:
        GENERATORS[name](real_looking)
    assert str(real_looking) in str(error.value)
    assert _digests(real_looking) == before


@pytest.mark.parametrize("name", ["cereal", "bottles"])
def test_generators_write_into_an_empty_or_absent_folder_and_leave_no_lock_in_it(tmp_path, name):
    (tmp_path / "empty").mkdir()
    for root in (tmp_path / "empty", tmp_path / "absent"):
        GENERATORS[name](root)
        assert not [p for p in root.rglob("*lock*")], "the generation lock lives beside the dataset"
        GENERATORS[name](root)  # a folder mmnet made: resuming it is allowed


def test_a_real_data_config_never_generates_even_when_an_experiment_sets_generation(real_looking, tmp_path):
    before = _digests(real_looking)
    cfg = compose_train(
        [
            "experiment=smoke",  # sets data.generate.trials
            "data=cy101",
            f"data.root={real_looking}",
            f"cache_dir={tmp_path / 'cache'}",
            "progress=false",
            "workers=1",
        ]
    )
    assert cfg.data.generate is not None and not cfg.data.synthetic
    data = prepare_data(cfg)
    assert len(data.features) == len(TINY.objects())  # hold: one execution per object
    assert _digests(real_looking) == before
    assert not (real_looking / MANIFEST).exists()
