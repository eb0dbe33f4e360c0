"""The config schemas: every option of every group composes typed by its dataclass schema.

``TrainConfig`` types ``data`` and ``model`` as ``Any`` (they differ by task family), so a data or model
YAML that forgets its schema in its defaults list would compose unchecked; these tests catch that.
"""

from __future__ import annotations

import dataclasses
import re
import shutil
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.errors import ConfigCompositionException
from omegaconf import DictConfig, OmegaConf

import mmnet.config as schemas
from tests.configs import compose_train

CONF = Path(__file__).resolve().parents[1] / "conf"

FAMILY_SCHEMAS = {
    "categorize": (schemas.ExplorationDataConfig, schemas.ClassifierModelConfig),
    "incremental": (schemas.ExplorationDataConfig, schemas.ClassifierModelConfig),
    "segment": (schemas.CerealDataConfig, schemas.SegmentModelConfig),
    "contents": (schemas.BottleDataConfig, schemas.ContentsModelConfig),
    "sort": (schemas.SceneDataConfig, schemas.GroundingModelConfig),
}
"""task family -> the schemas of its ``data`` and ``model``."""

DATA_FAMILY = {"cy101": "categorize", "cereal": "segment", "bottles": "contents", "scenes": "sort"}
"""A data YAML's family by its file name's prefix (``cereal_synth`` -> ``cereal``)."""

MODEL_FAMILY = {
    "audio": "categorize",
    "fusion": "categorize",
    "haptic": "categorize",
    "vision": "categorize",
    "hmm": "segment",
    "hmm_neural": "segment",
    "ctc": "segment",
    "bigru": "contents",
    "vggish": "contents",
    "grounding": "sort",
    "svm": "categorize",
}

MODEL_SCHEMAS = {"svm": schemas.SVMModelConfig}
"""Model options typed by another schema than their family's (the categorization family's SVM baseline)."""

GROUP_FAMILY = {"action": "contents"}
"""The family to compose a group's options with where the default (categorize) does not use it."""

UNTYPED = {"model.fusion"}
"""Nodes that are untyped by design: `ClassifierModelConfig.fusion` is ``Any``, each fusion's options
differ and `mmnet.models.classifier.build_classifier` checks them by the fusion's name."""


def _options(group: str, conf: Path = CONF) -> list[str]:
    return sorted(p.stem for p in (conf / group).glob("*.yaml"))


def _groups(conf: Path = CONF) -> list[str]:
    """Every config group of the train job: the folders under conf/ that hold YAMLs, Hydra's own aside,
    and ``experiment_for`` (an experiment's part for one family, which the experiment picks)."""
    return sorted(
        str(d.relative_to(conf))
        for d in conf.rglob("*")
        if d.is_dir()
        and any(d.glob("*.yaml"))
        and d.relative_to(conf).parts[0] not in ("hydra", "experiment_for")
    )


def _family(group: str, option: str) -> str | None:
    if group == "data":
        return DATA_FAMILY.get(option.split("_")[0])
    if group == "model":
        return MODEL_FAMILY.get(option)
    if group == "task":
        return option
    return GROUP_FAMILY.get(group, "categorize")


def _cases() -> list:
    return [
        pytest.param(group, option, id=f"{group}={option}")
        for group in _groups()
        for option in _options(group)
    ]


def _compose(overrides: list[str], conf: Path = CONF, config_name: str = "train") -> DictConfig:
    schemas.register()
    with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
        return compose(config_name=config_name, overrides=overrides)


def untyped_nodes(cfg: DictConfig, path: str = "") -> list[str]:
    """The paths of the dict nodes under ``cfg`` (itself included) that no dataclass schema types."""
    if path in UNTYPED:
        return []
    found = [] if dataclasses.is_dataclass(OmegaConf.get_type(cfg)) else [path or "<root>"]
    for key in cfg:
        if OmegaConf.is_missing(cfg, key) or OmegaConf.is_interpolation(cfg, key):
            continue
        child = cfg[key]
        if isinstance(child, DictConfig):
            found += untyped_nodes(child, f"{path}.{key}" if path else str(key))
    return found


def schema_problems(cfg: DictConfig) -> list[str]:
    """What is wrong with the typing of a composed train config: untyped nodes, and a ``data`` or
    ``model`` typed by another family's schema than its task's."""
    problems = [f"{p}: not typed by a dataclass schema" for p in untyped_nodes(cfg)]
    family = cfg.task.name
    data_schema, model_schema = FAMILY_SCHEMAS[family]
    model_schema = MODEL_SCHEMAS.get(cfg.model.get("name"), model_schema)
    for key, expected in zip(("data", "model"), (data_schema, model_schema), strict=True):
        got = OmegaConf.get_type(cfg[key])
        if got is not expected:
            problems.append(
                f"{key}: typed {getattr(got, '__name__', got)}, task {family} needs {expected.__name__}"
            )
    return problems


def test_the_cases_cover_every_group():
    groups = set(_groups())
    assert {"data", "model", "model/vision", "model/fusion", "behavior", "action", "cv"} <= groups
    assert {"experiment", "task", "trainer", "optim", "callbacks"} <= groups


