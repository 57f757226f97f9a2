"""Several plants stepped together (for vectorised training).

The plant kernels release the GIL, so a batch spreads its plants over a thread pool; with
one thread it is a plain loop.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

from ac2mpc.errors import ParameterError
from ac2mpc.signals import Measurement
from ac2mpc.vehicle.plant import Plant


class PlantBatch:
    """Step ``plants`` with one command each; ``threads`` > 1 steps them concurrently."""

    def __init__(self, plants: Sequence[Plant], threads: int = 1) -> None:
        if not plants:
            raise ParameterError("a plant batch needs at least one plant")
        if threads < 1:
            raise ParameterError(f"threads = {threads} must be >= 1")
        self.plants = list(plants)
        self.threads = min(threads, len(self.plants))
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        chunk = -(-len(self.plants) // self.threads)
        self._chunks = [range(i, min(i + chunk, len(self.plants)))
                        for i in range(0, len(self.plants), chunk)]

    def __len__(self) -> int:
        return len(self.plants)

    def reset(self) -> list[Measurement]:
        return [p.reset() for p in self.plants]

    def step(self, commands: Sequence[float],
             steer_rates: Sequence[float] | None = None) -> list[Measurement]:
        if len(commands) != len(self.plants):
            raise ParameterError(
                f"commands has {len(commands)} entries; the batch has {len(self.plants)} plants")
        rates = steer_rates if steer_rates is not None else [0.0] * len(self.plants)
        if self._pool is None:
            return [p.step(c, r) for p, c, r in zip(self.plants, commands, rates, strict=True)]
        out: list[Measurement | None] = [None] * len(self.plants)

        def run(idx: range) -> None:
            for i in idx:
                out[i] = self.plants[i].step(commands[i], rates[i])

        list(self._pool.map(run, self._chunks))
        return out  # type: ignore[return-value]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __enter__(self) -> PlantBatch:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
