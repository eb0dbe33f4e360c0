"""The train entry point: Hydra composition, schema checks, and the data preparation it runs today."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import torch
from hydra.errors import ConfigCompositionException
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

import mmnet.config  # noqa: F401
from mmnet.run import train
from tests.configs import CONF, compose_train
from tests.data.cy101.fixtures import TINY
from tests.processes import run_script


def _tiny_overrides(root, cache):
    return [
        f"data.root={root}",
        f"cache_dir={cache}",
        "workers=1",
        "progress=false",
        f"data.generate.trials={TINY.trials}",
        f"data.generate.categories=[{','.join(TINY.categories)}]",
    ]


SMALL_MODEL = [
    "model.vision.hidden_factors=[2,2,2,2]",
    "model.vision.ranks=[1,2,2,2,1]",
    "trainer.max_epochs=2",
]


def test_train_runs_the_folds_and_writes_every_output(tiny_root, tmp_path):
    cfg = compose_train(
        [*_tiny_overrides(tiny_root, tmp_path / "cache"), *SMALL_MODEL, "behavior=hold", "cv.folds=[0,1]"]
    )
    results = train(cfg, tmp_path / "run")
    run = tmp_path / "run"
    assert [f["fold"] for f in results["folds"]] == [0, 1]
    assert 0.0 <= results["accuracy"]["mean"] <= 1.0
    assert json.loads((run / "results.json").read_text()) == results
    assert json.loads((run / "data_summary.json").read_text())["recordings"] == 15
    assert json.loads((run / "skipped.json").read_text()) == []
    for k in (0, 1):
        fold = run / f"fold{k}"
        assert (fold / "checkpoints" / "best.ckpt").is_file() and (
            fold / "checkpoints" / "last.ckpt"
        ).is_file()
        events = list((fold / "tb").glob("events.out.tfevents.*"))
        tags = EventAccumulator(str(events[0].parent)).Reload().Tags()
        assert "test/accuracy" in tags["scalars"] and "test_f1/cup" in tags["scalars"]
        assert "val_acc" in tags["scalars"] and "test/confusion" in tags["images"]
        predictions = torch.load(fold / "predictions.pt", weights_only=False)
        assert predictions["probs"].shape == (3, 3) and predictions["probs_over_time"].shape == (3, 10, 3)
        assert sorted(predictions["objects"]) == sorted(results["folds"][k]["test_objects"])
        torch.testing.assert_close(predictions["probs"].sum(-1), torch.ones(3))
        # the validation objects' predictions, for choices that must not see the test fold
        val = torch.load(fold / "val_predictions.pt", weights_only=False)
        assert val["probs"].shape[1] == 3 and len(val["objects"]) == len(val["labels"]) > 0
        assert not set(val["objects"]) & set(predictions["objects"])


def test_same_seed_same_results(tiny_root, tmp_path):
    overrides = [
        *_tiny_overrides(tiny_root, tmp_path / "cache"),
        *SMALL_MODEL,
        "behavior=hold",
        "cv.folds=[0]",
    ]
    first = train(compose_train(overrides), tmp_path / "a")
    second = train(compose_train(overrides), tmp_path / "b")
    assert first == second
    a = torch.load(tmp_path / "a" / "fold0" / "predictions.pt", weights_only=False)["probs"]
    b = torch.load(tmp_path / "b" / "fold0" / "predictions.pt", weights_only=False)["probs"]
    torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_rerun_skips_finished_folds_and_resumes_the_interrupted_one(tiny_root, tmp_path):
    overrides = [
        *_tiny_overrides(tiny_root, tmp_path / "cache"),
        *SMALL_MODEL,
        "behavior=hold",
        "cv.folds=[0,1]",
    ]
    run = tmp_path / "run"
    train(compose_train(overrides), run)
    finished = (run / "fold0" / "metrics.json").stat().st_mtime_ns
    # fold 1 was killed after its last checkpoint (epoch 2) and before testing
    (run / "fold1" / "metrics.json").unlink()
    (run / "fold1" / "predictions.pt").unlink()
    results = train(compose_train([*overrides, "trainer.max_epochs=3"]), run)
    assert (run / "fold0" / "metrics.json").stat().st_mtime_ns == finished
    last = torch.load(run / "fold1" / "checkpoints" / "last.ckpt", weights_only=False)
    assert last["epoch"] == 2  # written at the end of the third epoch (0-based), continued from the second
    assert last["global_step"] == 3 * 2  # 9 training rows in batches of 5: 2 steps an epoch
    assert [f["fold"] for f in results["folds"]] == [0, 1]


def test_train_generates_missing_synthetic_data(tmp_path):
    root = tmp_path / "fresh"
    cfg = compose_train(
        [
            *_tiny_overrides(root, tmp_path / "cache"),
            *SMALL_MODEL,
            "behavior=look",
            "model=vision",
            "cv.folds=[0]",
            "trainer.max_epochs=1",
        ]
    )
    train(cfg, tmp_path / "run")
    assert (root / "synth_manifest.json").is_file()
    summary = json.loads((tmp_path / "run" / "data_summary.json").read_text())
    assert summary["shapes"] == {"vision": [2, 3, 90, 120]}


def test_unknown_fold_is_an_error(tiny_root, tmp_path):
    overrides = [*_tiny_overrides(tiny_root, tmp_path / "cache"), "behavior=hold"]
    with pytest.raises(ValueError, match="folds \\[7\\] do not exist"):
        train(compose_train([*overrides, "cv.folds=[7]"]), tmp_path / "run")


def test_misspelt_key_fails_naming_it():
    with pytest.raises(ConfigCompositionException) as error:
        compose_train(["data.roott=/x"])
    assert "roott" in str(error.value.__cause__ or error.value)


def test_every_behavior_config_matches_the_behavior_table():
    from mmnet.data.cy101.behaviors import BEHAVIORS

    for name, b in BEHAVIORS.items():
        cfg = compose_train([f"behavior={name}"])
        assert (cfg.behavior.name, cfg.behavior.folder) == (b.name, b.folder)


_HELP_IN_A_NEW_INTERPRETER = """
import runpy, sys
for script in ("evaluate.py", "predict.py", "export.py"):
    runpy.run_path(script, run_name="entry_point")  # their imports only
