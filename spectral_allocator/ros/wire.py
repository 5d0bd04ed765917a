"""Typed JSON documents on ``std_msgs/String``: declared once, decoded and validated in one pass.

A document is a frozen :class:`msgspec.Struct` (a subclass of :class:`Document`) whose
``schema`` and ``version`` fields are ``Literal`` types, and whose other fields carry
their rules in the type: ``msgspec.Meta`` bounds (``ge``, ``min_length``), ``Literal``
choices, unions (a node id is an integer or a string; a JSON ``true`` is not an
integer). Cross-field rules live in the struct's ``__post_init__``, which runs when a
builder makes the struct and when a decoder reads one.

:class:`Codec` holds the one decoder of a document type (made once) and the size cap
applied before parsing. A valid message costs one pass of msgspec's decoder. A refused
one is read a second time, by :func:`~spectral_allocator.core.graph.parse_json_text`,
to say why in the words of the field: the error names the field (``explored[1]``,
``robots['robot2'].state``) and the value, with the text the field's type declares
(:func:`rule`). Every refusal is a ``ValueError``.
"""

from __future__ import annotations

import functools
import math
import re
import types
import typing
from collections.abc import Callable
from typing import Annotated, Any, Union

import msgspec
import numpy as np
from std_msgs.msg import String

from spectral_allocator.core.graph import parse_json_text


def _numpy_scalar(value):
    # Positions and times taken from arrays are numpy scalars (json.dumps writes its
    # float64 as a float); JSON knows plain numbers.
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise NotImplementedError(f"{type(value).__name__} is not JSON serialisable")


#: The one encoder of every document (compact JSON; a struct's fields in declaration
#: order, so ``schema``, ``version`` and a robot's ``robot`` come first).
ENCODER = msgspec.json.Encoder(enc_hook=_numpy_scalar)

_AT = re.compile(r"^(?P<what>.*?)(?: - at `\$(?P<path>.*)`)?$", re.DOTALL)
_MISSING = re.compile(r"^Object missing required field `(?P<field>[^`]*)`$")
_STEP = re.compile(r"\.([^.\[]+)|\[(\d+|\.\.\.)\]")
_ABSENT = object()
_ANY = msgspec.json.Decoder()
_UNIONS = (Union, types.UnionType)


def rule(tp, error: str | Callable[[Any], str], *, missing: str | None = None,
         at_container: bool = False, **constraints):
    """``tp`` annotated with ``msgspec.Meta(**constraints)`` and the text of a refusal.

    ``error``: what follows ``<field>: `` when a value of this type is refused, as a
    format string of ``value`` and ``kind`` (its JSON type's name) or a callable of the
    value; ``missing``: the text for an absent field (default: ``error`` of None);
    ``at_container``: a refused item is named by its container (``regions['r']``, not
    ``regions['r'][3]``).
    """
    extra = {"error": error, "missing": missing, "at_container": at_container}
    return Annotated[tp, msgspec.Meta(**constraints, extra=extra)]


def _finite_number(value) -> bool:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:   # an integer past the range of a float
        return False


def _number_error(minimum=None, maximum=None):
    def error(value) -> str:
        if not _finite_number(value):
            return f"{value!r:.80} must be a finite number"
        if maximum is not None and value > maximum:
            return f"{value} must be in [{minimum:g}, {maximum:g}]"
        return f"{value!r} must be >= {minimum}"
    return error


#: The field types of the documents, each with the text of its refusal.
Name = rule(str, "{value!r} must be a non-empty string", min_length=1)
Count = rule(int, "{value!r} must be an integer >= 0", ge=0)
Flag = rule(bool, "{value!r} must be true or false")
#: A finite number (JSON has no NaN or infinity; msgspec refuses what overflows a float).
Finite = rule(float, _number_error())
Seconds = rule(float, _number_error(0.0), ge=0.0)
Metres = rule(float, _number_error(0.0), ge=0.0)
Fraction = rule(float, _number_error(0.0, 1.0), ge=0.0, le=1.0)
_NOT_A_NODE = "{value!r} is not a node id (integer or string)"
#: A graph's node id: an integer or a string (``true`` is neither).
NodeId = rule(int | str, _NOT_A_NODE)
OptionalNodeId = rule(int | str | None, _NOT_A_NODE)
NodeIds = rule(list[NodeId], "expected a list of node ids, got {kind}")


