"""Analytic BRDF models and their registry :data:`MODELS`."""

from __future__ import annotations

from collections.abc import Mapping

from ..errors import UnknownModelError, choices
from . import abc, ashikhmin_shirley, ggx, lambert
from .base import Model, Parameter, Params


class _Registry(Mapping):
    """Name -> :class:`Model`; an unknown name raises an error listing the valid names."""

    def __init__(self, models):
        self._models = {m.name: m for m in models}

    def __getitem__(self, name: str) -> Model:
        try:
            return self._models[name]
        except KeyError:
            raise UnknownModelError(
                f"unknown model {name!r}; valid models: {choices(self._models)}"
            ) from None

    def __contains__(self, name: object) -> bool:
        return name in self._models

    def get(self, name: str, default=None):
        return self._models.get(name, default)

    def __iter__(self):
        return iter(self._models)

    def __len__(self) -> int:
        return len(self._models)


#: The models fits and edits can use, by name.
MODELS: Mapping[str, Model] = _Registry([ggx.MODEL, ashikhmin_shirley.MODEL, abc.MODEL])
#: Also available for building blocks, but not fitted on its own by default.
LAMBERT = lambert.MODEL


def resolve(model: str | Model) -> Model:
    """``model`` itself if it is a :class:`Model`, else the model of that name in :data:`MODELS`
    (an unknown name raises :class:`~brdf_usd.errors.UnknownModelError` listing the valid ones)."""
    return model if isinstance(model, Model) else MODELS[model]

__all__ = ["LAMBERT", "MODELS", "Model", "Parameter", "Params", "resolve"]
