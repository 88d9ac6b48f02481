"""A memo of one value for the last state it was computed at (a control step asks several times)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["LastState"]


class LastState:
    """``memo(x, compute)`` returns ``compute(x)``, computed once per state (keyed by the bytes of ``x`` as float64)."""

    def __init__(self) -> None:
        self._key: bytes | None = None
        self._value: Any = None

    def __call__(self, x: np.ndarray, compute: Callable[[np.ndarray], Any]) -> Any:
        key = np.asarray(x, dtype=np.float64).tobytes()
        if key != self._key:
            self._value, self._key = compute(x), key
        return self._value

    def __getstate__(self) -> dict[str, Any]:
        return {"_key": None, "_value": None}  # a memo does not travel