class Document(msgspec.Struct, frozen=True, kw_only=True, omit_defaults=True):
    """A versioned JSON document; a subclass declares ``schema`` and ``version`` as Literals.

    ``SCHEMA`` and ``VERSION`` (class attributes) are read from those declarations. A
    field at its default (an optional one left out) is not written: a reader takes the
    default for an absent field.
    """

    schema: str
    version: int

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        hints = typing.get_type_hints(cls)
        cls.SCHEMA = typing.get_args(hints["schema"])[0] if typing.get_args(hints["schema"]) else None
        cls.VERSION = typing.get_args(hints["version"])[0] if typing.get_args(hints["version"]) else None

    @classmethod
    def new(cls, **fields):
        """The document with its own ``schema`` and ``version``."""
        return cls(schema=cls.SCHEMA, version=cls.VERSION, **fields)

    def to_msg(self) -> String:
        """The document as compact JSON in a ``std_msgs/String``."""
        return String(data=ENCODER.encode(self).decode())


def plain(document: msgspec.Struct) -> dict:
    """A struct as a dict, nested structs (in lists and dicts too) as dicts, without the
    unset fields. The values are the struct's own (no copy of a list)."""
    fields = msgspec.structs.asdict(document)
    for name in _composite_fields(type(document)):
        value = fields[name]
        if value is msgspec.UNSET:
            del fields[name]
        elif isinstance(value, msgspec.Struct):
            fields[name] = plain(value)
        elif isinstance(value, list) and value and isinstance(value[0], msgspec.Struct):
            fields[name] = [plain(item) for item in value]
        elif isinstance(value, dict) and value and isinstance(next(iter(value.values())), msgspec.Struct):
            fields[name] = {key: plain(item) for key, item in value.items()}
    return fields


@functools.cache
def _composite_fields(struct: type) -> tuple[str, ...]:
    """The fields of ``struct`` whose type holds a struct or may be unset (the rest are
    plain values already: the cost of :func:`plain` stays that of a copy of the fields)."""
    def composite(tp) -> bool:
        if tp is msgspec.UnsetType or (isinstance(tp, type) and issubclass(tp, msgspec.Struct)):
            return True
        return any(composite(arg) for arg in typing.get_args(tp) if not isinstance(arg, msgspec.Meta))

    hints = typing.get_type_hints(struct, include_extras=True)
    return tuple(name for name in struct.__struct_fields__ if composite(hints[name]))


class Codec:
    """The decoder of one document type.

    ``what``: the document's short name in messages (``progress``); ``max_chars``: longer
    texts are refused unparsed; ``version_error``: the refusal of another version, a
    format string of ``value``, ``what`` and ``version``.
    """

    def __init__(self, document: type[Document], what: str, *, max_chars: int,
                 version_error: str = "version: {value!r} of {what} is not supported "
                                      "(expected {version})"):
        self.document = document
        self.what = what
        self.max_chars = max_chars
        self.version_error = version_error
        self._decoder = msgspec.json.Decoder(document)

    def text(self, msg, max_chars: int | None = None) -> str:
        """The JSON text of ``msg`` (a ``std_msgs/String`` or a str), its size checked."""
        text = msg.data if isinstance(msg, String) else msg
        if not isinstance(text, str):
            raise ValueError(f"{self.what}: expected JSON text, got {type(text).__name__}")
        limit = self.max_chars if max_chars is None else max_chars
        if len(text) > limit:
            raise ValueError(f"{self.what}: {len(text)} characters exceed the limit {limit}")
        return text

    def decode(self, msg, *, max_chars: int | None = None):
        """The validated document of ``msg``; ``ValueError`` naming the field otherwise."""
        text = self.text(msg, max_chars)
        try:
            return self._decoder.decode(text)
        except (msgspec.DecodeError, RecursionError, UnicodeError) as error:
            raise self.refusal(text, error) from None

    def decode_open(self, msg, *, max_chars: int | None = None):
        """(validated document, every field as parsed) of an open document: one that may
        carry fields beyond the declared ones, which its readers keep."""
        text = self.text(msg, max_chars)
        try:
            document = _ANY.decode(text)
        except (msgspec.DecodeError, RecursionError, UnicodeError) as error:
            raise self.refusal(text, error) from None
        return self.convert(document, text), document

    def convert(self, document, text: str):
        """The validated document of an already parsed ``document`` (of ``text``)."""
        try:
            return msgspec.convert(document, self.document)
        except msgspec.ValidationError as error:
            raise self.refusal(text, error, document) from None

    def refusal(self, text: str, error: Exception, document=_ABSENT) -> ValueError:
        """Why ``text`` was refused, in the words of the field (read once more)."""
        if document is _ABSENT:
            # Not JSON, nested too deeply, not an object: the reason of the plain parser.
            document = parse_json_text(text, self.what, max_chars=len(text))
        if not isinstance(document, dict):
            return ValueError(f"{self.what}: top level must be an object, got {type(document).__name__}")
        if document.get("schema") != self.document.SCHEMA:
            return ValueError(f"schema: {document.get('schema')!r} is not {self.document.SCHEMA!r}")
        if document.get("version") != self.document.VERSION:
            return ValueError(self.version_error.format(value=document.get("version"),
                                                        what=self.what, version=self.document.VERSION))
        if isinstance(error.__cause__, ValueError):   # a cross-field rule of __post_init__
            return ValueError(str(error.__cause__))
        try:
            because = explain(self.document, document, str(error))
        except Exception:   # the reason of a refusal must never be a new failure
            because = None
        return ValueError(because or f"{self.what}: {error}")


