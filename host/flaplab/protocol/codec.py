"""The base of the message classes, their payload codec, and the wire enums' base.

Every message of messages.toml is a frozen dataclass in the generated flaplab.protocol.messages
(HELLO -> Hello, LOAD_TRAJECTORY -> LoadTrajectory) with the fields in wire order and class
attributes TYPE (wire id), NAME, SENDER ("device" | "host"); bind_messages adds REPLY (the reply
class or None), SPEC (its schema.Message) and the layout.
Values are checked and normalised when the object is made, so a message that exists encodes:
ints must fit their type, f32 values are rounded to float32 (the object holds exactly what goes
on the wire; NaN and inf are allowed: refusing them is the device's job), arrays are tuples of
exactly their length, a bytes tail is bytes of at most max_len, and enum fields become the
WireEnum member when the value has a name (else they stay a plain int).
"""

from __future__ import annotations

import dataclasses
import enum
import math
import struct
from typing import Any, ClassVar

from .errors import EncodeError
from .schema import Message as MessageSpec
from .schema import Schema, SchemaError

_FMT = {
    "u8": "B",
    "i8": "b",
    "u16": "H",
    "i16": "h",
    "u32": "I",
    "i32": "i",
    "i64": "q",
    "f32": "f",
}
_RANGE = {
    "u8": (0, 0xFF),
    "i8": (-0x80, 0x7F),
    "u16": (0, 0xFFFF),
    "i16": (-0x8000, 0x7FFF),
    "u32": (0, 0xFFFFFFFF),
    "i32": (-0x80000000, 0x7FFFFFFF),
    "i64": (-(1 << 63), (1 << 63) - 1),
}
_F32 = struct.Struct("<f")
_SCALAR, _ARRAY, _BYTES = 0, 1, 2  # field kinds of a message's decode plan
F32_MAX = 3.4028234663852886e38


def to_f32(x: float) -> float:
    """x rounded to the nearest float32 (EncodeError if finite but beyond the float32 range)."""
    try:
        return _F32.unpack(_F32.pack(x))[0]
    except (OverflowError, struct.error):
        raise EncodeError(f"{x!r} does not fit a float32") from None


class Message:
    """Base of all message classes (see the module docstring)."""

    TYPE: ClassVar[int]
    NAME: ClassVar[str]
    SENDER: ClassVar[str]
    REPLY: ClassVar[type[Message] | None]
    SPEC: ClassVar[MessageSpec]
    _struct: ClassVar[struct.Struct]
    _enums: ClassVar[dict[str, type[WireEnum]]]
    _plan: ClassVar[tuple[tuple[str, int, int, type[WireEnum] | None], ...]]
    # the field names when every field is a plain scalar (no array, bytes tail or enum): such a
    # message decodes by handing struct.unpack's values to _from_values
    _scalar_names: ClassVar[tuple[str, ...] | None]
    # such a message's object from its unpacked values, in field order, unchecked (they come from
    # struct.unpack of the layout); None for the other messages
    _from_values: ClassVar[Any]
    _min_bytes: ClassVar[int]  # the payload lengths of the layout (SPEC.length_ok)
    _max_bytes: ClassVar[int]

    def __post_init__(self) -> None:
        for f in self.SPEC.fields:
            v = getattr(self, f.name)
            object.__setattr__(self, f.name, _check(self.NAME, f, v, self._enums.get(f.name)))

    def payload(self) -> bytes:
        """The payload bytes (fields in wire order, little-endian)."""
        names = self._scalar_names
        if names is not None:  # plain scalars: already checked ints and float32 values
            d = self.__dict__
            return self._struct.pack(*[d[n] for n in names])
        spec = self.SPEC
        values: list[Any] = []
        tail = b""
        for f in spec.fields:
            v = getattr(self, f.name)
            if f.is_bytes:
                tail = v
            elif f.is_array:
                values.extend(v)
            else:
                values.append(int(v) if f.scalar != "f32" else v)
        return self._struct.pack(*values) + tail

    @classmethod
    def from_payload(cls, payload: bytes) -> Message:
        """Decode a payload of exactly this message's layout (EncodeError on a bad length;
        flaplab.protocol.decode_message is the receiver-side entry point). The values come from
        struct.unpack of the layout, so they are in range by construction: the object is filled
        directly, without the checks of __post_init__ (enum fields still become members)."""
        n = len(payload)
        if not cls._min_bytes <= n <= cls._max_bytes:
            spec = cls.SPEC
            raise EncodeError(
                f"{cls.NAME}: payload of {n} bytes, layout needs "
                f"{spec.fixed_bytes}" + (f"..{spec.max_bytes}" if spec.tail else "")
            )
        flat = cls._struct.unpack_from(payload)
        if cls._scalar_names is not None:
            return cls._from_values(flat)
        spec = cls.SPEC
        obj = object.__new__(cls)
        d = obj.__dict__
        i = 0
        for name, kind, count, enum_cls in cls._plan:
            if kind == _SCALAR:
                v = flat[i]
                i += 1
                if enum_cls is not None:
                    try:
                        v = enum_cls(v)
                    except ValueError:
                        pass
            elif kind == _ARRAY:
                v = flat[i : i + count]
                i += count
            else:
                v = bytes(payload[spec.fixed_bytes :])
            d[name] = v
        return obj

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in self.SPEC.fields}


