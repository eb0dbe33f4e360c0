"""A cache of preprocessed features: memory-mapped arrays per (dataset, behavior, feature settings).

Layout: ``<cache_root>/<dataset>/<behavior>/<settings hash>/`` holding one ``<modality>.npy`` per stream,
``rows.json`` (object, category, execution, id per row) and ``meta.json`` (how it was made, the data
fingerprint, the recordings skipped). The folder name hashes everything that is chosen (feature settings,
feature code version, behavior, frame count, dataset root); ``meta.json`` holds a fingerprint of the input
files (paths, sizes, modification times), so changed data makes the entry stale and it is rebuilt. An
entry is built in a temporary folder and renamed into place, so a killed build leaves no partial entry,
and bad input leaves none either.
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from mmnet.data.cy101.behaviors import Behavior
from mmnet.data.cy101.features import FEATURE_VERSION, ExplorationFeatures, extract, warm_up
from mmnet.data.cy101.featureset import FeatureSet
from mmnet.data.cy101.layout import Index, Recording
from mmnet.data.memmaps import copy_rows, write_row
from mmnet.data.problems import InvalidFile, OnBad, Problem, triage
from mmnet.files import digest, fingerprint

log = logging.getLogger(__name__)


def _paths(recording: Recording) -> list[Path]:
    return [*recording.frames, *(p for p in (recording.audio, recording.torques) if p is not None)]


def data_fingerprint(root: Path, recordings: tuple[Recording, ...]) -> str:
    """Hash of every input file's path (relative to the dataset root), size and modification time."""
    return fingerprint(root, (p for r in recordings for p in _paths(r)))


def mean_frames(recordings: tuple[Recording, ...]) -> int:
    """The behavior's mean number of video frames (the paper's fixed video length)."""
    return max(int(round(float(np.mean([len(r.frames) for r in recordings])))), 1)


def _extract_one(args) -> tuple[int, dict[str, np.ndarray] | None, Problem | None]:
    i, recording, modalities, n_frames, settings = args
    try:
        return i, extract(recording, modalities, n_frames, settings), None
    except InvalidFile as error:
        return i, None, Problem(recording.id, error.path, error.expected)


