r"""Saving and loading fitted embeddings and discrete models: one portable, versioned, pickle-free file.

The file is one ``.npz`` archive (``numpy.savez``; read with ``numpy.load(allow_pickle=False)``):

* the member ``pikempc`` holds the metadata, a 0-d unicode array with one JSON document: ``format`` (``"pikempc"``),
  ``format_version`` (:data:`FORMAT_VERSION`), ``library_version``, ``class`` (``"KernelEmbedding"`` or
  ``"DiscreteModel"``), ``content`` (below) and ``arrays`` (the dtype and shape of every other member, checked at load);
* every other member is one array, named by its place in ``content`` (e.g. ``embedding/fitted/representation_/base/cholesky/lower``).

For an embedding, ``content`` has its constructor parameters (``params``, the kernels as ``{"__kernel__": class,
"params": ...}``), the prior (``prior``: ``kind`` ``"none"``, ``"DiscreteModel"``, ``"casadi.Function"`` (serialised by
CasADi, as bytes in the member ``prior/function``) or ``"unstored"``), a readable ``summary`` (kernel, hyperparameters,
lambda, form, representation kind, dimensions) and the fitted state (``fitted``: every attribute ending in ``_``, the
representation as its own arrays (each representation class's ``to_arrays`` / ``from_arrays``), not refitted at load,
so predictions are bit-identical whatever the BLAS). Small 1-D arrays are written inline in the JSON (``{"__ndarray__":
[...], "dtype": ..., "shape": ...}``, exact: floats are written with their shortest round-tripping repr), larger ones
as members (``{"__array__": name}``); tuples as ``{"__tuple__": [...]}``, non-finite floats as ``{"__float__": "nan"}``.

A prior that is a numpy callable (or a CasADi Function that CasADi cannot serialise) is not stored: :func:`save`
raises unless ``allow_unstored_prior=True``, and :func:`load` then needs it as ``prior=``. Custom kernel classes are
named ``module:qualname`` and given to :func:`load` as ``kernels=[MyKernel]`` (no class is imported by name from a file).
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
import os
import zipfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ..base.errors import FileFormatError, PikempcError, ValidationError
from ..base.version import __version__
from ..blocks.kernels import GaussianKernel, Kernel, ProductKernel
from ..tools.discrete_model import DiscreteModel
from .fallback import FallbackRepresentation
from .low_rank import LowRankRepresentation
from .prior import as_prior
from .representation import EmptyRepresentation, ExactRepresentation, Representation
from .selection import HyperparameterSelection, LeaveOneOutResult

__all__ = ["FORMAT_VERSION", "Persistent", "save", "load"]

#: The version of the file layout this module writes; it reads this one and every older one.
FORMAT_VERSION = 1
_MAGIC = "pikempc"
_META = "pikempc"
_ZIP_MAGIC = b"PK\x03\x04"
#: Arrays up to this many entries (1-D, finite) are written inline in the JSON.
_INLINE = 32
_BUILTIN_KERNELS: dict[str, type] = {"GaussianKernel": GaussianKernel, "ProductKernel": ProductKernel}
_REPRESENTATIONS: dict[str, type] = {
    "exact": ExactRepresentation, "low_rank": LowRankRepresentation, "empty": EmptyRepresentation, "fallback": FallbackRepresentation,
}
_DATACLASSES: dict[str, type] = {"LeaveOneOutResult": LeaveOneOutResult, "HyperparameterSelection": HyperparameterSelection}
_MARKERS = ("__array__", "__ndarray__", "__tuple__", "__float__", "__kernel__", "__dataclass__")


class Persistent:
    """The ``save`` method of an estimator that :func:`load` can read back (a base class of :class:`~pikempc.KernelEmbedding`)."""

    def save(self, path: str | os.PathLike[str], *, allow_unstored_prior: bool = False) -> Path:
        """Write this fitted embedding to ``path``: one ``.npz`` file (:func:`pikempc.save`; read it with :func:`pikempc.load`).

        Parameters
        ----------
        path : str or path-like
        allow_unstored_prior : bool, default False
            Save an embedding whose prior cannot be stored (a numpy callable) without it; :func:`pikempc.load` then needs ``prior=``.

        Returns
        -------
        Path
        """
        return save(self, path, allow_unstored_prior=allow_unstored_prior)


# ------------------------------------------------------------------------------ public API
def save(obj: Any, path: str | os.PathLike[str], *, allow_unstored_prior: bool = False) -> Path:
    """Write a fitted :class:`~pikempc.KernelEmbedding` or a :class:`~pikempc.DiscreteModel` to ``path``.

    One ``.npz`` file (the name used as given), written atomically (layout: :mod:`pikempc.embedding.persistence`); read it with :func:`load`.

    Parameters
    ----------
    obj : KernelEmbedding or DiscreteModel
    path : str or path-like
    allow_unstored_prior : bool, default False
        Save an embedding whose prior cannot be stored (a numpy callable, or a CasADi Function
        that CasADi cannot serialise) without it; :func:`load` then needs ``prior=``.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    NotFittedError
        For an embedding that is not fitted.
    ValidationError
        For a prior that cannot be stored (without ``allow_unstored_prior``), or a kernel
        parameter or fitted value that has no representation in the file.
    """
    encoder = _Encoder()
    if isinstance(obj, DiscreteModel):
        cls, content = "DiscreteModel", {"model": encoder.part("model", obj.to_arrays())}
    elif isinstance(obj, Persistent):
        cls, content = type(obj).__name__, _embedding_content(obj, encoder, allow_unstored_prior)
    else:
        raise TypeError(f"save: expected a fitted KernelEmbedding or a DiscreteModel, got {type(obj).__name__}")
    header = {"format": _MAGIC, "format_version": FORMAT_VERSION, "library_version": __version__, "class": cls, "content": content}
    return _write(Path(path), header, encoder.arrays)


def load(path: str | os.PathLike[str], *, prior: Any = None, kernels: Iterable[type] = ()) -> Any:
    """Read a :class:`~pikempc.KernelEmbedding` or :class:`~pikempc.DiscreteModel` written by :func:`save`.

    Parameters
    ----------
    path : str or path-like
    prior : DiscreteModel, casadi.Function or callable, optional
        The prior of an embedding saved with ``allow_unstored_prior=True`` (required then, and
        only then).
    kernels : iterable of Kernel classes
        The classes of custom kernels the file names (``module:qualname``); pikempc's own are known.

    Returns
    -------
    KernelEmbedding or DiscreteModel

    Raises
    ------
    FileFormatError
        For a file that is not a pikempc file, is corrupted or truncated, or was written in a
        newer format version than this pikempc reads.
    ValidationError
        For a missing or unexpected ``prior=``, or a kernel class not given in ``kernels``.
    """
    path = Path(path)
    header, arrays = _read(path)
    cls, content = header.get("class"), header.get("content")
    if not isinstance(content, dict):
        raise FileFormatError(f"{path}: corrupted pikempc file: no content in its metadata")
    decoder = _Decoder(arrays, kernels, path)
    if cls == "DiscreteModel":
        if prior is not None:
            raise ValidationError(f"prior: {path} holds a DiscreteModel, which takes no prior=")
        return decoder.guard(lambda: DiscreteModel.from_arrays(content["model"]["meta"], decoder.part(content["model"])))
    target = _persistent_classes().get(cls)
    if target is None:
        raise FileFormatError(f"{path}: unknown class {cls!r} in the pikempc file (this pikempc reads KernelEmbedding and DiscreteModel)")
    return _restore_embedding(target, content, decoder, prior)


# ------------------------------------------------------------------------------ embeddings
def _embedding_content(emb: Any, encoder: "_Encoder", allow_unstored_prior: bool) -> dict[str, Any]:
    emb.check_fitted()
    params = {name: encoder.value(getattr(emb, name), f"embedding/params/{name}") for name in _param_names(emb) if name != "prior"}
    fitted = {}
    for name, value in vars(emb).items():
        if not name.endswith("_") or name.startswith("_") or name == "prior_":
            continue
        if isinstance(value, Representation):
            fitted[name] = encoder.representation(value, f"embedding/fitted/{name}")
        else:
            fitted[name] = encoder.value(value, f"embedding/fitted/{name}")
    base = getattr(emb.representation_, "base", emb.representation_)
    summary = {
        "kernel": repr(emb.kernel_), "hyperparameters": {h.name: h.value.tolist() for h in emb.kernel_.hyperparameters},
        "regularization": emb.regularization_, "form": emb.form_, "representation": _kind(base),
        "fallback": isinstance(emb.representation_, FallbackRepresentation), "n_states": emb.n_states_, "n_inputs": emb.n_inputs_,
        "n_outputs": emb.n_outputs_, "n_samples": emb.n_samples_, "n_features": emb.n_features_,
    }
    return {"params": params, "prior": _prior_content(emb.prior, encoder, allow_unstored_prior), "summary": summary, "fitted": fitted}


def _prior_content(prior: Any, encoder: "_Encoder", allow_unstored: bool) -> dict[str, Any]:
    if prior is None:
        return {"kind": "none"}
    reason = f"a {type(prior).__module__}.{type(prior).__qualname__} (a numpy callable) has no stored form"
    try:
        if isinstance(prior, DiscreteModel):
            return {"kind": "DiscreteModel", "model": encoder.part("prior", prior.to_arrays())}
        if isinstance(prior, ca.Function):
            text = prior.serialize()
            encoder.arrays["prior/function"] = np.frombuffer(text.encode("utf-8"), dtype=np.uint8)
            return {"kind": "casadi.Function", "name": prior.name()}
    except Exception as exc:  # noqa: BLE001 - CasADi's error, reported with what to do
        reason = f"CasADi cannot serialise it ({exc})"
    if not allow_unstored:
        raise ValidationError(
            f"prior: cannot store this embedding's prior in a file: {reason}; save(..., allow_unstored_prior=True) "
            "saves the embedding without it, and load(path, prior=...) then takes it (or use a DiscreteModel or casadi.Function prior)"
        )
    return {"kind": "unstored", "type": f"{type(prior).__module__}.{type(prior).__qualname__}"}


def _restore_embedding(cls: type, content: dict[str, Any], decoder: "_Decoder", prior: Any) -> Any:
    stored = content.get("prior", {}).get("kind") if isinstance(content.get("prior"), dict) else None
    if stored == "unstored" and prior is None:
        raise ValidationError(
            f"prior: {decoder.path} was saved without its prior (a {content['prior'].get('type')}, allow_unstored_prior=True): "
            "pass it as load(path, prior=...)"
        )
    if stored != "unstored" and prior is not None:
        raise ValidationError(f"prior: {decoder.path} stores its prior ({stored}); prior= is only for a file saved with allow_unstored_prior=True")

    def build() -> Any:
        prior_value = prior if stored == "unstored" else _load_prior(content["prior"], decoder)
        params = {name: decoder.value(value) for name, value in content["params"].items()}
        emb = cls(prior_value, **params)
        fitted = dict(content["fitted"])
        representation = fitted.pop("representation_")
        for name, value in fitted.items():
            setattr(emb, name, decoder.value(value))
        emb.prior_ = as_prior(prior_value)
        emb.representation_ = decoder.representation(representation, emb.kernel_, emb.feature_scale_)
        emb.check_fitted()
        return emb

    return decoder.guard(build)


def _load_prior(meta: dict[str, Any], decoder: "_Decoder") -> Any:
    kind = meta["kind"]
    if kind == "none":
        return None
    if kind == "DiscreteModel":
        return DiscreteModel.from_arrays(meta["model"]["meta"], decoder.part(meta["model"]))
    if kind == "casadi.Function":
        return ca.Function.deserialize(decoder.arrays["prior/function"].tobytes().decode("utf-8"))
    raise ValueError(f"unknown prior kind {kind!r}")


def _param_names(emb: Any) -> list[str]:
    signature = inspect.signature(type(emb).__init__)
    return [p.name for p in list(signature.parameters.values())[1:] if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]


def _persistent_classes() -> dict[str, type]:
    out, todo = {}, list(Persistent.__subclasses__())
    while todo:
        cls = todo.pop()
        out.setdefault(cls.__name__, cls)
        todo.extend(cls.__subclasses__())
    return out


def _kind(representation: Representation) -> str:
    for kind, cls in _REPRESENTATIONS.items():
        if type(representation) is cls:
            return kind
    raise ValidationError(f"cannot save a {type(representation).__name__} representation (pikempc saves {sorted(_REPRESENTATIONS)})")


# ------------------------------------------------------------------------------ values
class _Encoder:
    """JSON values of Python objects, collecting the arrays that go into members."""

    def __init__(self) -> None:
        self.arrays: dict[str, np.ndarray] = {}

    def part(self, key: str, state: tuple[dict[str, Any], dict[str, np.ndarray]]) -> dict[str, Any]:
        meta, arrays = state
        self.arrays.update({f"{key}/{name}": np.asarray(value) for name, value in arrays.items()})
        return {"key": key, "meta": meta, "arrays": sorted(arrays)}

    def representation(self, representation: Representation, key: str) -> dict[str, Any]:
        out = {"kind": _kind(representation), **self.part(key, representation.to_arrays())}
        if isinstance(representation, FallbackRepresentation):
            out["base"] = self.representation(representation.base, f"{key}/base")
        return out

    def value(self, value: Any, key: str) -> Any:
        if value is None or isinstance(value, (bool, str)):
            return value
        if isinstance(value, (int, np.integer)) and not isinstance(value, np.bool_):
            return int(value)
        if isinstance(value, (float, np.floating)):
            return float(value) if math.isfinite(value) else {"__float__": repr(float(value))}
        if isinstance(value, np.bool_):
            return bool(value)
        if isinstance(value, np.ndarray):
            return self._array(value, key)
        if isinstance(value, tuple):
            return {"__tuple__": [self.value(v, f"{key}/{i}") for i, v in enumerate(value)]}
        if isinstance(value, list):
            return [self.value(v, f"{key}/{i}") for i, v in enumerate(value)]
        if isinstance(value, dict):
            bad = [k for k in value if not isinstance(k, str) or k in _MARKERS]
            if bad:
                raise ValidationError(f"cannot save {key}: a dict with the key(s) {bad} (keys must be strings other than {list(_MARKERS)})")
            return {k: self.value(v, f"{key}/{k}") for k, v in value.items()}
        if isinstance(value, Kernel):
            return {"__kernel__": _kernel_name(type(value)), "params": {n: self.value(v, f"{key}/{n}") for n, v in value.get_params().items()}}
        if dataclasses.is_dataclass(value) and type(value).__name__ in _DATACLASSES and type(value) is _DATACLASSES[type(value).__name__]:
            fields = {f.name: self.value(getattr(value, f.name), f"{key}/{f.name}") for f in dataclasses.fields(value)}
            return {"__dataclass__": type(value).__name__, "fields": fields}
        raise ValidationError(f"cannot save {key}: a {type(value).__name__} value has no representation in a pikempc file")

    def _array(self, value: np.ndarray, key: str) -> Any:
        if value.dtype == object:
            raise ValidationError(f"cannot save {key}: an array of Python objects (pikempc files hold no pickles)")
        if value.ndim <= 1 and value.size <= _INLINE and value.dtype.kind in "fib" and np.all(np.isfinite(value)):
            return {"__ndarray__": value.tolist(), "dtype": value.dtype.name, "shape": list(value.shape)}
        self.arrays[key] = value
        return {"__array__": key}


class _Decoder:
    """Python objects of the JSON values :class:`_Encoder` wrote, with the file's arrays."""

    def __init__(self, arrays: dict[str, np.ndarray], kernels: Iterable[type], path: Path) -> None:
        self.arrays, self.path = arrays, path
        self.kernels = dict(_BUILTIN_KERNELS)
        for cls in kernels:
            if not (isinstance(cls, type) and issubclass(cls, Kernel)):
                raise TypeError(f"kernels: expected Kernel classes, got {cls!r}")
            self.kernels[_kernel_name(cls)] = cls

    def guard(self, build: Any) -> Any:
        """``build()``, reporting a failure on the file's contents as a FileFormatError (pikempc's own errors pass)."""
        try:
            return build()
        except PikempcError:
            raise
        except (KeyError, ValueError, TypeError, IndexError, AttributeError, RuntimeError) as exc:
            raise FileFormatError(f"{self.path}: corrupted pikempc file: inconsistent contents ({type(exc).__name__}: {exc})") from exc

    def value(self, value: Any) -> Any:
        if isinstance(value, list):
            return [self.value(v) for v in value]
        if not isinstance(value, dict):
            return value
        if "__array__" in value:
            return self.arrays[value["__array__"]]
        if "__ndarray__" in value:
            return np.array(value["__ndarray__"], dtype=np.dtype(value["dtype"])).reshape(value["shape"])
        if "__tuple__" in value:
            return tuple(self.value(v) for v in value["__tuple__"])
        if "__float__" in value:
            return float(value["__float__"])
        if "__kernel__" in value:
            name = value["__kernel__"]
            if name not in self.kernels:
                raise ValidationError(f"kernels: {self.path} uses the kernel class {name}: pass it as load(path, kernels=[{name.split(':')[-1]}])")
            return self.kernels[name](**{k: self.value(v) for k, v in value["params"].items()})
        if "__dataclass__" in value:
            return _DATACLASSES[value["__dataclass__"]](**{k: self.value(v) for k, v in value["fields"].items()})
        return {k: self.value(v) for k, v in value.items()}

    def part(self, meta: dict[str, Any]) -> dict[str, np.ndarray]:
        """The arrays of a part :meth:`_Encoder.part` wrote, by their names in it."""
        return {name: self.arrays[f"{meta['key']}/{name}"] for name in meta["arrays"]}

    def representation(self, meta: dict[str, Any], kernel: Kernel, feature_scale: np.ndarray) -> Representation:
        cls = _REPRESENTATIONS[meta["kind"]]
        arrays = self.part(meta)
        extra = {"base": self.representation(meta["base"], kernel, feature_scale)} if cls is FallbackRepresentation else {}
        return cls.from_arrays(meta["meta"], arrays, kernel=kernel, feature_scale=feature_scale, **extra)


