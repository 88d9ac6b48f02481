"""Building blocks: kernels, continuous-time models, input spaces."""

from .kernel_checks import check_kernel
from .kernels import GaussianKernel, Hyperparameter, Kernel, ProductKernel
from .models import ContinuousModel, Signature
from .spaces import ActionSet, InputBox

__all__ = [
    "Kernel",
    "Hyperparameter",
    "GaussianKernel",
    "ProductKernel",
    "check_kernel",
    "ContinuousModel",
    "Signature",
    "ActionSet",
    "InputBox",
]
