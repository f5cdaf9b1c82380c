"""The public face (issue 11): every public name of ``difffun`` is documented — a
docstring of its own for every function and class, and an entry in the API reference
(docs/api.md) for every name, constants included."""

import inspect
import pathlib
import re
import types

import difffun as df

API = pathlib.Path(__file__).resolve().parents[1] / "docs" / "api.md"


def _public():
    return [n for n in dir(df) if not n.startswith("_")
            and not isinstance(getattr(df, n), types.ModuleType)]


def test_every_public_function_and_class_has_its_own_docstring():
    missing = []
    for n in _public():
        obj = getattr(df, n)
        if inspect.isclass(obj):
            doc = obj.__dict__.get("__doc__")
        elif callable(obj):
            doc = obj.__doc__
        else:
            continue  # constants: documented in the source (#:) and in the reference
        if not (doc and doc.strip()):
            missing.append(n)
    assert not missing


def test_every_public_name_is_in_the_api_reference():
    listed = set(re.findall(r"^::: difffun\.(\w+)", API.read_text(), re.M))
    assert set(_public()) - listed == set()
    assert listed - set(_public()) - {"export", "plotting"} == set()
