"""Names imported on first use (PEP 562), so that importing a package stays cheap.

``bbtool``, ``bbtool.studies.tables`` and ``bbtool.cli`` export names defined in modules
that import python-control, scipy or matplotlib; :func:`lazy_getattr` makes the module
``__getattr__`` that imports each name's module only when the name is first asked for.
"""

from __future__ import annotations

from collections.abc import Mapping, MutableMapping
from importlib import import_module

__all__ = ["lazy_getattr"]


def lazy_getattr(
    module_name: str,
    namespace: MutableMapping,
    exports: Mapping[str, str | tuple[str, str]],
):
    """A module ``__getattr__`` that imports the names of ``exports`` on first use.

    Parameters
    ----------
    module_name : str
        The module whose ``__getattr__`` this is (for the error message).
    namespace : dict
        That module's ``globals()``: a name, once imported, is stored there.
    exports : mapping
        name -> module (the name is the same there) or (module, name there); a module
        is absolute (``"bbtool.studies.tables"``) or relative to ``bbtool``
        (``"base.errors"``).

    Returns
    -------
    callable
        The ``__getattr__(name)`` of the module: the exported object, imported once.

    Examples
    --------
    >>> namespace = {}
    >>> getter = lazy_getattr("demo", namespace, {"PlantParameters": "base.parameters"})
    >>> getter("PlantParameters").__name__, "PlantParameters" in namespace
    ('PlantParameters', True)
    >>> getter("nothing")
    Traceback (most recent call last):
    ...
    AttributeError: module 'demo' has no attribute 'nothing'
    """
    targets = {}
    for name, target in exports.items():
        module, attribute = target if isinstance(target, tuple) else (target, name)
        if module != "bbtool" and not module.startswith("bbtool."):
            module = f"bbtool.{module}"
        targets[name] = (module, attribute)

    def __getattr__(name: str):
        target = targets.get(name)
        if target is None:
            raise AttributeError(f"module {module_name!r} has no attribute {name!r}")
        value = getattr(import_module(target[0]), target[1])
        namespace[name] = value
        return value

    return __getattr__
