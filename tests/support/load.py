"""Test helper: load the machine with busy processes for the length of a ``with`` block."""

from __future__ import annotations

import contextlib
import multiprocessing as mp
from collections.abc import Iterator

__all__ = ["cpu_hog"]


def _spin() -> None:
    """Burn a CPU until terminated."""
    while True:
        pass


@contextlib.contextmanager
def cpu_hog(n_processes: int = 4) -> Iterator[list[mp.process.BaseProcess]]:
    """``n_processes`` busy processes (spawned: nothing of this process is forked), terminated
    and joined when the block ends, however it ends."""
    ctx = mp.get_context("spawn")
    procs = [
        ctx.Process(target=_spin, name=f"cpu-hog-{i}", daemon=True) for i in range(n_processes)
    ]
    try:
        for p in procs:
            p.start()
        yield procs
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            if p.pid is None:
                continue  # never started
            p.join(timeout=10)
            if p.is_alive():
                p.kill()
                p.join(timeout=10)
