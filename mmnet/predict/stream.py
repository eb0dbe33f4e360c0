"""Anytime estimates while a behavior runs: feed its streams as they arrive, get the estimate so far.

::

    stream = predictor.stream()                      # the behavior's nominal length; or duration_s=...
    for frames, audio, torque_times_s, torques in robot:   # chunks of any sizes
        estimate = stream.update(frames, audio, torque_times_s, torques)
        if estimate:
            print(estimate.fraction, estimate.prediction.top(3), estimate.latency_s)
    final = stream.finish()                          # the whole recording, as `Predictor.predict` gives it

An estimate at fraction ``f`` of the interaction is the report's accuracy-over-time estimate (paper 002's
Fig. 8, `mmnet.tasks.categorize.task.truncate`): each input keeps its first ``kept_steps(f, L)`` steps,
audio and haptic are zero (the training mean) after them, and the vision sequence repeats its last kept
frame. Each update gives the largest ``f`` whose kept steps have all arrived (`StreamingInputs`: audio is
the last, about 70 ms behind), and with a `Timeline.of` the recording the estimates equal the offline
truncation's (`tests/test_stream.py`).

What an update recomputes: the new frames go through the TT-GRU's input map once each, and its state
after every frame is kept, so an estimate runs only the recurrence over the repeated-frame tail (a
256-wide GRU step per frame); the audio and haptic CNNs see the whole zero-padded input each time (their
receptive fields span it).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch
from torch.nn import functional as F

from mmnet.data.blas import one_blas_thread
from mmnet.data.cy101.behaviors import VIDEO_RATE_HZ
from mmnet.data.cy101.inputs import RawRecording, normalise
from mmnet.data.cy101.streaming import StreamingInputs, Timeline, kept_steps
from mmnet.predict.prediction import Prediction

VISION = "vision"


@dataclass(frozen=True)
class Estimate:
    """The estimate of the interaction so far.

    Attributes:
        fraction: the fraction of the interaction it covers, in (0, 1].
        time_s: that fraction of the timeline's duration (s).
        prediction: the class probabilities.
        kept: the time steps of each input it saw.
        latency_s: the wall time of the update that gave it (feeding, features and models), or of
            `Stream.estimate`.
    """

    fraction: float
    time_s: float
    prediction: Prediction
    kept: dict[str, int]
    latency_s: float


class _VisionState:
    """One model's TT-GRU run over the final frames so far: its input gates and its state after each."""

    def __init__(self, encoder) -> None:
        self.encoder = encoder
        self.gates: list[torch.Tensor] = []  # [1, 3H] per frame
        self.states = [torch.zeros(1, encoder.gru.hidden_size)]  # after 0, 1, ... frames

    @property
    def seen(self) -> int:
        """Frames run so far."""
        return len(self.gates)

    @torch.no_grad()
    def advance(self, new: np.ndarray) -> None:
        """Run the frames after those seen, ``new`` uint8 ``[k, 3, H, W]``."""
        if not len(new):
            return
        gates = self.encoder.gru.input_map(self.encoder.frames(torch.from_numpy(new)[None]))[0]
        for row in gates:
            self.gates.append(row[None])
            self.states.append(self.encoder.gru.step(row[None], self.states[-1]))

    @torch.no_grad()
    def summary(self, kept: int, length: int) -> torch.Tensor:
        """``[1, H]``: the state after ``kept`` frames, then the last of them ``length - kept`` times more."""
        h = self.states[kept]
        for _ in range(length - kept):
            h = self.encoder.gru.step(self.gates[kept - 1], h)
        return h


