"""WS-BD XML documents: the ``result`` every operation answers, and the ``configuration``
a client sends.

Values in dictionaries carry their type as ``xsi:type`` (``xs:string``, ``xs:int``,
``Parameter``, ...), as the standard's serialization does. Result elements are written in
the schema's order: status, badFields, captureIds, metadata, message, sensorData,
sessionId.
"""

from __future__ import annotations

import base64
import dataclasses
import datetime as dt
import re
from collections.abc import Sequence
from typing import Any

from lxml import etree

from appliance.api.wsbd.status import Status

SP500_288_V1 = "urn:oid:2.16.840.1.101.3.9.3.1"
OASIS_1_0 = "http://docs.oasis-open.org/bioserv/ns/wsbd-1.0"
DRAFT_2014 = "http://docs.oasis-open.org/biometrics/ns/ws-bd-1.0"
NAMESPACES = (SP500_288_V1, OASIS_1_0, DRAFT_2014)
XSI = "http://www.w3.org/2001/XMLSchema-instance"
XS = "http://www.w3.org/2001/XMLSchema"
XSI_TYPE = f"{{{XSI}}}type"
XSI_NIL = f"{{{XSI}}}nil"
INT32 = range(-(2**31), 2**31)

# Entities are never expanded and nothing is fetched: the body comes from the network.
_PARSER = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False, remove_comments=True,
                          remove_pis=True)


@dataclasses.dataclass(frozen=True)
class Range:
    minimum: Any = None
    maximum: Any = None
    minimum_is_exclusive: bool | None = None
    maximum_is_exclusive: bool | None = None


@dataclasses.dataclass(frozen=True)
class Parameter:
    """What ``info`` says about one key."""

    name: str
    type: str  # an XML Schema type name such as "xs:int"
    default_value: Any = None
    read_only: bool = True
    supports_multiple: bool = False
    allowed_values: Sequence[Any] | None = None


@dataclasses.dataclass(frozen=True)
class Resolution:
    width: float
    height: float
    unit: str


@dataclasses.dataclass
class Result:
    status: Status
    bad_fields: list[str] | None = None
    capture_ids: list[str] | None = None
    metadata: dict[str, Any] | None = None
    message: str | None = None
    sensor_data: bytes | None = None
    session_id: str | None = None


class DocumentError(ValueError):
    """A request body that is not a readable WS-BD document."""


class BadValues(DocumentError):
    """Values that cannot be read as the type they claim; ``keys`` names them."""

    def __init__(self, keys: list[str]) -> None:
        super().__init__(f"values of {', '.join(keys)} do not match their xsi:type")
        self.keys = keys


# -- writing ------------------------------------------------------------------


# What XML 1.0 cannot hold: C0 controls but tab, newline and return; U+FFFE, U+FFFF; surrogates.
_NOT_XML = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ufffe\uffff\ud800-\udfff]")


def xml_text(text: str) -> str:
    """``text`` as XML can hold it: each character XML 1.0 forbids (a client's text may
    carry any, and lxml refuses them) as U+FFFD."""
    return _NOT_XML.sub("\ufffd", text)


class _Writer:
    def __init__(self, namespace: str) -> None:
        self.ns = namespace

    def element(self, parent: etree._Element, name: str, text: str | None = None) -> etree._Element:
        child = etree.SubElement(parent, f"{{{self.ns}}}{name}")
        if text is not None:
            child.text = xml_text(text)
        return child

    def value(self, parent: etree._Element, name: str, value: Any) -> etree._Element:
        """``<name xsi:type=...>`` holding ``value`` with its type named."""
        node = self.element(parent, name)
        if value is None:
            node.set(XSI_NIL, "true")
            return node
        kind, text = _simple_type(value)
        if kind is not None:
            node.set(XSI_TYPE, kind)
            node.text = text
        elif isinstance(value, Parameter):
            node.set(XSI_TYPE, "Parameter")
            self.parameter(node, value)
        elif isinstance(value, Range):
            node.set(XSI_TYPE, "Range")
            for field, element in (("minimum", "minimum"), ("maximum", "maximum"),
                                   ("minimum_is_exclusive", "minimumIsExclusive"),
                                   ("maximum_is_exclusive", "maximumIsExclusive")):
                if getattr(value, field) is not None:
                    self.value(node, element, getattr(value, field))
        elif isinstance(value, Resolution):
            node.set(XSI_TYPE, "Resolution")
            self.element(node, "width", repr(float(value.width)))
            self.element(node, "height", repr(float(value.height)))
            self.element(node, "unit", value.unit)
        elif isinstance(value, dict):
            node.set(XSI_TYPE, "Dictionary")
            self.dictionary(node, value)
        elif isinstance(value, (list, tuple)):
            node.set(XSI_TYPE, "Array")
            for item in value:
                self.value(node, "element", item)
        else:
            raise TypeError(f"no WS-BD type for {type(value).__name__}")
        return node

    def dictionary(self, node: etree._Element, values: dict[str, Any]) -> None:
        for key, value in values.items():
            item = self.element(node, "item")
            self.element(item, "key", key)
            self.value(item, "value", value)

    def parameter(self, node: etree._Element, parameter: Parameter) -> None:
        self.element(node, "name", parameter.name)
        self.element(node, "type", parameter.type)
        self.element(node, "readOnly", _boolean(parameter.read_only))
        self.element(node, "supportsMultiple", _boolean(parameter.supports_multiple))
        self.value(node, "defaultValue", parameter.default_value)
        if parameter.allowed_values is not None:
            allowed = self.element(node, "allowedValues")
            for value in parameter.allowed_values:
                self.value(allowed, "allowedValue", value)


