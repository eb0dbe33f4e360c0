"""Dataclass schemas behind the Hydra config groups, registered in Hydra's ConfigStore.

Grouped by task family: the shared base of the data configs, then ``categorize`` (exploration / CY101
data, behaviors, the multimodal classifier), ``segment`` ('making cereal' data, the HMMs and neural
segmenters), ``contents`` (bottle data, actions, the contents classifiers), then the training-wide
groups (cv, optim, trainer, callbacks, eval, task) and the top level, and last the evaluate job.

The top-level schema types every group, so a misspelt key (``data.roott=...``) fails naming the key.
``data`` and ``model`` differ by task family, so the top level cannot type them: each YAML of those
groups names its family's schema first in its defaults list, e.g. ``- /exploration_schema@_here_``.
The schemas are stored at the root of the ConfigStore (not inside the ``data`` or ``model`` group),
so ``python train.py --help`` lists only real choices; ``tests/test_config.py`` checks that every
composed node is typed.
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf

from mmnet.data.cy101.features import ExplorationFeatures
from mmnet.data.cy101.handcrafted import HandcraftedFeatures

# --- shared ----------------------------------------------------------------------------------------


@dataclass
class BaseDataConfig:
    """What every dataset config has: its name, on-disk layout and root, how to treat bad input, the
    synthetic generator that writes it when missing (null for real data), its features and loading.

    Each family's subclass sets its ``layout`` and ``batch_size`` defaults and the types of
    ``generate`` and ``features``.
    """

    name: str = MISSING
    layout: str = MISSING
    root: str = MISSING
    synthetic: bool = False
    on_bad: str = "error"
    generate: Any = None
    features: Any = MISSING
    batch_size: int = MISSING
    num_workers: int = 0
    pin_memory: bool = False


# --- categorize: exploration data (CY101), behaviors, the multimodal classifier ----------------------


@dataclass
class ExploreSynthConfig:
    """Settings of the synthetic generator that writes a missing dataset (`mmnet.data.synth`)."""

    seed: int = 0
    objects_per_category: int = 5
    trials: int = 5
    categories: list[str] | None = None


@dataclass
class ExplorationDataConfig(BaseDataConfig):
    """An exploration dataset (CY101 layout): where it lives, how to treat bad input, its features."""

    layout: str = "cy101"
    generate: ExploreSynthConfig | None = None
    features: ExplorationFeatures = field(default_factory=ExplorationFeatures)
    batch_size: int = 5


@dataclass
class BehaviorConfig:
    """An exploratory behavior by the paper's name and its CY101 folder."""

    name: str = MISSING
    folder: str = MISSING


@dataclass
class VisionModelConfig:
    """TT-GRU over frames; ``in_factors`` null factors 3*H*W into ``len(hidden_factors)`` factors."""

    in_factors: list[int] | None = None
    hidden_factors: list[int] = field(default_factory=lambda: [4, 4, 4, 4])
    ranks: list[int] = field(default_factory=lambda: [1, 4, 4, 4, 1])
    dropout: float = 0.0


@dataclass
class CNNModelConfig:
    dropout: float = 0.0


@dataclass
class ClassifierModelConfig:
    """Encoders per modality and a fusion (`mmnet.models.classifier.build_classifier`).

    ``fusion`` holds ``name`` (single, early, late, learned, gated) and that fusion's options, which the
    builder checks by name. ``schedule`` (`mmnet.tasks.categorize.schedules`): ``joint`` (encoders and
    fusion trained together, the paper's), ``staged`` (modality networks trained alone, frozen, then the
    fusion layer trained) or ``late`` (the modality networks' probabilities averaged, nothing more trained).
    """

    name: str = "fusion"
    schedule: str = "joint"
    modalities: list[str] = field(default_factory=lambda: ["vision", "audio", "haptic"])
    vision: VisionModelConfig = field(default_factory=VisionModelConfig)
    audio: CNNModelConfig = field(default_factory=CNNModelConfig)
    haptic: CNNModelConfig = field(default_factory=CNNModelConfig)
    fusion: Any = field(default_factory=lambda: {"name": "learned"})


