"""Building blocks: kernels, continuous-time models, input spaces."""

from .kernels import GaussianKernel, Hyperparameter, Kernel, ProductKernel
from .models import ContinuousModel, Signature
from .spaces import ActionSet, InputBox

__all__ = [
    "Kernel",
    "Hyperparameter",
    "GaussianKernel",
    "ProductKernel",
    "ContinuousModel",
    "Signature",
    "ActionSet",
    "InputBox",
]