def _boolean(value: bool) -> str:
    return "true" if value else "false"


def _simple_type(value: Any) -> tuple[str | None, str | None]:
    """``(xsi:type, text)`` of a scalar, ``(None, None)`` for anything structured."""
    if isinstance(value, bool):
        return "xs:boolean", _boolean(value)
    if isinstance(value, int):
        return ("xs:int" if value in INT32 else "xs:long"), str(value)
    if isinstance(value, float):
        return "xs:double", repr(value)
    if isinstance(value, str):
        return "xs:string", value
    if isinstance(value, dt.datetime):
        return "xs:dateTime", value.isoformat()
    if isinstance(value, bytes):
        return "xs:base64Binary", base64.b64encode(value).decode("ascii")
    return None, None


def render(result: Result, namespace: str) -> bytes:
    """The ``result`` document, UTF-8, elements in schema order; absent fields omitted."""
    writer = _Writer(namespace)
    root = etree.Element(f"{{{namespace}}}result", nsmap={None: namespace, "xsi": XSI, "xs": XS})
    writer.element(root, "status", result.status.value)
    if result.bad_fields is not None:
        fields = writer.element(root, "badFields")
        for name in result.bad_fields:
            writer.element(fields, "element", name)
    if result.capture_ids is not None:
        ids = writer.element(root, "captureIds")
        for capture_id in result.capture_ids:
            writer.element(ids, "element", capture_id)
    if result.metadata is not None:
        writer.dictionary(writer.element(root, "metadata"), result.metadata)
    if result.message is not None:
        writer.element(root, "message", result.message)
    if result.sensor_data is not None:
        writer.element(root, "sensorData", base64.b64encode(result.sensor_data).decode("ascii"))
    if result.session_id is not None:
        writer.element(root, "sessionId", result.session_id)
    return etree.tostring(root, xml_declaration=True, encoding="utf-8")


# -- reading ------------------------------------------------------------------

_SCALARS = {
    "string": str,
    "boolean": lambda text: {"true": True, "1": True, "false": False, "0": False}[text],
    "double": float,
    "float": float,
    "decimal": float,
}
_INTEGERS = ("int", "long", "short", "byte", "integer", "nonNegativeInteger", "positiveInteger",
             "unsignedInt", "unsignedShort", "unsignedByte", "unsignedLong")


def _local(tag: object) -> str:
    return etree.QName(tag).localname if isinstance(tag, str) else ""


def _read_value(node: etree._Element) -> Any:
    if node.get(XSI_NIL) in ("true", "1"):
        return None
    declared = node.get(XSI_TYPE)
    if declared is None:
        return (node.text or "").strip()
    prefix, _, local = declared.rpartition(":")
    namespace = node.nsmap.get(prefix or None)
    text = (node.text or "").strip()
    if namespace == XS:
        if local in _INTEGERS:
            return int(text)
        if local in _SCALARS:
            return _SCALARS[local](text)
        raise ValueError(f"unsupported type {declared}")
    if namespace in NAMESPACES and local == "Array":
        return [_read_value(child) for child in node if _local(child.tag) == "element"]
    raise ValueError(f"unsupported type {declared}")


def parse_configuration(body: bytes) -> dict[str, Any]:
    """The key/value items of a ``configuration`` document in any of the three namespaces.

    Raises ``DocumentError`` for a body that is not such a document, ``BadValues`` for
    values that cannot be read as their declared type.
    """
    try:
        root = etree.fromstring(body, _PARSER)
    except etree.XMLSyntaxError as exc:
        raise DocumentError(f"the body is not well-formed XML: {exc}") from None
    tag = etree.QName(root)
    if tag.localname != "configuration" or tag.namespace not in NAMESPACES:
        raise DocumentError(f"expected a WS-BD configuration element, got {root.tag}")
    values: dict[str, Any] = {}
    bad: list[str] = []
    for item in root:
        children = {_local(child.tag): child for child in item}
        if _local(item.tag) != "item" or set(children) != {"key", "value"}:
            raise DocumentError("each configuration item needs exactly one key and one value")
        key = (children["key"].text or "").strip()
        if key in values or key in bad:
            raise DocumentError(f"key {key!r} appears twice")
        try:
            values[key] = _read_value(children["value"])
        except (ValueError, KeyError):
            bad.append(key)
    if bad:
        raise BadValues(bad)
    return values
