"""Batch order that depends only on ``(seed, step)``, so a resumed run sees the same batches.

The index stream is the concatenation of per-epoch permutations of the training windows
(epoch ``e`` permuted by a generator seeded with ``seed`` and ``e``); step ``k`` takes the
``batch_size`` indices at ``k * batch_size`` in it, and process ``rank`` of ``world`` takes
every ``world``-th of those. Nothing is stateful: starting at ``start_step`` gives exactly
the batches an unbroken run would have drawn from there, with any number of DataLoader
workers, and one process of one draws the same batches as plain single-process training.
"""

from __future__ import annotations

from collections.abc import Iterator

import torch


def epoch_permutation(n: int, seed: int, epoch: int) -> torch.Tensor:
    """(n,) permutation of epoch ``epoch``."""
    gen = torch.Generator().manual_seed(int(seed) * 1_000_003 + int(epoch))
    return torch.randperm(n, generator=gen)


def global_batch(n: int, batch_size: int, seed: int, step: int) -> list[int]:
    """The ``batch_size`` dataset indices of ``step`` over all processes."""
    out: list[int] = []
    pos = step * batch_size
    while len(out) < batch_size:
        epoch, offset = divmod(pos, n)
        take = min(batch_size - len(out), n - offset)
        out += epoch_permutation(n, seed, epoch)[offset : offset + take].tolist()
        pos += take
    return out


class StepBatchSampler(torch.utils.data.Sampler[list[int]]):
    """Batches of dataset indices for steps ``start_step .. steps - 1`` (this process's share).

    Args:
        n: number of training windows.
        batch_size: sequences per step over all processes (a multiple of ``world_size``).
        seed: the run's seed.
        steps: the last step (exclusive).

    Keyword Args:
        start_step: the first step (a resumed run's checkpoint step).
        rank, world_size: this process and the number of processes.
    """

    def __init__(
        self,
        n: int,
        batch_size: int,
        seed: int,
        steps: int,
        *,
        start_step: int = 0,
        rank: int = 0,
        world_size: int = 1,
    ) -> None:
        if n < 1:
            raise ValueError(f"n must be positive (training windows). Got {n}.")
        if batch_size < 1 or batch_size % world_size:
            raise ValueError(
                f"batch_size must be a positive multiple of the number of processes "
                f"({world_size}). Got {batch_size}."
            )
        if not 0 <= rank < world_size:
            raise ValueError(f"rank must be in [0, {world_size}). Got {rank}.")
        self.n, self.batch_size, self.seed = n, batch_size, seed
        self.start_step, self.steps, self.rank, self.world = start_step, steps, rank, world_size

    def __len__(self) -> int:
        return max(0, self.steps - self.start_step)

    def __iter__(self) -> Iterator[list[int]]:
        for step in range(self.start_step, self.steps):
            yield global_batch(self.n, self.batch_size, self.seed, step)[self.rank :: self.world]