@pytest.mark.parametrize(("group", "option"), _cases())
def test_every_option_composes_typed_by_its_schema(group, option):
    family = _family(group, option)
    assert family in FAMILY_SCHEMAS, f"{group}/{option}.yaml: which task family? add it to this test's tables"
    overrides = [f"{group}={option}"] if group == "task" else [f"task={family}", f"{group}={option}"]
    cfg = _compose(overrides)
    assert cfg.task.name == family
    if group in ("data", "model"):
        assert cfg[group].name == option  # the file was picked, not the task's default
    assert schema_problems(cfg) == []
    assert schemas.unknown_keys(cfg) == []


@pytest.mark.parametrize("family", sorted(FAMILY_SCHEMAS))
def test_the_smoke_experiment_composes_for_every_family(family):
    cfg = _compose([f"task={family}", "experiment=smoke"])
    assert (cfg.task.name, list(cfg.cv.folds), cfg.trainer.max_epochs) == (family, [0], 2)
    assert schema_problems(cfg) == []
    assert (CONF / "experiment_for" / f"{family}_smoke.yaml").is_file()  # the family's own small data
    assert "smoke" in cfg.data.root


def test_evaluate_config_is_typed_by_its_schema():
    cfg = _compose(["run_dir=outputs/x"], config_name="evaluate")
    assert OmegaConf.get_type(cfg) is schemas.EvaluateConfig
    assert (cfg.run_dir, cfg.ablation) == ("outputs/x", True)


@pytest.mark.parametrize(
    ("yaml", "overrides", "node"),
    [
        ("data/cy101_synth.yaml", [], "data"),
        ("data/bottles_synth.yaml", ["task=contents"], "data"),
        ("model/hmm.yaml", ["task=segment"], "model"),
    ],
)
def test_a_yaml_without_its_schema_is_caught(tmp_path, yaml, overrides, node):
    conf = tmp_path / "conf"
    shutil.copytree(CONF, conf)
    text = (conf / yaml).read_text()
    stripped = re.sub(r"^  - /\w+_schema@_here_\n", "", text, flags=re.MULTILINE)
    assert stripped != text
    (conf / yaml).write_text(stripped)
    problems = schema_problems(_compose(overrides, conf=conf))
    assert f"{node}: not typed by a dataclass schema" in problems
    assert any(p.startswith(f"{node}: typed dict") for p in problems)


@pytest.mark.parametrize("family", sorted(FAMILY_SCHEMAS))
@pytest.mark.parametrize("key", ["data.roott", "model.namee"])
def test_misspelt_keys_fail_in_every_family(family, key):
    with pytest.raises(ConfigCompositionException) as error:
        _compose([f"task={family}", f"{key}=x"])
    assert key.split(".")[1] in str(error.value.__cause__ or error.value)


def test_schemas_are_no_group_s_choices():
    """The options `--help` lists (``group: a, b, ...``) are the group's YAMLs only."""
    schemas.register()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        loader = GlobalHydra.instance().config_loader()
        for group in _groups():
            assert sorted(loader.get_group_options(group)) == _options(group), group


def test_the_gpu_trainer_sets_bf16_pinned_memory_and_workers_for_any_experiment():
    for extra in ([], ["experiment=paper"], ["task=segment"]):
        cfg = compose_train(["trainer=gpu", *extra])
        assert (cfg.trainer.accelerator, cfg.trainer.devices, cfg.trainer.precision) == (
            "gpu",
            1,
            "bf16-mixed",
        )
        assert cfg.data.pin_memory and cfg.data.num_workers > 0
    assert compose_train(["trainer=gpu", "experiment=paper"]).trainer.max_epochs == 100


@pytest.mark.parametrize("units", [False, True])
def test_sorting_trains_in_bf16_only_where_bfloat16_is_fast(monkeypatch, units):
    """task=sort's bf16-mixed on a GPU or a CPU with bfloat16 units, float32 on a CPU without them."""
    import torch

    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: units)
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert compose_train(["task=sort"]).trainer.precision == ("bf16-mixed" if units else "32-true")
    assert compose_train(["task=sort", "trainer.accelerator=cpu"]).trainer.precision == (
        "bf16-mixed" if units else "32-true"
    )
    for gpu in (["trainer=gpu"], ["trainer.accelerator=gpu"]):
        assert compose_train(["task=sort", *gpu]).trainer.precision == "bf16-mixed"
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)  # accelerator auto picks the GPU
    assert compose_train(["task=sort"]).trainer.precision == "bf16-mixed"


def test_a_key_added_with_a_plus_that_no_schema_declares_is_named():
    """`mmnet.run.train` refuses these before anything runs; every shipped config has none."""
    cfg = _compose(["+trainer.max_epoch=3", "+foo=1", "+model.vision.hiden=2"])
    assert sorted(schemas.unknown_keys(cfg)) == ["foo", "model.vision.hiden", "trainer.max_epoch"]
    assert schemas.unknown_keys(_compose(["experiment=paper"])) == []
    for family in sorted(FAMILY_SCHEMAS):
        assert schemas.unknown_keys(_compose([f"task={family}", "experiment=smoke"])) == []
