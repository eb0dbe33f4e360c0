"""A behavior's streams arriving in chunks while it runs, made into the inputs of the interaction so far.

The anytime rule (paper 002's Fig. 8, `kept_steps`): an estimate at fraction ``f`` of the interaction sees
the first ``kept_steps(f, L)`` of each input's ``L`` time steps. Offline, those steps are cut from the
features of the whole recording (`mmnet.tasks.categorize.task.truncate`). `StreamingInputs` computes
them while the data arrives, and gives a step only once it is final: once every sample it depends on has
arrived, so that it equals the step of the whole recording's features (`mmnet.data.cy101.inputs.from_arrays`):

- vision step ``i`` is the frame ``equally_spaced(N, n_frames)[i]``, resized;
- audio step ``i`` interpolates the two mel frames around its grid position, and the 9-frame delta of
  each reads 4 frames further on; a mel frame is the 1024-sample window centred on its hop. Audio steps
  therefore come about 70 ms (3072 samples at 44.1 kHz) after their own time;
- haptic step ``i`` interpolates the torque samples on either side of its grid time.

Two things a stream cannot know while it runs, and how this module settles them:

- where the grid lies: the features resample each whole stream onto a fixed number of steps, so a step's
  time depends on the recording's length. A `Timeline` gives the lengths: the behavior's nominal
  duration for a live stream, or a finished recording's own (`Timeline.of`), which makes the estimates
  equal the offline truncation's;
- librosa's ``top_db`` floor (log-mel cells are clipped 80 dB below the loudest cell of the recording):
  a stream clips 80 dB below the loudest cell so far. The two differ only where a recording's quietest
  cells lie more than 80 dB below its loudest, which the synthetic data never does (its range is 45-54 dB).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import librosa
import numpy as np

from mmnet.data.cy101.behaviors import VIDEO_RATE_HZ
from mmnet.data.cy101.features import (
    DELTA_WIDTH,
    channels_first,
    checked_images,
    delta,
    equally_spaced,
    resized,
)
from mmnet.data.cy101.inputs import Preprocessing, RawRecording, checked_torques

STREAMS = ("vision", "audio", "haptic")


def kept_steps(fraction: float, length: int) -> int:
    """Time steps of an input of ``length`` steps that the first ``fraction`` of an interaction gives (at
    least one): the anytime rule shared by the networks' truncation, the SVM's and the stream's."""
    return max(1, int(round(fraction * length)))


@dataclass(frozen=True)
class Timeline:
    """The extent of each stream of the whole interaction, over which the features' grid is laid.

    Attributes:
        frames: camera frames ``N``.
        audio_samples: audio samples at the features' rate (``audio_rate_hz`` of the settings).
        torque_span_s: seconds from the first torque sample to the last.
    """

    frames: int
    audio_samples: int
    torque_span_s: float

    @property
    def duration_s(self) -> float:
        """The interaction's length in camera time (s)."""
        return self.frames / VIDEO_RATE_HZ

    @classmethod
    def nominal(cls, prep: Preprocessing, duration_s: float | None = None) -> Timeline:
        """Every stream lasting ``duration_s`` (default: the model's frame count at 10 fps, the behavior's
        mean length in its training data).

        Raises:
            ValueError: for a duration that is not positive.
        """
        duration = prep.n_frames / VIDEO_RATE_HZ if duration_s is None else float(duration_s)
        if not duration > 0:
            raise ValueError(f"duration_s must be positive, got {duration_s!r}")
        return cls(
            max(1, round(duration * VIDEO_RATE_HZ)),
            max(1, round(duration * prep.settings.audio_rate_hz)),
            duration,
        )

    @classmethod
    def of(cls, raw: RawRecording, prep: Preprocessing) -> Timeline:
        """The lengths of a whole recording's streams (the nominal length for a stream it lacks)."""
        timeline = cls.nominal(prep)
        if raw.frames is not None:
            timeline = replace(timeline, frames=len(raw.frames))
        if raw.audio is not None and raw.audio_rate_hz:
            samples = len(raw.audio) * prep.settings.audio_rate_hz / float(raw.audio_rate_hz)
            timeline = replace(timeline, audio_samples=max(1, round(samples)))
        if raw.torque_times_s is not None and len(raw.torque_times_s) > 1:
            times = np.asarray(raw.torque_times_s, dtype=np.float64)
            timeline = replace(timeline, torque_span_s=float(times[-1] - times[0]))
        return timeline


