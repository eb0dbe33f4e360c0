"""HTK-style MFCCs as in the paper (section VI-B): 13 cepstra including c0, their deltas and delta-deltas.

The paper gives: 16 kHz audio, 25 ms frames every 8.3 ms (a 120 Hz frame rate), Hamming window,
pre-emphasis 0.97, 26 mel channels, 13 cepstra including c0, first and second time derivatives: 39
coefficients per frame. What it leaves open follows HTK's defaults (HCopy/HParm/HSigP):

- Frame shift: '8.3 ms' is taken as exactly 1/120 s so that the frame rate is exactly 120 Hz. At 16 kHz
  that is 133.33 samples, so frame ``k`` starts at sample ``round(k * 16000 / 120)`` (half up); HTK itself
  would round the shift to 133 samples (120.3 Hz). A recording of ``N`` samples has every frame that
  fits: ``T = floor((N - W + 1/2) / S) + 1`` with window ``W = 400`` samples and shift ``S = 133.33``
  samples, which is ``floor((N - W) / S) + 1`` except where the last rounded start still fits.
- No DC removal (``ZMEANSOURCE = F``). Pre-emphasis is applied per frame as in HTK:
  ``s[n] -= k s[n-1]`` and ``s[0] *= 1 - k``.
- Symmetric Hamming window ``0.54 - 0.46 cos(2 pi n / (W - 1))``, zero-padded to the next power of two
  (512 for 400 samples).
- Filterbank on the *magnitude* spectrum (``USEPOWER = F``; ``use_power=True`` switches to the power
  spectrum, as Kaldi does): triangular filters, unit peak, equally spaced on the mel scale
  ``1127 ln(1 + f / 700)`` from 0 Hz to Nyquist (``LOFREQ``/``HIFREQ`` unset); the DC and Nyquist bins
  get no weight.
- Log of the channel energies floored at 1.0 (HTK's ``melfloor``), in the units of 16-bit PCM samples:
  float samples in [-1, 1] are first scaled by ``sample_scale = 2**15``.
- DCT-II with HTK's ``sqrt(2 / N)`` normalisation for every coefficient, c0 included (c0 is the DCT
  term, not log energy), then HTK's sinusoidal lifter ``1 + L/2 sin(pi j / L)`` with ``L = 22``
  (``CEPLIFTER``'s default).
- Coefficient order as an HTK ``MFCC_0_D_A`` file: ``c1 .. c12, c0``, then their deltas, then their
  delta-deltas. The paper's subsets ``a[1..n]`` (:func:`select`) are therefore ``c1 .. cn`` for ``n <= 12``.
- Deltas by HTK's regression over +-2 frames, ``d_t = sum_k k (c_{t+k} - c_{t-k}) / (2 sum_k k^2)``,
  ``k = 1 .. 2``, first and last frames replicated at the edges; delta-deltas by the same regression on
  the deltas (``ACCWINDOW = 2``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MEL_FLOOR = 1.0
"""HTK's floor of the filterbank channel energies before the log (16-bit sample units)."""


@dataclass(frozen=True)
class HTKMFCCSettings:
    """Analysis settings; the defaults are the paper's, with HTK's defaults where the paper says nothing.

    Attributes:
        sample_rate: Sampling rate of the input in Hz.
        window_s: Frame length in seconds (rounded to whole samples).
        shift_s: Frame shift in seconds; may be a fractional number of samples (see the module notes).
        preemphasis: Pre-emphasis coefficient ``k`` in ``s[n] - k s[n-1]``.
        n_mels: Number of mel filterbank channels.
        n_ceps: Number of cepstra, c0 included.
        lifter: Cepstral lifter ``L``; 0 disables liftering.
        delta_window: Half-width of the regression window, in frames, of deltas and delta-deltas.
        use_power: Filterbank on the power spectrum instead of HTK's default magnitude spectrum.
        sample_scale: Factor applied to the samples first; HTK analyses 16-bit integer sample values.
    """

    sample_rate: int = 16000
    window_s: float = 0.025
    shift_s: float = 1 / 120
    preemphasis: float = 0.97
    n_mels: int = 26
    n_ceps: int = 13
    lifter: int = 22
    delta_window: int = 2
    use_power: bool = False
    sample_scale: float = 32768.0

    def __post_init__(self) -> None:
        if self.sample_rate <= 0:
            raise ValueError(f"sample_rate: must be positive, got {self.sample_rate}")
        if self.window_length < 2:
            raise ValueError(f"window_s: must span at least 2 samples, got {self.window_s}")
        if self.shift_samples <= 0:
            raise ValueError(f"shift_s: must be positive, got {self.shift_s}")
        if not 0.0 <= self.preemphasis < 1.0:
            raise ValueError(f"preemphasis: must be in [0, 1), got {self.preemphasis}")
        if not 1 <= self.n_ceps <= self.n_mels:
            raise ValueError(f"n_ceps: must be in [1, n_mels={self.n_mels}], got {self.n_ceps}")
        if self.lifter < 0:
            raise ValueError(f"lifter: must be >= 0, got {self.lifter}")
        if self.delta_window < 1:
            raise ValueError(f"delta_window: must be >= 1, got {self.delta_window}")

    @property
    def window_length(self) -> int:
        """Frame length ``W`` in samples."""
        return int(round(self.window_s * self.sample_rate))

    @property
    def shift_samples(self) -> float:
        """Frame shift ``S`` in samples, possibly fractional (133.33 at 16 kHz and 120 Hz)."""
        return self.shift_s * self.sample_rate

    @property
    def n_fft(self) -> int:
        """FFT length: the smallest power of two not shorter than the frame."""
        return 1 << (self.window_length - 1).bit_length()


