"""Constructor parameters as in scikit-learn: ``get_params`` and ``set_params`` read and write the constructor arguments."""

from __future__ import annotations

import inspect
from typing import Any

__all__ = ["Parameters"]


class Parameters:
    """``get_params()`` returns the constructor arguments by name, stored as same-named attributes.

    ``type(obj)(**obj.get_params())`` builds an unfitted copy. ``set_params(**p)`` validates the
    new values by building such a copy, then sets them on ``self`` (learned state, ending in
    ``_``, is kept until the next fit) and returns ``self``.
    """

    @classmethod
    def _param_names(cls) -> list[str]:
        signature = inspect.signature(cls.__init__)
        skip = (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)
        return [p.name for p in list(signature.parameters.values())[1:] if p.kind not in skip]

    def get_params(self, deep: bool = False) -> dict[str, Any]:
        """The constructor arguments, by name.

        Parameters
        ----------
        deep : bool, default False
            Accepted for scikit-learn and ignored: nested objects (e.g. kernels) are returned as they are.

        Returns
        -------
        dict
            ``{name: value}`` for every constructor argument; ``type(self)(**params)`` is an unfitted copy.
        """
        params = {}
        for name in self._param_names():
            try:
                params[name] = getattr(self, name)
            except AttributeError:
                raise AttributeError(
                    f"get_params: {type(self).__name__} does not store its constructor argument {name!r} as the "
                    f"attribute self.{name} (scikit-learn's convention); store it, or override get_params"
                ) from None
        return params

    def set_params(self, **params: Any) -> Any:
        """Set constructor arguments (learned state is kept until the next fit).

        Parameters
        ----------
        **params
            ``name=value`` for constructor arguments; the new values are validated by building
            an unfitted copy first, and an unknown name is a TypeError.

        Returns
        -------
        self
        """
        known = self._param_names()
        unknown = sorted(set(params) - set(known))
        if unknown:
            raise TypeError(f"set_params: unknown parameters {unknown} for {type(self).__name__}; expected some of {known}")
        rebuilt = type(self)(**{**self.get_params(), **params})
        for name in params:
            setattr(self, name, getattr(rebuilt, name))
        return self