class StreamingInputs:
    """The unnormalised model inputs of an interaction as far as its streams have arrived.

    Args:
        prep: the model's preprocessing (frame count, feature settings).
        streams: the modalities that will be fed (``vision``, ``audio``, ``haptic``).
        timeline: each stream's extent in the whole interaction.
        audio_rate_hz: the rate of the audio chunks; other than the features' rate, they are resampled
            chunk by chunk (soxr's stream, high quality), which gives the samples that resampling the
            whole recording gives (the same to the bit here), a filter delay later (409 samples, 9 ms,
            from 48 kHz).

    Raises:
        ValueError: for an unknown modality or a rate that is not positive.
    """

    def __init__(
        self,
        prep: Preprocessing,
        streams: tuple[str, ...],
        timeline: Timeline,
        audio_rate_hz: float | None = None,
    ) -> None:
        unknown = [m for m in streams if m not in STREAMS]
        if unknown:
            raise ValueError(f"unknown stream(s) {unknown}; expected some of {list(STREAMS)}")
        self.prep, self.streams, self.timeline = prep, tuple(streams), timeline
        settings = prep.settings
        self.lengths = {m: n for m, n in settings.lengths(prep.n_frames).items() if m in self.streams}
        self.audio_rate_hz = float(audio_rate_hz or settings.audio_rate_hz)
        if not self.audio_rate_hz > 0:
            raise ValueError(f"audio_rate_hz must be positive, got {audio_rate_hz!r}")
        self._chosen = equally_spaced(timeline.frames, prep.n_frames)
        self._frames: list[np.ndarray] = []  # every frame so far, resized, [H, W, 3]
        self._audio: list[np.ndarray] = []  # the chunks as given
        self._resampler = None
        if self.audio_rate_hz != settings.audio_rate_hz:
            import soxr

            self._resampler = soxr.ResampleStream(
                self.audio_rate_hz, settings.audio_rate_hz, 1, dtype="float32", quality="HQ"
            )
        half = settings.n_fft // 2
        # the timeline's samples at the features' rate, zero-padded at both ends as librosa centres frames
        self._signal = np.zeros(half + timeline.audio_samples + half, np.float32)
        self._received = 0  # samples at the features' rate so far, those past the timeline too
        mel_frames = 1 + timeline.audio_samples // settings.hop_length
        self._log_mel = _LogMelDelta(settings, mel_frames, self.lengths)
        self._torque_t: list[np.ndarray] = []
        self._torques: list[np.ndarray] = []

    # --- feeding --------------------------------------------------------------------------------------

    def push(
        self,
        frames: np.ndarray | None = None,
        audio: np.ndarray | None = None,
        torque_times_s: np.ndarray | None = None,
        torques: np.ndarray | None = None,
    ) -> None:
        """Append the next chunk of any streams (any sizes, empty ones included).

        Args:
            frames: uint8 RGB ``[n, H, W, 3]`` camera frames (10 fps).
            audio: ``[s]`` mono samples at ``audio_rate_hz``.
            torque_times_s: ``[m]`` sample times (s), increasing across chunks; torques: ``[m, 7]`` (N m).

        Raises:
            ValueError: for a chunk of the wrong type or shape, saying what was expected; nothing of the
                call is kept then.
        """
        checked = self._checked(frames, audio, torque_times_s, torques)
        if "frames" in checked:
            self._frames += [resized(f, self.prep.settings) for f in checked["frames"]]
        if "audio" in checked:
            samples = checked["audio"]
            self._audio.append(samples)
            if self._resampler is not None:
                samples = self._resampler.resample_chunk(samples)
            start = self.prep.settings.n_fft // 2 + self._received
            within = samples[: max(0, self.timeline.audio_samples - self._received)]
            self._signal[start : start + len(within)] = within
            self._received += len(samples)
        if "torques" in checked and len(checked["torques"]):
            self._torque_t.append(checked["torque_times_s"])
            self._torques.append(checked["torques"])

    def _checked(self, frames, audio, torque_times_s, torques) -> dict[str, np.ndarray]:
        out = {}
        if frames is not None:
            out["frames"] = checked_images(frames, at_least=0)
        if audio is not None:
            samples = np.asarray(audio, dtype=np.float32)
            if samples.ndim != 1:
                raise ValueError(f"audio must be mono samples [S], got shape {samples.shape}")
            out["audio"] = samples
        if (torque_times_s is None) != (torques is None):
            raise ValueError("torques and torque_times_s come together")
        if torques is not None:
            after = float(self._torque_t[-1][-1]) if self._torque_t else None
            out["torque_times_s"], out["torques"] = checked_torques(torque_times_s, torques, 0, after)
        return out

    # --- what is final --------------------------------------------------------------------------------

    def available(self) -> dict[str, int]:
        """Leading time steps of each input that are final (equal to the whole recording's)."""
        out = {}
        if "vision" in self.lengths:
            out["vision"] = int(np.searchsorted(self._chosen, len(self._frames), side="left"))
        if "audio" in self.lengths:
            out["audio"] = self._audio_final()[0]
        if "haptic" in self.lengths:
            out["haptic"] = self._haptic_final()
        return out

    def fraction(self) -> float:
        """The largest fraction of the interaction whose kept steps (`kept_steps`) are all final."""
        available = self.available()
        return min(available[m] / n for m, n in self.lengths.items())

    def inputs(self, keep: dict[str, int]) -> dict[str, np.ndarray]:
        """The first ``keep[m]`` steps of each input (vision uint8 ``[k, 3, H, W]``, audio ``[2, F, k]``,
        haptic ``[J, k]``), as the whole recording's features hold them.

        Raises:
            ValueError: for more steps than are final.
        """
        available = self.available()
        late = {m: (k, available[m]) for m, k in keep.items() if k > available[m]}
        if late:
            raise ValueError(f"steps not final yet (wanted, final): {late}")
        out = {}
        if "vision" in keep:
            out["vision"] = self.frames(0, keep["vision"])
        if "audio" in keep:
            out["audio"] = self._audio_final()[1][..., : keep["audio"]]
        if "haptic" in keep:
            out["haptic"] = self._haptic_steps(keep["haptic"])
        return out

    def frames(self, start: int, stop: int) -> np.ndarray:
        """Vision steps ``start..stop-1``, uint8 ``[stop - start, 3, H, W]`` (a stream's new frames alone,
        rather than every step again).

        Raises:
            ValueError: for steps not final yet.
        """
        final = self.available()["vision"]
        if stop > final:
            raise ValueError(f"vision steps not final yet: wanted {stop}, final {final}")
        return channels_first([self._frames[i] for i in self._chosen[start:stop]])

    def recording(self) -> RawRecording:
        """Everything received, as one recording (the resized frames, the audio as given)."""
        has_torques = bool(self._torque_t)
        return RawRecording(
            frames=np.stack(self._frames) if self._frames else None,
            audio=np.concatenate(self._audio) if self._audio else None,
            audio_rate_hz=self.audio_rate_hz if self._audio else None,
            torque_times_s=np.concatenate(self._torque_t) if has_torques else None,
            torques=np.concatenate(self._torques) if has_torques else None,
        )

    # --- audio ----------------------------------------------------------------------------------------

    def _audio_final(self) -> tuple[int, np.ndarray]:
        """Final audio steps and their values ``[2, F, k]``."""
        settings = self.prep.settings
        hop, n_fft = settings.hop_length, settings.n_fft
        if self._received >= self.timeline.audio_samples:  # the last windows reach into the end's zeros
            final = self._log_mel.total
        else:
            final = min(self._log_mel.total, max(0, (self._received - n_fft // 2) // hop + 1))
        done = self._log_mel.frames
        if final > done:  # the frames whose windows have fully arrived
            self._log_mel.add(self._signal[done * hop : (final - 1) * hop + n_fft])
        return self._log_mel.steps()

    # --- haptic ---------------------------------------------------------------------------------------

    def _haptic_grid(self) -> np.ndarray:
        t0 = self._torque_t[0][0]
        return np.linspace(t0, t0 + self.timeline.torque_span_s, self.lengths["haptic"])

    def _haptic_final(self) -> int:
        if not self._torque_t:
            return 0
        grid = self._haptic_grid()
        last = self._torque_t[-1][-1]
        if last >= grid[-1]:
            return len(grid)
        return int(np.searchsorted(grid, last, side="right"))

    def _haptic_steps(self, keep: int) -> np.ndarray:
        t_s, torques = np.concatenate(self._torque_t), np.concatenate(self._torques)
        grid = self._haptic_grid()[:keep]
        return np.stack([np.interp(grid, t_s, joint) for joint in torques.T]).astype(np.float32)


class _LogMelDelta:
    """Log-mel frames, their delta and the audio steps resampled from them, extended as frames arrive.

    Each is computed once, for the new frames only, as `~mmnet.data.cy101.features.log_mel_delta`
    computes it for the whole recording: ``power_to_db`` (``top_db`` 80 below the loudest cell so far:
    when a louder cell lifts that floor over cells already kept, everything is redone), the 9-frame delta
    of a frame once the 4 after it have arrived (both ends fitted as ``mode="interp"`` fits them), and
    an audio step once both frames around its grid position have a delta.

    Args:
        settings: the feature settings.
        total: mel frames of the whole recording (its grid).
        lengths: the inputs' steps (``lengths["audio"]``).
    """

    TOP_DB = 80.0
    AMIN = 1e-10

    def __init__(self, settings, total: int, lengths: dict[str, int]) -> None:
        self.settings, self.total = settings, total
        self.basis = librosa.filters.mel(
            sr=settings.audio_rate_hz, n_fft=settings.n_fft, n_mels=settings.n_mels
        )
        self.grid_old = np.linspace(0.0, 1.0, total)
        self.grid_new = np.linspace(0.0, 1.0, lengths.get("audio", 0))
        self.log = np.zeros((settings.n_mels, 0), np.float32)  # 10 log10(power), unclipped
        self.db = self.log.copy()  # clipped at the floor
        self.slope = self.log.copy()  # final delta frames
        self.values = np.zeros((2 * settings.n_mels, 0))  # final steps, float64 before the cast
        self.steps32 = np.zeros((2, settings.n_mels, 0), np.float32)  # the same, as the features hold them
        self.floor = -np.inf

    @property
    def frames(self) -> int:
        return self.log.shape[1]

    def add(self, segment: np.ndarray) -> None:
        """The next frames' power spectra from ``segment`` (their windows, ``center=False``)."""
        s = self.settings
        spectrum = np.abs(librosa.stft(segment, n_fft=s.n_fft, hop_length=s.hop_length, center=False)) ** 2
        power = np.einsum("...ft,mf->...mt", spectrum, self.basis, optimize=True)
        log = 10.0 * np.log10(np.maximum(self.AMIN, power))
        self.log = np.concatenate([self.log, log], axis=1)
        floor = max(self.floor, float(log.max()) - self.TOP_DB)
        if floor > self.floor and bool((self.db < floor).any()):  # cells already clipped at the old floor
            self.db, self.slope, self.values = self.db[:, :0], self.slope[:, :0], self.values[:, :0]
            log = self.log
        self.floor = floor
        self.db = np.concatenate([self.db, np.maximum(log, floor)], axis=1)
        self._extend_slope()

    def _extend_slope(self) -> None:
        k, done = self.frames, self.slope.shape[1]
        final = k - DELTA_WIDTH // 2 if k >= DELTA_WIDTH else 0
        final = k if k == self.total else final
        if final <= done:
            return
        if self.total < DELTA_WIDTH:  # a short recording: the offline rule, once it is whole
            self.slope = delta(self.db)
            return
        start = max(0, min(done - DELTA_WIDTH // 2, k - DELTA_WIDTH))
        # inside the recording every mode convolves alike; only its ends need interp's polynomial fits
        mode = "interp" if start == 0 or final == self.total else "nearest"
        window = librosa.feature.delta(self.db[:, start:k], width=DELTA_WIDTH, mode=mode)
        self.slope = np.concatenate([self.slope, window[:, done - start : final - start]], axis=1)

    def steps(self) -> tuple[int, np.ndarray]:
        """Final audio steps and their values ``[2, F, n]`` float32."""
        final, done = self.slope.shape[1], self.values.shape[1]
        n = int(np.searchsorted(self.grid_new, self.grid_old[final - 1], side="right")) if final else 0
        if n > done:
            rows = np.concatenate([self.db[:, :final], self.slope])
            new = [np.interp(self.grid_new[done:n], self.grid_old[:final], row) for row in rows]
            self.values = np.concatenate([self.values, np.stack(new)], axis=1)
            self.steps32 = self.values.reshape(2, self.settings.n_mels, -1).astype(np.float32)
        return n, self.steps32