def _rounded_starts(n_frames: int, settings: HTKMFCCSettings) -> np.ndarray:
    """``round(k * S)`` (half up) for ``k < n_frames``, ``[n_frames]`` int64."""
    return np.floor(np.arange(n_frames) * settings.shift_samples + 0.5).astype(np.int64)


def frame_starts(n_samples: int, settings: HTKMFCCSettings) -> np.ndarray:
    """First sample of every frame that fits in ``n_samples`` samples, ``[T]`` int64."""
    last = n_samples - settings.window_length
    if last < 0:
        return np.zeros(0, dtype=np.int64)
    starts = _rounded_starts(int(np.floor((last + 0.5) / settings.shift_samples)) + 2, settings)
    return starts[starts <= last]


def frame_times(n_frames: int, settings: HTKMFCCSettings, t0: float = 0.0) -> np.ndarray:
    """Centre time of each frame in seconds, ``[T]`` float64.

    Sample ``n`` is taken at ``t0 + n / sample_rate`` and covers one sample period, so frame ``k`` spans
    ``[start_k, start_k + W) / sample_rate`` and its centre is ``t0 + (start_k + W / 2) / sample_rate``
    (12.5 ms after its start for 25 ms frames).

    Args:
        n_frames: Number of frames ``T``.
        settings: The settings the frames were computed with.
        t0: Time of the recording's first sample in seconds.
    """
    if n_frames < 0:
        raise ValueError(f"n_frames: must be >= 0, got {n_frames}")
    return t0 + (_rounded_starts(n_frames, settings) + settings.window_length / 2) / settings.sample_rate


def mel(frequency_hz: np.ndarray | float) -> np.ndarray:
    """HTK's mel scale ``1127 ln(1 + f / 700)`` of frequencies in Hz."""
    return 1127.0 * np.log1p(np.asarray(frequency_hz, dtype=np.float64) / 700.0)


def mel_filterbank(settings: HTKMFCCSettings) -> np.ndarray:
    """HTK's triangular mel filters over the rFFT bins, ``[n_mels, n_fft // 2 + 1]`` float64.

    Channel ``m`` (1-based) rises from 0 at centre ``m - 1`` to 1 at centre ``m`` and falls to 0 at centre
    ``m + 1``, the ``n_mels + 2`` centres being equally spaced in mel from 0 Hz to Nyquist. The DC and
    Nyquist bins get no weight, as in HTK.
    """
    n_bins = settings.n_fft // 2 + 1
    bin_mels = mel(np.arange(n_bins) * settings.sample_rate / settings.n_fft)
    centres = np.linspace(0.0, mel(settings.sample_rate / 2), settings.n_mels + 2)
    lower, centre, upper = centres[:-2, None], centres[1:-1, None], centres[2:, None]
    rising = (bin_mels - lower) / (centre - lower)
    falling = (upper - bin_mels) / (upper - centre)
    weights = np.clip(np.minimum(rising, falling), 0.0, None)
    weights[:, [0, -1]] = 0.0
    return weights


