"""Order-preserving parallel map for the dataset tools (`check`, `crop`).

Rendering has its own runner (journal, resume, signals); these tools only need
"apply a pure per-frame function to every manifest row, optionally on several
processes, with a progress bar", and results in row order so reports and
manifests do not depend on the worker count.
"""

from __future__ import annotations

from typing import Callable, Iterable, Iterator, Sequence, TypeVar

T = TypeVar("T")
R = TypeVar("R")


def map_ordered(
    fn: Callable[[T], R],
    items: Sequence[T],
    *,
    workers: int = 1,
    progress: bool = False,
    description: str = "working",
    chunksize: int = 16,
    min_parallel: "int | None" = None,
) -> Iterator[R]:
    """Yield fn(item) for each item, in order. `fn` must be picklable when workers > 1.

    Inputs of at most `min_parallel` items (default: two chunks) stay in-process:
    starting processes costs more than it saves there.
    """
    if min_parallel is None:
        min_parallel = 2 * chunksize

    def tracked(it: "Iterator[R]") -> "Iterable[R]":
        if not progress:
            return it
        from rich.progress import track

        return track(it, total=len(items), description=description, transient=True)

    if workers > 1 and len(items) > min_parallel:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=workers) as pool:
            yield from tracked(pool.map(fn, items, chunksize=chunksize))
    else:
        yield from tracked(map(fn, items))
