"""Option values Typer would pass through Pydantic unchanged skip it, so a light command never imports Pydantic.

Typer (0.2x) converts every parameter value with a Pydantic ``TypeAdapter``
built the first time the parameter is processed, even for a value it keeps
as it is (a default, a name): importing Pydantic and building the adapters
cost a light command about a tenth of a second. :func:`defer_pydantic`
gives a parameter a conversion that returns, without Pydantic, the values
whose result is certain, and hands every other value to the adapter Typer
would have used (built then; None never reaches either, as in Typer):

- ``str``, ``bool``: a str or a bool, as it is;
- ``int``, ``float`` without a range (``min``/``max``/``clamp``): a value of
  exactly that type, as it is; a plain decimal (``12``, ``-0.25``), as
  ``int()``/``float()`` read it, which is what Pydantic gives for those;
- an Enum: Typer's own choice matching (the function its adapter calls);
- anything else, and any value those refuse: Typer's adapter, so every
  error message is Typer's and Pydantic's, word for word.

tests/test_light_commands.py checks the light commands import no Pydantic
and that each shortcut gives what the adapter gives.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

_ASK = object()  # the adapter decides
_DIGITS = r"-?(?:0|[1-9][0-9]{0,14})"
_DECIMAL = {int: re.compile(_DIGITS), float: re.compile(_DIGITS + r"(?:\.[0-9]{1,15})?")}


def plain_value(annotation: Any, info: Any, value: Any, ctx: Any = None) -> Any:
    """Return what Typer's Pydantic adapter returns for ``value``, where that is certain; else ``_ASK``."""
    if getattr(info, "parser", None) is not None:
        return _ASK
    if annotation in (str, bool):
        return value if type(value) is annotation else _ASK
    if annotation in _DECIMAL:
        if getattr(info, "min", None) is not None or getattr(info, "max", None) is not None or getattr(info, "clamp", False):
            return _ASK
        if type(value) is annotation:
            return value
        if type(value) is str and _DECIMAL[annotation].fullmatch(value):
            return annotation(value)
        return _ASK
    if isinstance(annotation, type) and issubclass(annotation, Enum):
        from typer._param_types import coerce_cli_choice

        try:
            return coerce_cli_choice(value, choices=list(annotation), case_sensitive=info.case_sensitive, ctx=ctx)
        except Exception:  # the adapter raises it again, as Typer words it
            return _ASK
    return _ASK


def _runtime_class():
    """Return the light conversion class, or None where Typer converts without a runtime parameter."""
    try:
        from typer._coercion import RuntimeParam, build_runtime_param
    except ImportError:  # a Typer without Pydantic conversion: nothing to defer
        return None

    @dataclass(frozen=True)
    class Plain(RuntimeParam):
        """Typer's conversion of one parameter, with Pydantic's adapter built only for a value that needs it."""

        descriptor: Any = None
        _adapter: dict = field(default_factory=dict, compare=False, repr=False)

        def _coerce_value(self, value: Any, param: Any, ctx: Any) -> Any:
            got = plain_value(self.annotation, self.parameter_info, value, ctx)
            if got is not _ASK:
                return got
            if "full" not in self._adapter:
                self._adapter["full"] = build_runtime_param(self.descriptor)
            return self._adapter["full"]._coerce_value(value, param=param, ctx=ctx)

    return Plain


_PLAIN = []


def defer_pydantic(param: Any) -> None:
    """Give ``param`` (a Typer option or argument) the light conversion; leave any other parameter as it is."""
    d = getattr(param, "type_descriptor", None)
    if d is None or getattr(param, "_runtime_param", False) is not None or d.file_annotation is not None:
        return  # not Typer's, already converting, or a file (opened by Typer's own conversion)
    if not _PLAIN:
        _PLAIN.append(_runtime_class())
    if _PLAIN[0] is None:
        return
    try:
        param._runtime_param = _PLAIN[0](annotation=d.annotation, parameter_info=d.parameter_info, descriptor=d)
    except TypeError:  # a Typer whose runtime parameter takes other fields: keep its own conversion
        _PLAIN[0] = None