def log_mel_energies(samples: np.ndarray, settings: HTKMFCCSettings = HTKMFCCSettings()) -> np.ndarray:
    """Log filterbank channel energies of each frame, ``[T, n_mels]`` float64.

    Args:
        samples: Mono audio ``[N]`` at ``settings.sample_rate``, float in [-1, 1] (scaled by
            ``settings.sample_scale``).
        settings: Analysis settings.

    Returns:
        ``ln(max(fbank, 1.0))`` of the (magnitude, or power with ``use_power``) spectrum's filterbank
        outputs, one row per frame (see :func:`frame_starts`).

    Raises:
        ValueError: ``samples`` is not 1-D or is shorter than one frame.
    """
    samples = np.asarray(samples, dtype=np.float64)
    if samples.ndim != 1:
        raise ValueError(f"samples: expected a 1-D array, got shape {samples.shape}")
    starts = frame_starts(samples.shape[0], settings)
    if starts.size == 0:
        raise ValueError(
            f"samples: {samples.shape[0]} samples are shorter than one frame ({settings.window_length})"
        )
    frames = samples[starts[:, None] + np.arange(settings.window_length)] * settings.sample_scale
    k = settings.preemphasis
    frames = np.concatenate([frames[:, :1] * (1.0 - k), frames[:, 1:] - k * frames[:, :-1]], axis=1)
    frames *= np.hamming(settings.window_length)
    spectrum = np.abs(np.fft.rfft(frames, n=settings.n_fft, axis=1))
    if settings.use_power:
        spectrum **= 2
    return np.log(np.maximum(spectrum @ mel_filterbank(settings).T, MEL_FLOOR))


def cepstra(log_energies: np.ndarray, settings: HTKMFCCSettings = HTKMFCCSettings()) -> np.ndarray:
    """Liftered cepstra in HTK's order ``c1 .. c{n_ceps-1}, c0``, ``[T, n_ceps]`` float64.

    ``c_j = L_j sqrt(2 / N) sum_{m=1..N} e_m cos(pi j (m - 1/2) / N)`` with ``L_j = 1 + L/2 sin(pi j / L)``
    (1 without lifter), for log energies ``e`` of ``N = n_mels`` channels, ``[T, n_mels]``.
    """
    n_mels = log_energies.shape[1]
    j = np.arange(settings.n_ceps)[:, None]
    dct = np.sqrt(2.0 / n_mels) * np.cos(np.pi * j * (np.arange(n_mels) + 0.5) / n_mels)
    c = log_energies @ dct.T
    if settings.lifter:
        c *= 1.0 + settings.lifter / 2 * np.sin(np.pi * np.arange(settings.n_ceps) / settings.lifter)
    return np.roll(c, -1, axis=1)


def deltas(features: np.ndarray, window: int = 2) -> np.ndarray:
    """HTK's regression deltas over +-``window`` frames, first and last frames replicated, ``[T, D]``.

    ``d_t = sum_{k=1..window} k (c_{t+k} - c_{t-k}) / (2 sum_{k=1..window} k^2)``.

    Args:
        features: ``[T, D]`` with ``T >= 1``.
        window: Half-width of the regression window in frames.
    """
    if features.ndim != 2 or features.shape[0] == 0:
        raise ValueError(f"features: expected [T, D] with T >= 1, got shape {features.shape}")
    n = features.shape[0]
    padded = np.pad(features, ((window, window), (0, 0)), mode="edge")
    numerator = sum(
        k * (padded[window + k : window + k + n] - padded[window - k : window - k + n])
        for k in range(1, window + 1)
    )
    return numerator / (2 * sum(k * k for k in range(1, window + 1)))


def htk_mfcc(samples: np.ndarray, settings: HTKMFCCSettings = HTKMFCCSettings()) -> np.ndarray:
    """The paper's 39 audio features per frame: MFCC_0 with deltas and delta-deltas, HTK-style.

    Args:
        samples: Mono audio ``[N]`` at ``settings.sample_rate``, float in [-1, 1].
        settings: Analysis settings (the paper's by default).

    Returns:
        ``[T, 3 * n_ceps]`` float32 (``[T, 39]`` by default): ``c1 .. c12, c0``, their deltas, their
        delta-deltas; frame ``t`` is centred at ``frame_times(T, settings)[t]``.

    Raises:
        ValueError: ``samples`` is not 1-D or is shorter than one frame.
    """
    static = cepstra(log_mel_energies(samples, settings), settings)
    delta = deltas(static, settings.delta_window)
    return np.concatenate([static, delta, deltas(delta, settings.delta_window)], axis=1).astype(np.float32)


def select(features: np.ndarray, n: int) -> np.ndarray:
    """The paper's ``a[1..n]``: the first ``n`` coefficients of each frame, ``[T, n]``.

    Args:
        features: ``[T, D]`` features from :func:`htk_mfcc`.
        n: Number of coefficients, ``1 <= n <= D``.
    """
    if features.ndim != 2:
        raise ValueError(f"features: expected [T, D], got shape {features.shape}")
    if not 1 <= n <= features.shape[1]:
        raise ValueError(f"n: must be in [1, {features.shape[1]}], got {n}")
    return features[:, :n]