@dataclass
class SVMModelConfig:
    """The SVM baseline of paper 002's Table I (`mmnet.tasks.categorize.svm`): hand-crafted ``features``
    per modality (`mmnet.data.cy101.handcrafted.HandcraftedFeatures`), one SVC per modality with the
    (kernel, C) of ``kernels`` x ``C`` most accurate on the fold's validation objects (``gamma`` of the rbf
    kernel: ``scale``, ``auto`` or a number), combined weighted by each SVM's accuracy on the training
    objects. ``kind: svm`` makes the categorize job fit it instead of training a network."""

    name: str = "svm"
    kind: str = "svm"
    modalities: list[str] = field(default_factory=lambda: ["vision", "audio", "haptic"])
    kernels: list[str] = field(default_factory=lambda: ["linear", "rbf"])
    C: list[float] = field(default_factory=lambda: [0.01, 0.1, 1.0, 10.0, 100.0])
    gamma: Any = "scale"
    features: HandcraftedFeatures = field(default_factory=HandcraftedFeatures)


# --- segment: 'making cereal' data, the classical HMMs and the neural segmenters --------------------


@dataclass
class CerealSynthConfig:
    """Settings of the synthetic 'making cereal' generator (`mmnet.data.cereal.synth.generate`)."""

    seed: int = 0
    subjects: int = 8
    recordings_per_subject: int = 6


@dataclass
class CerealFeaturesConfig:
    """The paper's features of a cereal recording, at the audio feature rate (120 Hz).

    ``audio_coefficients`` is n of the paper's a[1..n]: the first n of the 39 HTK MFCC dimensions, in
    HTK's ``MFCC_0_D_A`` order (c1..c12, c0, then their deltas and delta-deltas), so a[1..5] = c1..c5;
    the paper found n = 5 best. ``pose`` is one
    of the paper's pose-pair combinations: d, d+theta, d+d_theta, d+theta+d_theta. ``channel`` is the
    microphone used (the paper uses one of the four).
    """

    audio_coefficients: int = 5
    pose: str = "d"
    channel: int = 0


@dataclass
class CerealDataConfig(BaseDataConfig):
    """A 'making cereal' dataset (cereal layout): recordings of subjects, audio + object poses + labels.

    ``labels``: ``all`` (the 6 sub-actions and garbage) or ``pour`` (the paper's Table III: pour milk,
    pour cereals, and every other frame garbage)."""

    layout: str = "cereal"
    generate: CerealSynthConfig | None = None
    features: CerealFeaturesConfig = field(default_factory=CerealFeaturesConfig)
    batch_size: int = 4
    labels: str = "all"


@dataclass
class HMMConfig:
    """The paper's per-label left-to-right HMMs (Baum-Welch) and their free-loop composite.

    ``emission``: ``diag`` or ``full`` Gaussian, or ``gmm`` (``components`` Gaussians with
    ``covariance`` diag or full). ``exit_prob``: in the composite, the probability of leaving a label
    model's last state for the first state of the next label model. ``pair_specific``: each sub-action
    model sees only its object pair's pose features (the paper's training). ``grammar``: constrain the
    composite to sub-action orders the task allows (an open before its pour before its close).
    ``state_priors`` (neural HMM head): emissions are the network's state posteriors divided by their
    running mean (scaled likelihoods); ``None``: on for transcript supervision, off for frame labels.
    """

    states: int = 3
    emission: str = "full"
    components: int = 1
    covariance: str = "diag"
    iterations: int = 20
    tol: float = 1e-4
    min_covar: float = 1e-3
    exit_prob: float = 0.05
    pair_specific: bool = True
    grammar: bool = False
    state_priors: bool | None = None


@dataclass
class SequenceEncoderConfig:
    """A per-frame encoder over the feature streams: ``bigru`` or ``tcn`` (dilated temporal convolutions)."""

    name: str = "bigru"
    hidden: int = 64
    layers: int = 2
    kernel: int = 5
    dropout: float = 0.1