def _kernel_name(cls: type) -> str:
    builtin = _BUILTIN_KERNELS.get(cls.__name__)
    return cls.__name__ if builtin is cls else f"{cls.__module__}:{cls.__qualname__}"


# ------------------------------------------------------------------------------ the file
def _write(path: Path, header: dict[str, Any], arrays: dict[str, np.ndarray]) -> Path:
    header["arrays"] = {key: {"dtype": value.dtype.str, "shape": list(value.shape)} for key, value in sorted(arrays.items())}
    text = json.dumps(header, allow_nan=False, sort_keys=False)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(temporary, "wb") as stream:
            np.savez(stream, **{_META: np.array(text)}, **arrays)
        os.replace(temporary, path)
    finally:
        if temporary.exists():
            temporary.unlink()
    return path


def _read(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    with open(path, "rb") as stream:
        start = stream.read(len(_ZIP_MAGIC))
    if start != _ZIP_MAGIC:
        raise FileFormatError(f"{path}: not a pikempc file (not a .npz archive; pikempc.save writes one)")
    try:  # numpy leaves a file it opened itself open when the archive is unreadable: open it here
        with open(path, "rb") as stream, np.load(stream, allow_pickle=False) as archive:
            if _META not in archive.files:
                raise FileFormatError(f"{path}: not a pikempc file (a .npz archive without pikempc metadata)")
            header = json.loads(str(archive[_META][()]))
            if not isinstance(header, dict) or header.get("format") != _MAGIC:
                raise FileFormatError(f"{path}: not a pikempc file (its metadata does not name the pikempc format)")
            version = header.get("format_version")
            if not isinstance(version, int) or version < 1:
                raise FileFormatError(f"{path}: corrupted pikempc file: format version {version!r}")
            if version > FORMAT_VERSION:
                raise FileFormatError(
                    f"{path}: written in pikempc file format version {version} (by pikempc {header.get('library_version')}); "
                    f"this pikempc ({__version__}) reads format versions up to {FORMAT_VERSION}: upgrade pikempc to load it"
                )
            listed = header.get("arrays", {})
            arrays = {key: archive[key] for key in listed}
    except FileFormatError:
        raise
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError, TypeError, AttributeError, json.JSONDecodeError) as exc:
        raise FileFormatError(f"{path}: corrupted or truncated pikempc file ({type(exc).__name__}: {exc})") from exc
    for key, spec in listed.items():
        if arrays[key].dtype.str != spec["dtype"] or list(arrays[key].shape) != spec["shape"]:
            raise FileFormatError(f"{path}: corrupted pikempc file: member {key} is {arrays[key].dtype.str} {arrays[key].shape}, listed as {spec}")
    return header, arrays
