"""A real tiny run end to end: train, then evaluate (ablation included) and the notebook on its folder."""

from __future__ import annotations

import pytest
from omegaconf import OmegaConf

from mmnet.evaluate import evaluate
from mmnet.run import train
from tests.configs import compose_train
from tests.test_train_entry import SMALL_MODEL, _tiny_overrides

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

from tests.test_notebook import NOTEBOOK, _code_outputs, _with_parameters  # noqa: E402


@pytest.fixture(scope="module")
def tiny_run(tiny_root, tmp_path_factory):
    """fusion on hold, folds 0 and 1, with its config saved where Hydra would save it."""
    run = tmp_path_factory.mktemp("runs") / "fusion_hold"
    cache = tmp_path_factory.mktemp("cache")
    cfg = compose_train([*_tiny_overrides(tiny_root, cache), *SMALL_MODEL, "behavior=hold", "cv.folds=[0,1]"])
    train(cfg, run)
    (run / ".hydra").mkdir()
    OmegaConf.save(cfg, run / ".hydra" / "config.yaml")
    return run


def test_evaluate_writes_every_report_file_of_a_real_run(tiny_run):
    cfg = OmegaConf.create({"run_dir": str(tiny_run), "ablation": True})
    written = evaluate(cfg)
    expected = {
        "accuracy_table.md",
        "accuracy_table.csv",
        "macro_f1_table.md",
        "macro_f1_table.csv",
        "fscore_hold.png",
        "confusion_hold_fusion.png",
        "accuracy_over_time.png",
        "accuracy_over_time.csv",
        "modality_ablation.md",
        "modality_ablation.csv",
    }
    assert expected <= set(written)
    for name in expected:
        assert (tiny_run / "report" / name).stat().st_size > 0
    ablation = (tiny_run / "report" / "modality_ablation.md").read_text()
    for removed in ("vision", "audio", "haptic"):
        assert removed in ablation


def test_the_notebook_recomputes_a_real_runs_predictions(tiny_run, tmp_path):
    nb = _with_parameters(nbformat.read(NOTEBOOK, as_version=4), run_dir=str(tiny_run), recompute=True)
    client = nbclient.NotebookClient(
        nb, kernel_name="python3", timeout=300, resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()
    text = "".join(o["text"] for o in _code_outputs(nb, "text"))
    assert "fusion on hold" in text
    assert "recomputed, all match predictions.pt" in text
    images = [o for o in _code_outputs(nb, "data") if "image/png" in o["data"]]
    assert len(images) == 2