def explain(document_type, document: dict, message: str) -> str | None:
    """``<field>: <the field type's refusal text>`` for msgspec's ``message`` about
    ``document``, or None where the path cannot be followed."""
    match = _AT.match(message)
    steps = _STEP.findall(match["path"] or "")
    missing = _MISSING.match(match["what"])
    if missing:
        steps.append((missing["field"], ""))
    tp, value, label = document_type, document, ""
    found = None   # (rule, label, value) of the innermost type along the path with a rule
    for name, index in steps:
        outer = label
        tp, value, label = _step(tp, value, label, name, index)
        if tp is None:
            return None
        extra = _rule_of(tp)
        if extra is not None:
            found = (extra, outer if extra["at_container"] else label, value)
    if found is None:
        return f"{label}: {match['what']}" if label else None
    extra, label, value = found
    if value is _ABSENT and extra.get("missing"):
        return f"{label}: {extra['missing']}"
    value = None if value is _ABSENT else value
    error = extra["error"]
    text = error(value) if callable(error) else error.format(value=value, kind=type(value).__name__)
    return f"{label}: {text}"


def _step(tp, value, label: str, name: str, index: str):
    """(type, value, label) one step down ``name`` (a field) or ``index`` (an item)."""
    container = _container(tp)
    if name:
        fields = {f.encode_name: f for f in msgspec.structs.fields(container)} \
            if isinstance(container, type) and issubclass(container, msgspec.Struct) else {}
        if name not in fields:
            return None, None, label
        value = value.get(name, _ABSENT) if isinstance(value, dict) else _ABSENT
        return fields[name].type, value, f"{label}.{name}" if label else name
    args = typing.get_args(container)
    if typing.get_origin(container) is list and isinstance(value, list) and index != "...":
        position = int(index)
        return args[0], value[position] if position < len(value) else _ABSENT, f"{label}[{position}]"
    if typing.get_origin(container) is dict and isinstance(value, dict):
        for key, item in value.items():   # msgspec names no key: the first refused one
            try:
                msgspec.convert(item, args[1])
            except msgspec.ValidationError:
                return args[1], item, f"{label}[{key!r:.40}]"
    return None, None, label


def _container(tp):
    """The struct, list or dict type inside annotations and optional unions."""
    tp = _bare(tp)
    if typing.get_origin(tp) in _UNIONS:
        for member in typing.get_args(tp):
            member = _bare(member)
            if typing.get_origin(member) in (list, dict) or (
                    isinstance(member, type) and issubclass(member, msgspec.Struct)):
                return member
    return tp


def _bare(tp):
    return typing.get_args(tp)[0] if typing.get_origin(tp) is Annotated else tp


def _rule_of(tp) -> dict | None:
    """The refusal text :func:`rule` attached to ``tp`` (or to a member of its union)."""
    if typing.get_origin(tp) is Annotated:
        for meta in reversed(tp.__metadata__):   # the outermost rule: the last one
            if isinstance(meta, msgspec.Meta) and meta.extra and "error" in meta.extra:
                return meta.extra
        tp = typing.get_args(tp)[0]
    if typing.get_origin(tp) in _UNIONS:
        for member in typing.get_args(tp):
            found = _rule_of(member) if typing.get_origin(member) is Annotated else None
            if found:
                return found
    return None


__all__ = ["ENCODER", "Codec", "Count", "Document", "Finite", "Flag", "Fraction", "Metres", "Name", "NodeId",
           "NodeIds", "OptionalNodeId", "Seconds", "explain", "plain", "rule"]
