"""Progress bars for the mapping stages (tqdm on stderr; off when ``enabled`` is False)."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")


def progress(items: Iterable[T], desc: str, unit: str = "it", enabled: bool = True,
             total: int | None = None) -> Iterator[T]:
    from tqdm import tqdm

    yield from tqdm(items, desc=desc, unit=unit, disable=not enabled, total=total, leave=False,
                    dynamic_ncols=True)
