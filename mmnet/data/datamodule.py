"""The base datamodule: one fold's train / validation / test datasets as loaders.

Subclasses build the three datasets (fitting their `~mmnet.data.normalize.Standardizer` on the training
part only) and publish a `~mmnet.spec.Spec`; the loaders are built here, the same way for every
dataset: batch size, worker processes seeded from the fold's seed, pinned memory, and a training order
drawn from the fold's seed, so the same seed gives the same batches. The training order's generator
advances from epoch to epoch; its state is part of every checkpoint (`state_dict`), so that a fit resumed
from one draws the order the uninterrupted fit would have drawn.
"""

from __future__ import annotations

import random
from collections.abc import Callable

import lightning
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from mmnet.errors import ConfigError
from mmnet.spec import Spec

SPLITS = ("train", "val", "test")


def seed_worker(worker_id: int) -> None:
    """Seed numpy and ``random`` in a DataLoader worker from its torch seed (base seed + worker id)."""
    seed = torch.initial_seed() % 2**32
    np.random.seed(seed)  # noqa: NPY002 (the legacy global RNG is what augmentations in workers draw from)
    random.seed(seed)


class FoldDataModule(lightning.LightningDataModule):
    """Loaders over the datasets that :meth:`build_splits` returns (built once, on first use).

    Args:
        batch_size: examples per batch.
        num_workers: loader worker processes; 0 loads in the main process.
        pin_memory: pin batches for faster host-to-GPU copies; ignored where CUDA is not available (on a
            CPU there is no copy to speed up, and torch warns of each pinning loader).
        seed: seeds the training order and the workers.
        collate: the batch collation (default: torch's, which stacks equal-shaped tensors).

    Raises:
        ValueError: for a batch size below 1 or a negative number of workers.
    """

    def __init__(
        self,
        batch_size: int,
        num_workers: int = 0,
        pin_memory: bool = False,
        seed: int = 0,
        collate: Callable | None = None,
    ) -> None:
        super().__init__()
        if batch_size < 1 or num_workers < 0:
            raise ConfigError(
                f"data.batch_size must be >= 1 and data.num_workers >= 0, got {batch_size} and {num_workers}"
            )
        self.batch_size, self.num_workers, self.pin_memory, self.seed = (
            batch_size,
            num_workers,
            pin_memory,
            seed,
        )
        self.collate = collate
        self.datasets: dict[str, Dataset] = {}
        self._train_order: torch.Generator | None = None
        self._restored_order: torch.Tensor | None = None

    def build_splits(self) -> dict[str, Dataset]:
        """The ``train``, ``val`` and ``test`` datasets of the fold."""
        raise NotImplementedError

    @property
    def spec(self) -> Spec:
        raise NotImplementedError

    def setup(self, stage: str | None = None) -> None:
        if not self.datasets:
            self.datasets = self.build_splits()

    def train_dataloader(self) -> DataLoader:
        return self.loader("train", shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self.loader("val", shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self.loader("test", shuffle=False)

    def loader(self, split: str, shuffle: bool) -> DataLoader:
        """The loader of ``split`` (one of `SPLITS`)."""
        if split not in SPLITS:
            raise ValueError(f"split {split!r}: expected one of {SPLITS}")
        self.setup()
        generator = torch.Generator().manual_seed(self.seed)
        if split == "train":
            if self._restored_order is not None:
                generator.set_state(self._restored_order)
                self._restored_order = None
            self._train_order = generator
        return DataLoader(
            self.datasets[split],
            batch_size=self.batch_size,
            shuffle=shuffle,
            collate_fn=self.collate,
            num_workers=self.num_workers,
            pin_memory=self.pin_memory and torch.cuda.is_available(),
            worker_init_fn=seed_worker,
            generator=generator,
            persistent_workers=self.num_workers > 0,
        )

    def state_dict(self) -> dict:
        """The training order's generator state, once training has drawn from it (checkpointed)."""
        return {"train_order": self._train_order.get_state()} if self._train_order is not None else {}

    def load_state_dict(self, state_dict: dict) -> None:
        """Restore the training order's generator (before the training loader is built, as Lightning does
        when it resumes a fit)."""
        self._restored_order = state_dict.get("train_order")