class _ConvState:
    """One model's CNN (`~mmnet.models.encoders.AudioCNN`, `~mmnet.models.encoders.HapticCNN`) over an
    input that is zero after its first ``kept`` steps: the first convolution's padded input and output
    are kept, and a change of ``kept`` recomputes only the output rows whose window reaches the changed
    steps (a tenth of them for 100 ms updates of shake's audio)."""

    def __init__(self, encoder, length: int) -> None:
        self.encoder, self.conv = encoder, encoder.conv1
        self.kernel = self.conv.kernel_size[0]
        self.top = self.conv.same[2]  # rows padded before the first time step
        zeros = torch.zeros(1, *encoder.input_shape)
        with torch.no_grad():
            self.padded = F.pad(encoder.image(zeros), self.conv.same)
            self.out = self.conv(encoder.image(zeros))
        self.length, self.kept = length, 0

    @torch.no_grad()
    def summary(self, x: np.ndarray) -> torch.Tensor:
        """``[1, out_features]`` of the input whose first steps are ``x`` (normalised, ``[..., kept]``)."""
        kept = x.shape[-1]
        lo, hi = min(self.kept, kept), max(self.kept, kept)
        if hi > lo:
            full = np.zeros((1, *self.encoder.input_shape), np.float32)
            full[..., :kept] = x
            image = self.encoder.image(torch.from_numpy(full))
            rows = slice(self.top + lo, self.top + hi)
            self.padded[:, :, rows, self.conv.same[0] : self.padded.shape[3] - self.conv.same[1]] = image[
                :, :, lo:hi
            ]
            first = max(0, self.top + lo - self.kernel + 1)
            last = min(self.length, self.top + hi)
            window = self.padded[:, :, first : last + self.kernel - 1]
            self.out[:, :, first:last] = F.conv2d(window, self.conv.weight, self.conv.bias)
            self.kept = kept
        return self.encoder.head(self.out)


class Stream:
    """A predictor's anytime estimates over one interaction (make one with `Predictor.stream`).

    Args:
        predictor: a `~mmnet.predict.Predictor` (one model or an ensemble).
        timeline: each stream's length in the whole interaction (see `Timeline`).
        audio_rate_hz: the rate of the audio chunks (default: the features' rate).
        modalities: the streams that will be fed (default: all the model reads).
    """

    def __init__(self, predictor, timeline: Timeline, audio_rate_hz: float | None, modalities) -> None:
        self.predictor = predictor
        self.modalities = tuple(modalities)
        self.timeline = timeline
        self.inputs = StreamingInputs(predictor.preprocessing, self.modalities, timeline, audio_rate_hz)
        self.lengths = self.inputs.lengths
        self._vision = [
            _VisionState(task.model.encoders[VISION]) for task in predictor.tasks if VISION in self.modalities
        ]
        self._convs = [
            {m: _ConvState(task.model.encoders[m], self.lengths[m]) for m in self.modalities if m != VISION}
            for task in predictor.tasks
        ]

    @property
    def fraction(self) -> float:
        """The largest fraction of the interaction an estimate can cover now (0 before every stream has
        given a final step)."""
        return self.inputs.fraction()

    def update(
        self,
        frames: np.ndarray | None = None,
        audio: np.ndarray | None = None,
        torque_times_s: np.ndarray | None = None,
        torques: np.ndarray | None = None,
    ) -> Estimate | None:
        """Feed the next chunks (see `StreamingInputs.push`) and return the estimate at `fraction`, or
        None while some stream has no final step yet.

        Raises:
            ValueError: for a chunk of the wrong shape or type (nothing of it is kept).
        """
        start = time.perf_counter()
        with one_blas_thread():
            self.inputs.push(frames, audio, torque_times_s, torques)
            fraction = self.fraction
            return self._estimate(fraction, start) if fraction > 0 else None

    def estimate(self, fraction: float) -> Estimate:
        """The estimate at ``fraction`` of the interaction, which must be in (0, `fraction`].

        Raises:
            ValueError: for a fraction outside that range.
        """
        if not 0 < fraction <= self.fraction:
            raise ValueError(
                f"fraction must be in (0, {self.fraction:.4f}] (what has arrived), got {fraction}"
            )
        with one_blas_thread():
            return self._estimate(fraction, time.perf_counter())

    def finish(self, allow_missing: bool = False) -> Prediction:
        """The whole recording's prediction, from everything fed (`Predictor.predict` of it)."""
        return self.predictor.predict(self.inputs.recording(), allow_missing)

    @torch.no_grad()
    def _estimate(self, fraction: float, start: float) -> Estimate:
        kept = {m: kept_steps(fraction, n) for m, n in self.lengths.items()}
        raw = self.inputs.inputs({m: k for m, k in kept.items() if m != VISION})
        if self._vision and kept[VISION] > self._vision[0].seen:  # every model has seen the same frames
            new = self.inputs.frames(self._vision[0].seen, kept[VISION])
            for state in self._vision:
                state.advance(new)
        probs = []
        for k, task in enumerate(self.predictor.tasks):
            model = task.model
            features = {}
            if VISION in kept:
                features[VISION] = self._vision[k].summary(kept[VISION], self.lengths[VISION])
            for name, x in normalise(raw, task.spec.normalizer).items():
                features[name] = self._convs[k][name].summary(x)
            probs.append(torch.softmax(model.fusion(features, None).double(), dim=-1))
        p = torch.stack(probs).mean(0)[0].numpy()
        prediction = Prediction(
            self.predictor.classes, p, self.modalities, (self.predictor.behavior,), "stream"
        )
        return Estimate(
            fraction, fraction * self.timeline.duration_s, prediction, kept, time.perf_counter() - start
        )