@dataclass
class SegmentModelConfig:
    """A segmentation model (`mmnet.tasks.segment`): the paper's classical HMMs or a neural encoder + head.

    ``kind``: ``hmm`` (classical, trained by Baum-Welch) or ``neural`` (trained by gradient descent with
    Lightning). ``modalities``: ``audio``, ``pose`` or both; ``fusion``: ``early`` (features
    concatenated, the paper's O_t), ``late`` (per-modality scores summed) or ``learned`` (neural: the
    per-modality encodings through a trained layer; classical: per-modality score weights fitted on the
    validation recordings). Neural: ``head`` ``hmm`` (differentiable HMM, negative log forward
    likelihood) or ``ctc``; ``supervision`` ``frames`` (frame labels) or ``transcript`` (only the order
    of sub-actions; CTC always uses the transcript); ``frame_stride`` averages that many 120 Hz feature
    frames into one network step.

    Transcript supervision (`mmnet.tasks.segment.task`): ``transcript_loss`` ``viterbi`` (Viterbi training
    with a length model: each step trains on the transcript's best explicit-duration alignment under the
    current network, the first ``warmup_epochs`` epochs on the flat start, a uniform segmentation) or
    ``forward`` (HMM head: the transcript chain's forward likelihood; CTC: CTC over the whole recording);
    ``length_std``: standard deviation of the log segment length of the length model (log-normal,
    centred on the training transcripts' mean segment length). ``decoder``: ``segmental``
    (explicit-duration Viterbi with the length model; needs ``viterbi``) or ``frames`` (HMM head: Viterbi
    through its composite; CTC: best path and forced alignment); ``None``: segmental for transcripts with
    ``viterbi``, frames otherwise. ``grammar``: decode through the task's order constraints; ``None``: on
    for transcripts with ``viterbi``, ``hmm.grammar`` otherwise.

    ``restarts`` (neural): train each fold that many times from different initialisations (restart ``r``
    seeded ``seed + fold + 1000 r``; restart 0 is the single run's) and keep the one that scores best on
    the validation recordings by the checkpoint's own criterion (`mmnet.tasks.segment.neural`): Viterbi
    training from transcripts can settle in a wrong alignment, which the validation transcripts reveal.
    """

    name: str = "hmm"
    kind: str = "hmm"
    modalities: list[str] = field(default_factory=lambda: ["audio"])
    fusion: str = "early"
    hmm: HMMConfig = field(default_factory=HMMConfig)
    encoder: SequenceEncoderConfig = field(default_factory=SequenceEncoderConfig)
    head: str = "hmm"
    supervision: str = "frames"
    frame_stride: int = 4
    transcript_loss: str = "viterbi"
    warmup_epochs: int = 3
    length_std: float = 0.7
    decoder: str | None = None
    grammar: bool | None = None
    restarts: int = 1


# --- contents: bottle data, actions, the contents classifiers --------------------------------------


@dataclass
class BottleSynthConfig:
    """Settings of the synthetic bottle generator (`mmnet.data.bottles.synth.generate`)."""

    seed: int = 0
    trials: int = 20


@dataclass
class BottleFeaturesConfig:
    """Clip features: 21 MFCC per 30 ms Hamming window every 15 ms (Bi-GRU) and VGGish log-mel patches.

    ``noise_threshold_db``: the paper's noise threshold, frames quieter than it (dB re full scale)
    dropped; null keeps every frame.
    """

    noise_threshold_db: float | None = None


@dataclass
class BottleDataConfig(BaseDataConfig):
    """A bottle-contents dataset (bottles layout): 6 s clips of content x fill x action x trial."""

    layout: str = "bottles"
    generate: BottleSynthConfig | None = None
    features: BottleFeaturesConfig = field(default_factory=BottleFeaturesConfig)
    batch_size: int = 32


@dataclass
class ActionConfig:
    """The manipulation action(s) a contents model hears: yaw, roll, pitch, shake, or all (one random
    segment of each of the four, concatenated)."""

    name: str = MISSING


@dataclass
class ContentsModelConfig:
    """A bottle-contents classifier: ``bigru`` (the paper's Bi-GRU over MFCC frames) or ``vggish`` (the
    VGGish architecture trained from scratch on log-mel patches; ``width`` scales its channels: 1.0 is the
    published network)."""

    name: str = "bigru"
    kind: str = "bigru"
    hidden: int = 128
    layers: int = 2
    dropout: float = 0.1
    width: float = 1.0


# --- sort: tabletop scenes and instructions, the grounding model -----------------------------------


@dataclass
class SceneSynthConfig:
    """Settings of the synthetic scenes generator (`mmnet.data.scenes.synth.generate`)."""

    seed: int = 0
    scenes: int = 180


@dataclass
class SceneFeaturesConfig:
    """``image_size``: the grounding model's input ``[width, height]`` in pixels (multiples of 32); the
    640 x 480 camera images are resized to it once (area interpolation)."""

    image_size: list[int] = field(default_factory=lambda: [256, 192])


