"""Every public name has a numpydoc docstring that documents what it takes and returns (issue 14, item 3).

The public API is every name in ``pikempc.__all__``: its functions, its classes and their public
methods (classmethods and staticmethods included; an inherited method is checked once, under
the first public class that has it). Properties and data attributes are not checked. Three rules,
checked with ``numpydoc.docscrape`` (as python-control does in its own test suite):

docstring
    Every function, class and public method has a non-empty docstring. No exemptions.
parameters
    Every parameter (beyond ``self`` / ``cls``) appears in the ``Parameters`` (or ``Other
    Parameters``) section of its docstring. A constructor's parameters may instead be documented
    in the class docstring (``Parameters``, ``Other Parameters``, or ``Attributes`` for a
    dataclass field). Not a parameter: a ``**kwargs`` that the function only rejects
    (``check_kwargs_empty(kwargs, ...)``, the guard that turns a positional misuse into a clear
    error).
returns
    A function or method annotated as returning something other than ``None`` has a ``Returns``
    (or ``Yields``) section (``fit`` returning ``self`` too). Unannotated ones are not checked.

Every public name complies; a new one must too.
"""

from __future__ import annotations

import inspect
import re
import warnings
from pathlib import Path

import pytest

numpydoc_docscrape = pytest.importorskip("numpydoc.docscrape", reason="numpydoc is not installed (pip install -e '.[test]')")

import pikempc  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RULES = ("docstring", "parameters", "returns")

def _doc(text: str | None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # numpydoc warns about sections it does not know
        return numpydoc_docscrape.NumpyDocString(inspect.cleandoc(text or ""))


def _section_names(doc, sections) -> set[str]:
    names: set[str] = set()
    for section in sections:
        for item in doc[section]:
            for name in item.name.split(","):
                names.add(name.strip().lstrip("*"))
    return names


def _rejects_kwargs(function) -> bool:
    try:
        source = inspect.getsource(function)
    except (OSError, TypeError):
        return False
    return re.search(r"check_kwargs_empty\(\s*kwargs\b", source) is not None


def _parameters(function, skip_first: bool) -> list[str]:
    try:
        parameters = list(inspect.signature(function).parameters.values())
    except (TypeError, ValueError):
        return []
    if skip_first and parameters:
        parameters = parameters[1:]
    names = []
    for p in parameters:
        if p.kind is p.VAR_KEYWORD and _rejects_kwargs(function):
            continue
        names.append(p.name)
    return names


def _returns_something(function) -> bool:
    annotation = inspect.signature(function).return_annotation
    if annotation is inspect.Signature.empty:
        return False
    text = annotation if isinstance(annotation, str) else getattr(annotation, "__name__", repr(annotation))
    return text not in ("None", "NoReturn", "Never")


def _pikempc_class(klass) -> bool:
    return klass.__module__.split(".")[0] == "pikempc"


def public_callables():
    """``(name, function or class, kind, owner class or None)`` for the whole public API."""
    seen: set[int] = set()
    for name in pikempc.__all__:
        obj = getattr(pikempc, name)
        if inspect.isclass(obj):
            yield name, obj, "class", None
            if issubclass(obj, BaseException):
                continue  # errors and warnings: the class docstring is the whole API
            init = obj.__dict__.get("__init__") or next(
                (k.__dict__["__init__"] for k in obj.__mro__ if "__init__" in k.__dict__ and _pikempc_class(k)), None
            )
            if init is not None and id(init) not in seen:
                seen.add(id(init))
                yield f"{name}.__init__", init, "constructor", obj
            for klass in obj.__mro__:
                if not _pikempc_class(klass):
                    continue
                for attr, value in vars(klass).items():
                    if attr.startswith("_"):
                        continue
                    if isinstance(value, staticmethod):
                        function, kind = value.__func__, "staticmethod"
                    elif isinstance(value, classmethod):
                        function, kind = value.__func__, "classmethod"
                    elif inspect.isfunction(value):
                        function, kind = value, "method"
                    else:
                        continue  # properties, data attributes
                    # the attribute as the public class resolves it (an override wins)
                    resolved = inspect.getattr_static(obj, attr)
                    resolved = getattr(resolved, "__func__", resolved)
                    if resolved is not function or id(function) in seen:
                        continue
                    seen.add(id(function))
                    yield f"{name}.{attr}", function, kind, obj
        elif callable(obj):
            yield name, obj, "function", None


def violations() -> dict[str, dict[str, str]]:
    """Rule -> {name: what is missing} over the public API."""
    found: dict[str, dict[str, str]] = {rule: {} for rule in RULES}
    for name, obj, kind, owner in public_callables():
        if kind == "class":
            if not (obj.__doc__ or "").strip():
                found["docstring"][name] = "no class docstring"
            continue
        if kind == "constructor":
            own = obj.__doc__ if obj.__doc__ and obj.__doc__ != object.__init__.__doc__ else ""
            documented = _section_names(_doc(owner.__doc__), ("Parameters", "Other Parameters", "Attributes"))
            documented |= _section_names(_doc(own), ("Parameters", "Other Parameters"))
            missing = [p for p in _parameters(obj, skip_first=True) if p not in documented]
            if missing:
                found["parameters"][name] = ", ".join(missing)
            continue
        text = inspect.getdoc(obj) if owner is None else (obj.__doc__ or _inherited_doc(owner, name.rsplit(".", 1)[1]))
        if not (text or "").strip():
            found["docstring"][name] = "no docstring"
            continue
        doc = _doc(text)
        documented = _section_names(doc, ("Parameters", "Other Parameters"))
        missing = [p for p in _parameters(obj, skip_first=kind in ("method", "classmethod")) if p not in documented]
        if missing:
            found["parameters"][name] = ", ".join(missing)
        if _returns_something(obj) and not (doc["Returns"] or doc["Yields"]):
            found["returns"][name] = "no Returns section"
    return found


def _inherited_doc(owner, attr: str) -> str | None:
    for klass in owner.__mro__[1:]:
        value = klass.__dict__.get(attr)
        if value is not None:
            value = getattr(value, "__func__", value)
            if getattr(value, "__doc__", None):
                return value.__doc__
    return None


FOUND = violations()


def test_the_check_sees_the_public_api():
    names = [name for name, *_ in public_callables()]
    assert set(pikempc.__all__) <= set(names)
    assert "KernelEmbedding.fit" in names and "KernelEmbedding.__init__" in names
    assert len(names) > 150, len(names)


def test_every_public_name_has_a_docstring():
    assert not FOUND["docstring"], FOUND["docstring"]


@pytest.mark.parametrize("rule", ["parameters", "returns"])
def test_numpydoc_sections(rule):
    assert not FOUND[rule], f"document these in numpydoc sections ({rule}): {FOUND[rule]}"


def test_every_public_name_is_in_the_api_reference():
    listed = set(re.findall(r"^\s{3}(\w+)\s*$", (ROOT / "docs" / "api.rst").read_text(), flags=re.M))
    assert not set(pikempc.__all__) - listed, sorted(set(pikempc.__all__) - listed)


@pytest.mark.parametrize("module", ["unicycle", "spring_mass_damper", "f16"])
def test_ready_models_have_docstrings(module):
    import importlib

    mod = importlib.import_module(f"pikempc.models.{module}")
    assert (mod.__doc__ or "").strip()
    missing = [
        name for name in mod.__all__
        if (inspect.isclass(getattr(mod, name)) or inspect.isfunction(getattr(mod, name))) and not (getattr(mod, name).__doc__ or "").strip()
    ]
    assert not missing, missing
