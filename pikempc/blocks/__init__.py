"""Building blocks: kernels, continuous-time models, input spaces."""

from .kernels import GaussianKernel, Kernel, ProductKernel
from .models import ContinuousModel, Signature
from .spaces import ActionSet, InputBox

__all__ = ["Kernel", "GaussianKernel", "ProductKernel", "ContinuousModel", "Signature", "ActionSet", "InputBox"]