@dataclass
class SceneDataConfig(BaseDataConfig):
    """A sorting scenes dataset (scenes layout): images, object boxes, instructions.

    ``batch_size`` counts scenes; ``expressions_per_scene`` instruction parts are drawn from a training
    scene each time it is seen; ``augment`` flips training scenes (left-right, swapping the words left
    and right, and top-bottom).
    """

    layout: str = "scenes"
    generate: SceneSynthConfig | None = None
    features: SceneFeaturesConfig = field(default_factory=SceneFeaturesConfig)
    batch_size: int = 8
    expressions_per_scene: int = 8
    augment: bool = True


@dataclass
class GroundingModelConfig:
    """The one-stage grounding model (`mmnet.models.grounding.GroundingModel`): the Darknet-style
    backbone's ``widths`` (stem and four stages) and residual ``blocks`` per stage, the Bi-GRU's
    ``text_hidden`` units per direction, the ``fusion`` channels of its three levels, the ``head``'s
    channels, ``anchors`` shapes fitted by k-means on the training boxes, the regression's weight in the
    loss (``box_weight``), and which boxes count as candidates of a sound expression: probability at least
    ``candidate_ratio`` times the best, after non-maximum suppression at ``candidate_iou``."""

    name: str = "grounding"
    widths: list[int] = field(default_factory=lambda: [16, 32, 64, 128, 256])
    blocks: list[int] = field(default_factory=lambda: [1, 2, 2, 2])
    text_hidden: int = 128
    fusion: list[int] = field(default_factory=lambda: [128, 128, 64])
    head: int = 128
    anchors: int = 3
    box_weight: float = 1.0
    candidate_ratio: float = 0.1
    candidate_iou: float = 0.3


# --- training-wide: cross-validation, optimiser, trainer, callbacks, eval, task, the top level -------


@dataclass
class CVConfig:
    """Cross-validation.

    ``kind``: ``object`` (CY101 object-based k-fold), ``group`` (subject-based k-fold), ``random`` (the
    cereal paper's protocol: ``repeats`` random splits of the recordings, ``test_fraction`` of them tested,
    ``val_fraction`` of the rest validating, drawn with ``seed``) or ``per_class`` (the bottle paper's
    5:1 train/test split per class by trial, ``repeats`` splits drawn with seeds ``seed + i``, a 4:1 split
    of the training trials validating). ``folds`` null runs them all. ``validation`` (object folds):
    ``objects`` selects the checkpoint on each fold's validation objects; ``none`` trains on every
    non-test object (the paper's 4 of 5) for ``trainer.max_epochs`` and keeps the last checkpoint.
    """

    kind: str = "object"
    validation: str = "objects"
    k: int = 5
    folds: list[int] | None = None
    repeats: int = 10
    test_fraction: float = 0.25
    val_fraction: float = 0.2
    seed: int = 0


@dataclass
class OptimConfig:
    """Adam; weight decay is the L2 penalty and acts in every update."""

    lr: float = 1e-3
    weight_decay: float = 0.0
    label_smoothing: float = 0.0


@dataclass
class TrainerConfig:
    """Arguments of `lightning.Trainer` that runs each fold."""

    max_epochs: int = 5
    accelerator: str = "auto"
    devices: Any = 1
    strategy: str = "auto"
    precision: str = "32-true"
    deterministic: bool = True
    gradient_clip_val: float | None = None
    log_every_n_steps: int = 10
    limit_train_batches: float = 1.0


@dataclass
class EarlyStoppingConfig:
    enabled: bool = False
    patience: int = 10


@dataclass
class CallbacksConfig:
    early_stopping: EarlyStoppingConfig = field(default_factory=EarlyStoppingConfig)


@dataclass
class EvalConfig:
    """``time_steps`` interaction-time fractions (0.1 .. 1) at which test predictions are also saved."""

    time_steps: int = 10


@dataclass
class IncrementalConfig:
    """``task=incremental`` (`mmnet.tasks.categorize.incremental`): ``base`` categories first, the others
    added one at a time in a draw seeded by ``order_seed`` (the same on every fold); each addition
    fine-tunes ``epochs`` epochs; ``memory`` old training examples at most are rehearsed (iCaRL-style),
    with distillation of the previous network at ``distill_temperature``, weighted ``distill_weight``."""

    base: int = 15
    order_seed: int = 0
    epochs: int = 5
    memory: int = 60
    distill_weight: float = 1.0
    distill_temperature: float = 2.0


