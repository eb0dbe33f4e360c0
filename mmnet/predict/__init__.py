"""Classify new recordings with a trained categorization checkpoint, without a dataset or the training stack.

A checkpoint carries what preprocessing needs (`~mmnet.spec.Spec`: classes, input shapes, the fold's
normalisation statistics, and ``preprocessing``: behavior, frame count, feature settings), so::

    predictor = Predictor.load("outputs/categorize/.../fold0/checkpoints/best.ckpt")   # or a run folder
    result = predictor.predict("data/cy101_synth/rc_data/ball_base/trial_1/exec_1/shake")
    result.top(5)   # [("ball", 0.61), ("cup", 0.12), ...]

A recording is a CY101 execution folder (its frames found under ``vision_data_part*`` as the reader finds
them) or a `~mmnet.data.cy101.inputs.RawRecording` of in-memory streams. A run folder gives its best fold
by validation accuracy, or with ``ensemble=True`` the mean of its folds' probabilities. Several behaviors
of one object combine by the product of their models' probabilities (`combine`), as the report's
behavior combination does. ``python predict.py`` is the command line (`mmnet.predict.command`);
`Predictor.stream` gives anytime estimates while a behavior runs (`mmnet.predict.stream`).
"""

from mmnet.predict.command import predict_from_config
from mmnet.predict.prediction import Prediction, combine
from mmnet.predict.predictor import Predictor, finished_folds, load_task
from mmnet.predict.stream import Estimate, Stream

__all__ = [
    "Estimate",
    "Prediction",
    "Predictor",
    "Stream",
    "combine",
    "finished_folds",
    "load_task",
    "predict_from_config",
]