class FeatureCache:
    """Builds and opens cached features under one root folder."""

    def __init__(self, root: Path | str, workers: int | None = None, progress: bool = True) -> None:
        self.root = Path(root)
        self.workers = workers or min(multiprocessing.cpu_count(), 8)
        self.progress = progress

    def entry(self, dataset: str, behavior: Behavior, settings: ExplorationFeatures, index: Index) -> Path:
        """The folder of a (dataset, behavior, settings) entry; not necessarily built."""
        n_frames = mean_frames(index.recordings)
        key = digest(
            {
                "feature_version": FEATURE_VERSION,
                "settings": settings.as_dict(),
                "behavior": behavior.name,
                "modalities": behavior.modalities,
                "n_frames": n_frames,
                "root": str(Path(index.root).resolve()),
            }
        )
        return self.root / dataset / behavior.name / key[:16]

    def load(
        self,
        dataset: str,
        behavior: Behavior,
        settings: ExplorationFeatures,
        index: Index,
        on_bad: OnBad = "error",
    ) -> FeatureSet:
        """Open the entry for these recordings, building it first when absent or stale.

        Raises:
            mmnet.data.problems.DatasetError: for unreadable input when ``on_bad == "error"``, naming
                the reader's invalid files that it deferred (``index.invalid``) with those the full
                read finds; no entry is left behind.
        """
        path = self.entry(dataset, behavior, settings, index)
        recordings = tuple(r for r in index.recordings if r.behavior == behavior.name)
        fingerprint = data_fingerprint(index.root, recordings)
        meta_path = path / "meta.json"
        meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
        if meta.get("fingerprint") == fingerprint:
            # an entry built with on_bad=skip left recordings out: that must not pass silently under "error"
            left_out = [Problem(**{**p, "path": Path(p["path"])}) for p in meta["skipped"]]
            triage(list(dict.fromkeys([*left_out, *index.invalid])), on_bad)
            log.info("feature cache hit: %s", path)
        else:
            if meta_path.is_file():
                log.info("feature cache stale (input files changed): rebuilding %s", path)
            self._build(path, behavior, settings, recordings, fingerprint, index, on_bad)
        return open_entry(path)

    def _build(
        self,
        path: Path,
        behavior: Behavior,
        settings: ExplorationFeatures,
        recordings: tuple[Recording, ...],
        fingerprint: str,
        index: Index,
        on_bad: OnBad,
    ) -> None:
        started = time.perf_counter()
        n_frames = mean_frames(recordings)
        lengths = settings.lengths(n_frames)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
        try:
            arrays = self._allocate(tmp, behavior.modalities, len(recordings), lengths, settings)
            problems = self._fill(arrays, recordings, behavior.modalities, n_frames, settings)
            dropped = triage(sorted([*index.invalid, *problems], key=lambda p: str(p.path)), on_bad)
            bad_rows = {i for i, r in enumerate(recordings) if r.id in {p.recording for p in dropped}}
            keep = [i for i in range(len(recordings)) if i not in bad_rows]
            if bad_rows:
                arrays = self._compact(tmp, arrays, keep)
            for array in arrays.values():
                array.flush()
            del arrays
            rows = [
                {
                    "object": recordings[i].object,
                    "category": recordings[i].category,
                    "execution": recordings[i].execution,
                    "id": recordings[i].id,
                }
                for i in keep
            ]
            (tmp / "rows.json").write_text(json.dumps(rows))
            meta = {
                "feature_version": FEATURE_VERSION,
                "settings": settings.as_dict(),
                "behavior": behavior.name,
                "n_frames": n_frames,
                "lengths": lengths,
                "rates_hz": settings.rates_hz(),
                "fingerprint": fingerprint,
                "skipped": [p.as_dict() for p in (*index.skipped, *dropped)],
                "build_seconds": round(time.perf_counter() - started, 2),
            }
            (tmp / "meta.json").write_text(json.dumps(meta, indent=2))
            self._swap_in(tmp, path)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        log.info("built %s (%d recordings) in %.1f s", path, len(keep), time.perf_counter() - started)

    @staticmethod
    def _allocate(tmp: Path, modalities, n: int, lengths: dict[str, int], settings: ExplorationFeatures):
        shapes = {
            "vision": ((n, lengths["vision"], 3, settings.video_height, settings.video_width), np.uint8),
            "audio": ((n, 2, settings.n_mels, lengths["audio"]), np.float32),
            "haptic": ((n, 7, lengths["haptic"]), np.float32),
        }
        return {
            m: np.lib.format.open_memmap(tmp / f"{m}.npy", mode="w+", shape=shapes[m][0], dtype=shapes[m][1])
            for m in modalities
        }

    def _fill(self, arrays, recordings, modalities, n_frames, settings) -> list[Problem]:
        from rich.progress import Progress

        jobs = [(i, r, modalities, n_frames, settings) for i, r in enumerate(recordings)]
        problems = []
        with Progress(disable=not self.progress) as bar:
            task = bar.add_task(f"features ({recordings[0].behavior})", total=len(jobs))
            if "audio" in modalities:
                warm_up(settings)
            if self.workers > 1:
                pool = multiprocessing.get_context("fork").Pool(self.workers)
                results = pool.imap_unordered(_extract_one, jobs, chunksize=4)
            else:
                pool, results = None, map(_extract_one, jobs)
            try:
                for i, features, problem in results:
                    if problem is not None:
                        problems.append(problem)
                    else:
                        for name, value in features.items():
                            write_row(
                                arrays[name], i, value
                            )  # resident memory stays flat (mmnet.data.memmaps)
                    bar.advance(task)
            finally:
                if pool is not None:
                    pool.terminate()
        return sorted(problems, key=lambda p: str(p.path))

    @staticmethod
    def _compact(tmp: Path, arrays, keep: list[int]):
        compacted = {}
        for name, array in arrays.items():
            out = np.lib.format.open_memmap(
                tmp / f"{name}.compact.npy", mode="w+", shape=(len(keep), *array.shape[1:]), dtype=array.dtype
            )
            for j, i in enumerate(keep):
                write_row(out, j, copy_rows(array, i))
            out.flush()
            del array
            os.replace(tmp / f"{name}.compact.npy", tmp / f"{name}.npy")
            compacted[name] = np.load(tmp / f"{name}.npy", mmap_mode="r+")
        return compacted

    @staticmethod
    def _swap_in(tmp: Path, path: Path) -> None:
        old = None
        if path.exists():
            old = path.with_name(f".{path.name}.old-{os.getpid()}")
            path.rename(old)
        tmp.rename(path)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def open_entry(path: Path) -> FeatureSet:
    """Open a built entry as a FeatureSet of read-only memory maps."""
    meta = json.loads((path / "meta.json").read_text())
    rows = json.loads((path / "rows.json").read_text())
    arrays = {
        m: np.load(path / f"{m}.npy", mmap_mode="r")
        for m in ("vision", "audio", "haptic")
        if (path / f"{m}.npy").is_file()
    }
    categories = [r["category"] for r in rows]
    return FeatureSet(
        arrays=arrays,
        objects=[r["object"] for r in rows],
        categories=categories,
        executions=[r["execution"] for r in rows],
        recording_ids=[r["id"] for r in rows],
        classes=sorted(set(categories)),
        rates_hz=meta["rates_hz"],
        meta=meta | {"path": str(path)},
    )