sys.argv = ["train.py", "--help"]
try:
    runpy.run_path("train.py", run_name="__main__")
finally:
    heavy = ("torch", "lightning", "optuna")
    print("loaded:", *sorted(m for m in heavy if m in sys.modules), file=sys.stderr)
"""


def test_help_lists_the_groups_without_loading_torch():
    """``--help`` (and a mistyped override, which Hydra rejects before ``main``) answers without loading
    torch, Lightning or Optuna: the entry points import their work inside ``main``, and mmnet's sweeper
    plugin, which Hydra imports on every start, imports Optuna when it sweeps. A new interpreter, since the
    forked ones of `tests.processes` have torch loaded already."""
    done = subprocess.run(
        [sys.executable, "-c", _HELP_IN_A_NEW_INTERPRETER],
        cwd=CONF.parent,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert done.stderr.splitlines()[-1] == "loaded:"
    out = done.stdout
    assert out.startswith("train.py: train and test a model under cross-validation")
    for group in ("behavior:", "data:", "cv:", "task:"):
        assert group in out
    # the choices of data: and model: are their YAMLs only; the schemas are stored outside the groups
    choices = dict(line.split(": ", 1) for line in out.splitlines() if line.startswith(("data: ", "model: ")))
    for group in ("data", "model"):
        assert choices[group].split(", ") == sorted(p.stem for p in (CONF / group).glob("*.yaml"))
        assert "schema" not in choices[group]


@pytest.mark.parametrize(
    ("script", "opening", "key"),
    [
        ("evaluate.py", "evaluate.py: tables and figures", "run_dir: null"),
        ("predict.py", "predict.py: classify one recording", "checkpoint: ???"),
        ("export.py", "export.py: write a categorization checkpoint", "format: onnx"),
    ],
)
def test_the_other_entry_points_help_gives_their_usage_and_config_without_trains_groups(script, opening, key):
    done = run_script(CONF.parent / script, "--help", cwd=CONF.parent)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(opening)
    assert key in done.stdout.splitlines()
    assert "Configuration groups" not in done.stdout and "behavior:" not in done.stdout


def test_models_follow_the_modalities_a_behavior_records(tiny_root, tmp_path):
    overrides = [
        *_tiny_overrides(tiny_root, tmp_path / "cache"),
        *SMALL_MODEL,
        "behavior=look",
        "cv.folds=[0]",
        "trainer.max_epochs=1",
    ]
    assert train(compose_train([*overrides, "model=audio"]), tmp_path / "audio") == {}
    assert (tmp_path / "audio" / "not_applicable.json").is_file()
    assert not (tmp_path / "audio" / "results.json").exists()
    fusion = train(compose_train([*overrides, "model=fusion"]), tmp_path / "fusion")  # look: vision only
    assert [f["fold"] for f in fusion["folds"]] == [0]


def test_experiment_configs_compose():
    paper = compose_train(["experiment=paper"])
    assert list(paper.model.vision.hidden_factors) == [6, 6, 6, 6]
    assert paper.optim.lr == 1e-4
    smoke = compose_train(["experiment=smoke"])
    assert smoke.behavior.name == "hold" and list(smoke.cv.folds) == [0]


def test_ddp_on_cpu_with_two_processes(tiny_root, tmp_path):
    overrides = [
        *_tiny_overrides(tiny_root, tmp_path / "cache"),
        *SMALL_MODEL,
        "behavior=hold",
        "cv.folds=[0]",
        "trainer=ddp",
        "trainer.accelerator=cpu",
        f"hydra.run.dir={tmp_path / 'run'}",
    ]
    # the first process forks from `tests.processes`' server; Lightning starts the second as a new
    # interpreter, ``python train.py ...``, which also shows that train.py starts from nothing
    done = run_script(CONF.parent / "train.py", *overrides, cwd=CONF.parent)
    assert done.returncode == 0, done.stderr[-3000:]
    results = json.loads((tmp_path / "run" / "results.json").read_text())
    assert [f["fold"] for f in results["folds"]] == [0]
    assert (tmp_path / "run" / "train_ddp_process_1.log").is_file()  # the second process ran


def test_bad_input_ends_with_its_message_not_a_traceback(tmp_path):
    (tmp_path / "notes").mkdir()
    command = [
        CONF.parent / "train.py",
        "data=cy101",
        f"data.root={tmp_path}",
        f"hydra.run.dir={tmp_path / 'r'}",
    ]
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    done = run_script(*command, cwd=CONF.parent, env=env)
    assert done.returncode == 1
    assert f"Error: {tmp_path}: not a CY101 root" in done.stderr
    assert "Traceback" not in done.stderr
    full = run_script(*command, cwd=CONF.parent, env=env | {"HYDRA_FULL_ERROR": "1"})
    assert full.returncode == 1 and "Traceback" in full.stderr


@pytest.mark.skipif(torch.cuda.is_available(), reason="asks for a GPU where there is none")
def test_a_bad_config_value_ends_with_its_message_before_any_data_is_read(tmp_path):
    done = run_script(
        CONF.parent / "train.py",
        "data=cy101",
        f"data.root={tmp_path / 'absent'}",  # the GPU check comes first: this folder is never read
        "trainer=gpu",
        f"hydra.run.dir={tmp_path / 'r'}",
        cwd=CONF.parent,
        env={k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"},
    )
    assert done.returncode == 1
    assert "Error: trainer.accelerator=gpu: this machine has no CUDA device" in done.stderr
    assert "Traceback" not in done.stderr


def test_the_reported_errors_are_bad_config_values_and_missing_ones_not_faults(monkeypatch, capsys):
    from omegaconf import OmegaConf

    from mmnet.cli import reported_errors
    from mmnet.errors import ConfigError

    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    with pytest.raises(SystemExit) as ended, reported_errors():
        raise ConfigError("cv.folds=[7]: folds [7] do not exist (0..4)")
    assert ended.value.code == 1
    assert capsys.readouterr().err == "Error: cv.folds=[7]: folds [7] do not exist (0..4)\n"
    with pytest.raises(SystemExit), reported_errors():
        _ = OmegaConf.create({"data": {"root": "???"}}).data.root
    assert (
        capsys.readouterr().err
        == "Error: data.root has no value: give it on the command line (data.root=...)\n"
    )
    with pytest.raises(ValueError, match="a fault"), reported_errors():  # a fault keeps its traceback
        raise ValueError("a fault")
    monkeypatch.setenv("HYDRA_FULL_ERROR", "1")
    with pytest.raises(ConfigError), reported_errors():
        raise ConfigError("model.kind='x': expected ...")


def test_a_key_no_schema_declares_is_refused_before_anything_runs(tmp_path):
    from mmnet.errors import ConfigError

    cfg = compose_train(["+trainer.max_epoch=3", "data=cy101", f"data.root={tmp_path / 'absent'}"])
    with pytest.raises(ConfigError, match=r"^trainer\.max_epoch: no such key"):
        train(cfg, tmp_path / "run")
    assert list(tmp_path.iterdir()) == []