def replay(
    stream: Stream, recording: RawRecording, update_s: float = 0.1, realtime: bool = False
) -> Iterator[tuple[float, Estimate | None]]:
    """Feed a recorded interaction to ``stream`` as it was recorded, ``update_s`` seconds of it per update.

    Frame ``j`` arrives at ``j / 10`` s, audio sample ``k`` at ``k / rate``, a torque sample at its time
    after the first; every stream starts at 0. With ``realtime`` each update waits for its moment, so the
    replay takes as long as the interaction did.

    Yields:
        ``(t, estimate)``: the replay time (s) of each update and what it gave (None before every stream
        has a final step).
    """
    if not update_s > 0:
        raise ValueError(f"update_s must be positive, got {update_s!r}")
    frames, audio = recording.frames, recording.audio
    times = recording.torque_times_s
    torque_t = None if times is None else np.asarray(times, np.float64) - times[0]
    ends = [0.0]
    if frames is not None:
        ends.append((len(frames) - 1) / VIDEO_RATE_HZ)
    if audio is not None:
        ends.append(len(audio) / recording.audio_rate_hz)
    if torque_t is not None:
        ends.append(float(torque_t[-1]))
    fed = {"frames": 0, "audio": 0, "torques": 0}
    started = time.perf_counter()
    ticks = int(np.ceil(max(ends) / update_s + 1e-9))
    for tick in range(1, ticks + 1):
        t, last = tick * update_s, tick == ticks  # the last update gives what is left
        if realtime:
            time.sleep(max(0.0, started + t - time.perf_counter()))
        chunks, upto = {}, {}
        if frames is not None:
            upto["frames"] = len(frames) if last else min(len(frames), int(t * VIDEO_RATE_HZ + 1e-9) + 1)
            chunks["frames"] = frames[fed["frames"] : upto["frames"]]
        if audio is not None:
            upto["audio"] = len(audio) if last else min(len(audio), int(t * recording.audio_rate_hz))
            chunks["audio"] = audio[fed["audio"] : upto["audio"]]
        if torque_t is not None:
            upto["torques"] = (
                len(torque_t) if last else int(np.searchsorted(torque_t, t + 1e-9, side="right"))
            )
            chunks["torque_times_s"] = times[fed["torques"] : upto["torques"]]
            chunks["torques"] = recording.torques[fed["torques"] : upto["torques"]]
        fed.update(upto)
        yield t, stream.update(**chunks)
