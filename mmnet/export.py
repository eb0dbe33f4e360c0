"""Export a categorization checkpoint to ONNX or TorchScript: a file that runs without mmnet.

The exported graph takes each modality's features as the feature cache stores them (uint8 frames
``[B, T, 3, H, W]``, audio ``[B, 2, F, Ta]`` and torques ``[B, J, Th]`` before normalisation) and returns
class probabilities ``[B, n_classes]``: the fold's normalisation (audio and haptic standardised with its
training statistics, pixels by the model's own first step) is inside it, so only feature extraction
(`mmnet.data.cy101.inputs`) stays outside. The batch size is free. The classes, input names and shapes
and the preprocessing go with the file: ONNX metadata ``mmnet`` and TorchScript extra file
``mmnet.json``, both the same JSON.

    python export.py checkpoint=PATH format=onnx|torchscript [out=FILE]
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from mmnet.files import write_bytes
from mmnet.predict import Predictor

FORMATS = {"onnx": ".onnx", "torchscript": ".pt"}
"""format -> the default file suffix."""


class ProbabilityModel(torch.nn.Module):
    """A categorization network with its input normalisation and softmax, taking the modalities as
    positional tensors in ``modalities`` order (what exporters need).

    Args:
        net: the task's ``model`` (`mmnet.models.classifier`), in eval mode.
        modalities: the model's modalities, in the spec's order.
        normalizer: the spec's ``{modality: {"mean", "std"}}``; vision is normalised by ``net``.
    """

    def __init__(self, net: torch.nn.Module, modalities: list[str], normalizer: dict) -> None:
        super().__init__()
        self.net, self.modalities = net, list(modalities)
        for name in self.modalities:
            if name != "vision":
                stats = normalizer[name]
                self.register_buffer(f"{name}_mean", torch.tensor(stats["mean"], dtype=torch.float32))
                self.register_buffer(f"{name}_std", torch.tensor(stats["std"], dtype=torch.float32))

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        batch = {}
        for name, x in zip(self.modalities, inputs, strict=True):
            if name != "vision":
                x = (x - getattr(self, f"{name}_mean")) / getattr(self, f"{name}_std")
            batch[name] = x
        return torch.softmax(self.net(batch), dim=-1)


def example_inputs(predictor: Predictor, batch: int = 2) -> tuple[torch.Tensor, ...]:
    """Zero inputs of the model's shapes and dtypes for ``batch`` recordings."""
    out = []
    for name in predictor.modalities:
        m = predictor.spec.modalities[name]
        out.append(torch.zeros((batch, *m.shape), dtype=getattr(torch, m.dtype)))
    return tuple(out)


def metadata(predictor: Predictor) -> dict:
    """What a user of the exported file needs to know: classes, inputs, preprocessing, the checkpoint."""
    spec = predictor.spec
    return {
        "classes": list(spec.classes),
        "inputs": {
            n: {"shape": ["batch", *spec.modalities[n].shape], "dtype": spec.modalities[n].dtype}
            for n in predictor.modalities
        },  # fmt: skip
        "output": "probabilities [batch, n_classes]",
        "preprocessing": spec.preprocessing,
        "checkpoint": predictor.where[0],
    }


def export(checkpoint: Path | str, format: str, out: Path | str | None = None) -> Path:
    """Write ``checkpoint``'s model as ``format`` to ``out`` (default: beside it, ``best.onnx`` or
    ``best.pt``), atomically; returns the path.

    Raises:
        ValueError: for an unknown format, or a checkpoint `mmnet.predict.load_task` refuses.
        FileNotFoundError: for a missing checkpoint.
    """
    if format not in FORMATS:
        raise ValueError(f"format={format!r}: expected one of {sorted(FORMATS)}")
    predictor = Predictor.from_checkpoint(checkpoint)
    task = predictor.tasks[0]
    model = ProbabilityModel(task.model, predictor.modalities, predictor.spec.normalizer).eval()
    out = Path(out) if out is not None else Path(checkpoint).with_suffix(FORMATS[format])
    info = json.dumps(metadata(predictor))
    example = example_inputs(predictor)
    tmp = out.with_name(f".{out.name}.export")  # the exporters write a path; it is renamed in whole
    try:
        with torch.no_grad():
            if format == "torchscript":
                traced = torch.jit.trace(model, example, check_trace=False)
                torch.jit.save(traced, str(tmp), _extra_files={"mmnet.json": info})
            else:
                _export_onnx(model, example, predictor.modalities, tmp, info)
        write_bytes(out, tmp.read_bytes())
    finally:
        tmp.unlink(missing_ok=True)
    return out


def export_from_config(cfg) -> Path:
    """What ``python export.py`` does; prints where the file went."""
    path = export(cfg.checkpoint, cfg.format, cfg.out)
    print(f"{cfg.format} model of {cfg.checkpoint} -> {path}")
    return path


def _export_onnx(model, example, modalities: list[str], path: Path, info: str) -> None:
    import onnx

    dynamic = {name: {0: "batch"} for name in [*modalities, "probabilities"]}
    torch.onnx.export(
        model, example, str(path), input_names=list(modalities), output_names=["probabilities"],
        dynamic_axes=dynamic, dynamo=False,
    )  # fmt: skip
    graph = onnx.load(str(path))
    graph.metadata_props.add(key="mmnet", value=info)
    onnx.save(graph, str(path))