def _check(msg: str, f, v, enum_cls):
    where = f"{msg}.{f.name}"
    if f.is_bytes:
        if isinstance(v, str):
            v = v.encode("utf-8")
        try:
            v = bytes(v)
        except TypeError:
            raise EncodeError(f"{where}: expected bytes, got {type(v).__name__}") from None
        if len(v) > f.count:
            raise EncodeError(f"{where}: {len(v)} bytes > max_len {f.count}")
        return v
    if f.is_array:
        try:
            items = [float(x) for x in v]
        except (TypeError, ValueError):
            raise EncodeError(f"{where}: expected {f.count} numbers") from None
        if len(items) != f.count:
            raise EncodeError(f"{where}: expected {f.count} values, got {len(items)}")
        try:
            return tuple(to_f32(x) for x in items)
        except EncodeError as exc:
            raise EncodeError(f"{where}: {exc}") from None
    if f.scalar == "f32":
        if isinstance(v, bool) or not isinstance(v, (int, float)) and not hasattr(v, "__float__"):
            raise EncodeError(f"{where}: expected a number, got {v!r}")
        try:
            return to_f32(float(v))
        except EncodeError as exc:
            raise EncodeError(f"{where}: {exc}") from None
    if isinstance(v, float) or isinstance(v, bool) or not hasattr(v, "__index__"):
        raise EncodeError(f"{where}: expected an integer, got {v!r}")
    v = int(v)
    lo, hi = _RANGE[f.scalar]
    if not lo <= v <= hi:
        raise EncodeError(f"{where}: {v} outside {f.scalar} range {lo}..{hi}")
    if enum_cls is not None:
        try:
            return enum_cls(v)
        except ValueError:
            return v
    return v


class WireEnum(enum.IntEnum):
    """An enum of the wire (flaplab.protocol.messages): compare members (`s is State.IDLE`);
    str() and format() give the member's name. A wire value with no name stays a plain int."""

    def __str__(self) -> str:
        return self.name

    def __format__(self, spec: str) -> str:
        return format(self.name, spec)


def bind_messages(schema: Schema, module: Any) -> None:
    """Bind the generated message classes of `module` (flaplab.protocol.messages) to their schema
    entries: SPEC, the struct layout, the enum of each enum field, REPLY. Raises SchemaError if
    the module no longer matches the schema (regenerate it: `make protocol-gen`)."""
    stale = "flaplab/protocol/messages.py does not match protocol/messages.toml"
    if module.SCHEMA_HASH != schema.hash:
        raise SchemaError(
            f"{stale} (schema hash 0x{module.SCHEMA_HASH:08X}, the schema's 0x{schema.hash:08X}): "
            "run `make protocol-gen`"
        )
    enums: dict[str, type[WireEnum]] = module.ENUM_CLASSES
    classes = {cls.NAME: cls for cls in module.MESSAGE_CLASSES}
    if set(classes) != set(schema.messages_by_name):
        raise SchemaError(f"{stale} (messages): run `make protocol-gen`")
    for spec in schema.messages:
        cls = classes[spec.name]
        names = [f.name for f in dataclasses.fields(cls)]
        if names != [f.name for f in spec.fields] or cls.TYPE != spec.id:
            raise SchemaError(f"{stale} ({spec.name}): run `make protocol-gen`")
        fmt = "<" + "".join(
            (f"{f.count}{_FMT[f.scalar]}" if f.is_array else _FMT[f.scalar])
            for f in spec.fields
            if not f.is_bytes
        )
        cls.SPEC = spec
        cls.REPLY = classes[spec.reply] if spec.reply else None
        cls._struct = struct.Struct(fmt)
        cls._enums = {f.name: enums[f.enum] for f in spec.fields if f.enum}
        cls._plan = tuple(
            (
                f.name,
                _BYTES if f.is_bytes else _ARRAY if f.is_array else _SCALAR,
                f.count,
                enums[f.enum] if f.enum else None,
            )
            for f in spec.fields
        )
        plain = all(kind == _SCALAR and e is None for _n, kind, _c, e in cls._plan)
        cls._scalar_names = tuple(f.name for f in spec.fields) if plain else None
        cls._from_values = _values_constructor(cls) if plain else None
        cls._min_bytes, cls._max_bytes = spec.fixed_bytes, spec.max_bytes


def _values_constructor(cls: type[Message], skip: int = 0) -> Any:
    """A function (values) -> cls object for a message of plain scalars: the values stored in its
    __dict__ in field order by one unpacking assignment, the way dataclasses makes its __init__
    (made from source, for the ~1 us a telemetry frame would spend in a loop over the fields:
    every received frame goes through it). skip: that many values before the fields are not the
    message's (flaplab.link unpacks a whole frame's header seq with its fields)."""
    names = cls._scalar_names
    assert names is not None and all(n.isidentifier() for n in names)  # schema field names
    if not names and not skip:
        return lambda values, new=object.__new__, cls=cls: new(cls)
    targets = ", ".join(["_"] * skip + [f"d[{n!r}]" for n in names])
    src = (
        "def from_values(values, new=object.__new__, cls=cls):\n"
        "    obj = new(cls)\n"
        "    d = obj.__dict__\n"
        f"    {targets}, = values\n"
        "    return obj\n"
    )
    ns: dict[str, Any] = {"cls": cls}
    exec(src, ns)  # noqa: S102 - source made above from the schema's identifiers only
    return ns["from_values"]


def is_finite_message(msg: Message) -> bool:
    """True if every float of msg is finite."""
    for f in msg.SPEC.fields:
        if f.scalar == "f32":
            v = getattr(msg, f.name)
            if not all(math.isfinite(x) for x in (v if f.is_array else (v,))):
                return False
    return True