@dataclass
class TaskConfig:
    """The task family: ``categorize`` (exploration data), ``incremental`` (exploration data, categories
    added one at a time, set by ``incremental``), ``segment`` (cereal recordings), ``contents`` (bottle
    clips) or ``sort`` (scenes, instructions and bottle clips).

    ``label`` names a run within its model's folder (``outputs/<task>/<data>/<model>/<label>/``): the
    behavior for categorization, the feature setting for segmentation, action and target for contents.

    ``sort`` only: ``contents_run`` is a finished ``task=contents`` run whose model listens to the bottles
    (null: the job trains one first, composed with ``contents_overrides``, into ``<run>/contents/``);
    ``stop_tolerance`` is how much validation success the early-stopping threshold may give up against
    listening to every candidate bottle.
    """

    name: str = "categorize"
    label: str = "${behavior.name}"
    contents_run: str | None = None
    contents_overrides: list[str] = field(default_factory=list)
    stop_tolerance: float = 0.01
    incremental: IncrementalConfig = field(default_factory=IncrementalConfig)


@dataclass
class TrainConfig:
    """The top level. ``data`` and ``model`` differ by task family: each of their YAML files names its
    schema in its defaults list (``/exploration_schema@_here_``, ``/cereal_schema@_here_``,
    ``/bottles_schema@_here_``, ``/scenes_schema@_here_``, ``/classifier_schema@_here_``,
    ``/segmenter_schema@_here_``, ``/contents_schema@_here_``, ``/grounding_schema@_here_``), so their
    keys are checked too (`tests/test_config.py` fails on a YAML that forgets it). ``behavior`` applies
    to exploration data only; ``action`` and ``target`` (``content`` or ``content_fill``) to bottle data.
    ``threads``: torch's intra-op threads of each of the run's processes (`mmnet.run.configure_threads`);
    null: the machine's cores shared among the jobs of a parallel sweep (``hydra/launcher=parallel``) and
    the folds that train at once. ``parallel_folds``: folds trained at once, each in a forked process
    (`mmnet.run.fold_workers`); null: on a CPU, as many as finish the folds soonest on this job's share
    of the cores (at most 5 cores; `mmnet.tasks.parallel.quickest_workers`), a fold starting beside
    others only while no other job's tasks are runnable; 1 on an accelerator or in a distributed run.
    """

    task: TaskConfig = field(default_factory=TaskConfig)
    data: Any = MISSING
    behavior: BehaviorConfig = field(default_factory=BehaviorConfig)
    cv: CVConfig = field(default_factory=CVConfig)
    model: Any = MISSING
    action: ActionConfig | None = None
    target: str = "content"
    optim: OptimConfig = field(default_factory=OptimConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    callbacks: CallbacksConfig = field(default_factory=CallbacksConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    output_dir: str = "outputs/run"
    seed: int = 0
    cache_dir: str = ".cache/features"
    workers: int = 0
    threads: int | None = None
    parallel_folds: int | None = None
    progress: bool = True


# --- evaluate: the report job (evaluate.py) --------------------------------------------------------


@dataclass
class EvaluateExampleConfig:
    """``example``: the test example ``OBJECT/EXEC`` whose category estimates over time the report plots
    (paper 002's Fig. 7); null: each run's first test example."""

    example: str | None = None


@dataclass
class EvaluateConfig:
    """``conf/evaluate.yaml``: the run or sweep to report on, whether to run the modality ablation, and the
    example of the estimates-over-time plots."""

    run_dir: str | None = None
    ablation: bool = True
    eval: EvaluateExampleConfig = field(default_factory=EvaluateExampleConfig)


# --- predict: classify recordings with a checkpoint (predict.py) -------------------------------------


@dataclass
class PredictConfig:
    """``conf/predict.yaml``: ``checkpoint`` a fold's checkpoint file or a run folder (its best fold by
    validation accuracy, or with ``ensemble`` the mean of its folds), or a list of them, one per behavior,
    whose probabilities multiply; ``recording`` a CY101 execution folder of that behavior, or the folder
    holding the behavior folders (``.../exec_<k>``), which several checkpoints need. ``stream`` replays the
    recording through `~mmnet.predict.Predictor.stream`, ``update_s`` of it per update."""

    checkpoint: Any = MISSING
    recording: str = MISSING
    top_k: int = 5
    ensemble: bool = False
    allow_missing: bool = False
    json: bool = False
    device: str = "cpu"
    stream: bool = False
    update_s: float = 0.1
    realtime: bool = True
    duration_s: float | None = None
    known_length: bool = False


@dataclass
class ExportConfig:
    """``conf/export.yaml``: a categorization checkpoint file, the format (``onnx`` or ``torchscript``) and
    the output file (null: beside the checkpoint)."""

    checkpoint: str = MISSING
    format: str = "onnx"
    out: str | None = None


# --- registration ------------------------------------------------------------------------------------

SCHEMAS: dict[str, type] = {
    "train_schema": TrainConfig,
    "evaluate_schema": EvaluateConfig,
    "predict_schema": PredictConfig,
    "export_schema": ExportConfig,
    "exploration_schema": ExplorationDataConfig,
    "classifier_schema": ClassifierModelConfig,
    "svm_schema": SVMModelConfig,
    "cereal_schema": CerealDataConfig,
    "segmenter_schema": SegmentModelConfig,
    "bottles_schema": BottleDataConfig,
    "contents_schema": ContentsModelConfig,
    "scenes_schema": SceneDataConfig,
    "grounding_schema": GroundingModelConfig,
}
"""ConfigStore name -> schema. All are stored at the ConfigStore's root, in no config group, so that no
group's ``--help`` choices list them; a YAML in a group includes its schema with an absolute path into
its own package: ``- /<name>@_here_``."""


def unknown_keys(cfg: DictConfig, prefix: str = "") -> list[str]:
    """The keys of ``cfg`` (dotted, from its root) that a node typed by a dataclass schema does not
    declare: only a ``+key=value`` override adds such a key (``+trainer.max_epoch=3`` gives
    ``trainer.max_epoch``), and nothing reads it."""
    schema = OmegaConf.get_type(cfg)
    declared = {f.name for f in dataclasses.fields(schema)} if dataclasses.is_dataclass(schema) else None
    found = []
    for key in cfg:
        if declared is not None and key not in declared:
            found.append(f"{prefix}{key}")
            continue
        node = cfg._get_node(key)
        if isinstance(node, DictConfig) and not node._is_missing() and not node._is_none():
            found += unknown_keys(node, f"{prefix}{key}.")
    return found


def digest(text: str) -> str:
    """The first 12 hex digits of the SHA-1 of ``text``: ``${digest:...}`` in a config, e.g. a folder name
    that stands for a long override list (a search trial's ``${hydra.job.override_dirname}``)."""
    return hashlib.sha1(str(text).encode()).hexdigest()[:12]


def bfloat16_is_fast(accelerator: str) -> bool:
    """Whether ``accelerator`` (Lightning's name; ``auto``: a GPU where CUDA is available) computes in
    bfloat16 faster than in float32: a GPU, or a CPU with bfloat16 units (AVX-512 BF16 or AMX). On a CPU
    without them bfloat16 autocast ran the main job's training step 5.6x slower than float32."""
    import torch

    if accelerator in ("gpu", "cuda") or (accelerator == "auto" and torch.cuda.is_available()):
        return True
    units = (
        getattr(torch.cpu, name, lambda: False)
        for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported")
    )
    return any(unit() for unit in units)


def mixed_where_fast(mixed: str, accelerator: str) -> str:
    """``${mixed_where_fast:bf16-mixed,${trainer.accelerator}}`` in a config: ``mixed`` where bfloat16
    is fast (`bfloat16_is_fast`), else ``32-true``."""
    return mixed if bfloat16_is_fast(accelerator) else "32-true"


def register() -> None:
    """Register the schemas and the ``digest`` and ``mixed_where_fast`` resolvers (idempotent);
    `train.py`, `evaluate.py` and the tests call it before composing."""
    store = ConfigStore.instance()
    for name, node in SCHEMAS.items():
        store.store(name=name, node=node)
    OmegaConf.register_new_resolver("digest", digest, replace=True)
    OmegaConf.register_new_resolver("mixed_where_fast", mixed_where_fast, replace=True)


register()
