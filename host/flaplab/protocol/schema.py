"""The protocol schema: protocol/messages.toml loaded, checked and hashed.

Standard library only, so protocol/gen_cpp.py uses this very module (one implementation of the
schema hash). Everything here is data; the codec is in flaplab.protocol.codec.

    schema = load_schema()                  # protocol/messages.toml of the checkout
    schema.messages_by_name["HELLO"].fixed_bytes
    schema.hash                             # SCHEMA_HASH, u32 (see SPEC.md "Schema hash")

Schema hash: CRC-32/ISO-HDLC of the canonical text (`canonical_text`), UTF-8. The canonical text
lists, one item per line and in file order, the protocol section, the constants, every enum
member and every message with its id, sender, reply and fields (name:type[:enum][:max_len]).
Comments, docs and formatting do not change it; any change on the wire does. Not on the wire and
not in the hash: the device config's units, ranges and defaults ([[config]]), the [limits] rules,
the [units], the [state_sets] and the fields' `scale` (which the _qN in a field's name fixes); a
message that takes its fields from the config (`then = "config"`) hashes as if it listed them.
"""

from __future__ import annotations

import re
import tomllib
import zlib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

from ..errors import FlaplabError
from ..paths import checkout_root

SCALAR_BYTES = {"u8": 1, "i8": 1, "u16": 2, "i16": 2, "u32": 4, "i32": 4, "i64": 8, "f32": 4}
HEADER_BYTES = 4  # u8 version, u8 type, u16 seq
CRC_BYTES = 4

_ARRAY = re.compile(r"^([a-z0-9]+)\[(\d+)\]$")
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class SchemaError(FlaplabError):
    """protocol/messages.toml is malformed or inconsistent."""


@dataclass(frozen=True)
class Field:
    name: str
    type: str  # as written: "u8", "f32[17]", "bytes"
    scalar: str  # element type: "u8".."f32", or "bytes"
    count: int  # array length (1 for a scalar); max_len for bytes
    enum: str | None = None
    doc: str = ""
    scale: int | None = None  # wire value per unit (fixed point); *_q8 = 256, *_q16 = 65536

    # Derived layout facts are cached: the codec asks for them on every frame.
    @cached_property
    def is_bytes(self) -> bool:
        return self.scalar == "bytes"

    @cached_property
    def is_array(self) -> bool:
        return not self.is_bytes and self.type.endswith("]")

    @cached_property
    def fixed_bytes(self) -> int:
        return 0 if self.is_bytes else SCALAR_BYTES[self.scalar] * self.count


@dataclass(frozen=True)
class Message:
    name: str
    id: int
    sender: str  # "device" or "host" (the toml's `dir`)
    reply: str | None
    fields: tuple[Field, ...]
    doc: str = ""

    @cached_property
    def fixed_bytes(self) -> int:
        return sum(f.fixed_bytes for f in self.fields)

    @cached_property
    def tail(self) -> Field | None:
        return self.fields[-1] if self.fields and self.fields[-1].is_bytes else None

    @cached_property
    def max_bytes(self) -> int:
        t = self.tail
        return self.fixed_bytes + (t.count if t else 0)

    def length_ok(self, n: int) -> bool:
        return self.fixed_bytes <= n <= self.max_bytes

    def offsets(self) -> list[tuple[Field, int]]:
        out, off = [], 0
        for f in self.fields:
            out.append((f, off))
            off += f.fixed_bytes
        return out


@dataclass(frozen=True)
class Enum:
    name: str
    members: tuple[tuple[str, int], ...]
    doc: str = ""


@dataclass(frozen=True)
class Bound:
    """One end of a config range: `number`, or the HELLO field `ref` times `factor`."""

    number: float | None
    ref: str | None
    factor: float
    open: bool  # the bound itself is outside the range

    def text(self) -> str:
        if self.ref is None:
            return f"{self.number:g}"
        return self.ref if self.factor == 1.0 else f"{self.ref} * {self.factor:g}"


@dataclass(frozen=True)
class ConfigField:
    """A device config field ([[config]] in messages.toml; see the comment there)."""

    index: int  # wire order = the BAD_VALUE detail_index
    name: str
    type: str  # a scalar type
    unit: str
    default: float | int
    range: str  # as written, "" = any value of the type
    lo: Bound | None
    hi: Bound | None
    rate_product_max: float | None
    fixed_field: str | None  # the ControlFx member of its fixed-point form
    fixed_scale: int | None
    fixed_per: str | None  # None, "tick" (value / rate) or "rate" (value * rate)
    host: str | None  # "action": set from the action space
    doc: str

    @property
    def is_float(self) -> bool:
        return self.type == "f32"


@dataclass(frozen=True)
class Schema:
    version: int
    max_payload: int
    protocol: dict
    constants: dict[str, int]
    enums: dict[str, Enum]
    messages: tuple[Message, ...]
    hash: int = 0
    messages_by_name: dict[str, Message] = field(default_factory=dict)
    messages_by_id: dict[int, Message] = field(default_factory=dict)
    config: tuple[ConfigField, ...] = ()
    limits: dict[str, int] = field(default_factory=dict)  # [limits]: rules, not hashed
    state_sets: dict[str, tuple[str, ...]] = field(default_factory=dict)  # [state_sets]
    units: dict[str, float] = field(default_factory=dict)  # [units]: not hashed


def default_path() -> Path:
    """The checkout's protocol/messages.toml, or the copy an installed flaplab carries (the
    package build puts it beside this module)."""
    root = checkout_root()
    if root is not None:
        return root / "protocol" / "messages.toml"
    return Path(__file__).resolve().parent / "messages.toml"


def _parse_field(msg: str, raw: dict, constants: dict[str, int]) -> Field:
    """One message field; an array length or a max_len may name a constant (resolved here, so
    the field, and the hash, are as if the number were written)."""
    name, typ = raw.get("name"), raw.get("type")
    if not isinstance(name, str) or not _NAME.match(name) or not isinstance(typ, str):
        raise SchemaError(f"message {msg}: field {raw!r} needs a name and a type")
    m = re.match(r"^([a-z0-9]+)\[([A-Z_][A-Z0-9_]*)\]$", typ)
    if m:
        if m.group(2) not in constants:
            raise SchemaError(f"message {msg}: field {name} names unknown constant {m.group(2)}")
        typ = f"{m.group(1)}[{constants[m.group(2)]}]"
    if typ == "bytes":
        max_len = raw.get("max_len")
        if isinstance(max_len, str):
            if max_len not in constants:
                raise SchemaError(f"message {msg}: field {name} names unknown constant {max_len}")
            max_len = constants[max_len]
        if not isinstance(max_len, int) or not 0 < max_len <= 255:
            raise SchemaError(f"message {msg}: bytes field {name} needs max_len 1..255")
        return Field(name, typ, "bytes", max_len, raw.get("enum"), raw.get("doc", ""))
    m = _ARRAY.match(typ)
    scalar, count = (m.group(1), int(m.group(2))) if m else (typ, 1)
    if scalar not in SCALAR_BYTES or count < 1:
        raise SchemaError(f"message {msg}: field {name} has unknown type {typ!r}")
    scale = raw.get("scale")
    q = re.search(r"_q(\d+)$", name)
    want = 1 << int(q.group(1)) if q else None
    if scale != want:
        raise SchemaError(
            f"message {msg}: field {name} needs scale {want} (its name's fixed point)"
            if want
            else f"message {msg}: field {name} has a scale but no _qN in its name"
        )
    return Field(name, typ, scalar, count, raw.get("enum"), raw.get("doc", ""), scale)


_RANGE_TEXT = re.compile(r"^([\[(])\s*([^,]+?)\s*,\s*([^,]+?)\s*([\])])$")
_BOUND_REF = re.compile(r"^([a-z_][a-z0-9_]*)(?:\s*\*\s*(\S+))?$")
_CONFIG_KEYS = {"name", "type", "unit", "default", "range", "rate_product_max", "fixed", "host"}
_CONFIG_KEYS |= {"doc"}


def _parse_bound(where: str, text: str, is_open: bool, refs: set[str]) -> Bound:
    try:
        return Bound(float(text), None, 1.0, is_open)
    except ValueError:
        pass
    m = _BOUND_REF.match(text)
    if not m or m.group(1) not in refs:
        raise SchemaError(f"{where}: range bound {text!r} is not a number or a HELLO f32 field")
    try:
        factor = float(m.group(2)) if m.group(2) else 1.0
    except ValueError:
        raise SchemaError(f"{where}: range bound {text!r} has a bad factor") from None
    return Bound(None, m.group(1), factor, is_open)


def _parse_config(origin: str, raws: list, refs: set[str]) -> tuple[ConfigField, ...]:
    """The [[config]] tables, checked; refs: the HELLO f32 fields a bound may name."""
    out = []
    for i, raw in enumerate(raws):
        name = raw.get("name")
        where = f"{origin}: config field {name!r}"
        if not isinstance(name, str) or not _NAME.match(name):
            raise SchemaError(f"{origin}: config field #{i} needs a name")
        unknown = set(raw) - _CONFIG_KEYS
        if unknown:
            raise SchemaError(f"{where}: unknown keys {sorted(unknown)}")
        typ = raw.get("type")
        if typ not in SCALAR_BYTES or typ == "i64":
            raise SchemaError(f"{where}: type must be a scalar of at most 32 bits, got {typ!r}")
        default = raw.get("default")
        if isinstance(default, bool) or not isinstance(default, (int, float)):
            raise SchemaError(f"{where}: needs a numeric default")
        if typ != "f32" and not isinstance(default, int):
            raise SchemaError(f"{where}: an integer field needs an integer default")
        text = raw.get("range", "")
        lo = hi = None
        if text:
            m = _RANGE_TEXT.match(text)
            if not m:
                raise SchemaError(f"{where}: range {text!r} is not like '[0, 10]' or '(0, x]'")
            lo = _parse_bound(where, m.group(2), m.group(1) == "(", refs)
            hi = _parse_bound(where, m.group(3), m.group(4) == ")", refs)
        rpm = raw.get("rate_product_max")
        if rpm is not None and (isinstance(rpm, bool) or not isinstance(rpm, (int, float))):
            raise SchemaError(f"{where}: rate_product_max must be a number")
        fixed = raw.get("fixed")
        f_field = f_scale = f_per = None
        if fixed is not None:
            f_field, f_scale, f_per = fixed.get("field"), fixed.get("scale"), fixed.get("per")
            if not isinstance(f_field, str) or not isinstance(f_scale, int) or f_scale < 1:
                raise SchemaError(f"{where}: fixed needs a field name and an integer scale")
            if f_per not in (None, "tick", "rate"):
                raise SchemaError(f"{where}: fixed.per must be 'tick' or 'rate'")
        host = raw.get("host")
        if host not in (None, "action"):
            raise SchemaError(f"{where}: host must be 'action' when given")
        out.append(
            ConfigField(
                i,
                name,
                typ,
                str(raw.get("unit", "")),
                default,
                text,
                lo,
                hi,
                None if rpm is None else float(rpm),
                f_field,
                f_scale,
                f_per,
                host,
                str(raw.get("doc", "")),
            )
        )
    if len({c.name for c in out}) != len(out):
        raise SchemaError(f"{origin}: config field names must be unique")
    return tuple(out)


def canonical_text(schema: Schema) -> str:
    """The text the schema hash is computed over (see the module docstring)."""
    lines = ["flaplab-protocol"]
    for key in ("version", "crc", "framing", "header", "max_payload"):
        lines.append(f"protocol {key}={schema.protocol.get(key)}")
    for name, value in schema.constants.items():
        lines.append(f"const {name}={value}")
    for enum in schema.enums.values():
        for member, value in enum.members:
            lines.append(f"enum {enum.name} {member}={value}")
    for m in schema.messages:
        parts = [f"msg 0x{m.id:02X} {m.name} {m.sender} reply={m.reply or '-'}"]
        for f in m.fields:
            spec = f"{f.name}:{f.type}"
            if f.enum:
                spec += f":enum={f.enum}"
            if f.is_bytes:
                spec += f":max_len={f.count}"
            parts.append(spec)
        lines.append(" ".join(parts))
    return "\n".join(lines) + "\n"


def schema_hash(schema: Schema) -> int:
    return zlib.crc32(canonical_text(schema).encode("utf-8")) & 0xFFFFFFFF


def parse_schema(text: str, origin: str = "messages.toml") -> Schema:
    """Parse and check schema text; raises SchemaError naming the first problem."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SchemaError(f"{origin}: not valid TOML: {exc}") from exc
    proto = data.get("protocol", {})
    version, max_payload = proto.get("version"), proto.get("max_payload")
    if not isinstance(version, int) or not 0 < version < 256:
        raise SchemaError(f"{origin}: [protocol] version must be 1..255")
    if not isinstance(max_payload, int) or not 0 < max_payload <= 250:
        raise SchemaError(f"{origin}: [protocol] max_payload must be 1..250")
    constants = dict(data.get("constants", {}))
    for k, v in constants.items():
        if not _NAME.match(k) or not isinstance(v, int) or isinstance(v, bool):
            raise SchemaError(f"{origin}: constant {k} must be an integer")
    limits = dict(data.get("limits", {}))
    for k, v in limits.items():
        if not _NAME.match(k) or not isinstance(v, int) or isinstance(v, bool) or k in constants:
            raise SchemaError(f"{origin}: limit {k} must be an integer not named like a constant")
    units = dict(data.get("units", {}))
    for k, v in units.items():
        if not _NAME.match(k) or isinstance(v, bool) or not isinstance(v, (int, float)):
            raise SchemaError(f"{origin}: unit {k} must be a number")
    units = {k: float(v) for k, v in units.items()}
    enums: dict[str, Enum] = {}
    for ename, members in data.get("enums", {}).items():
        items = tuple((k, v) for k, v in members.items())
        if not items or any(not isinstance(v, int) or not 0 <= v < 256 for _, v in items):
            raise SchemaError(f"{origin}: enum {ename} members must be integers 0..255")
        if len({v for _, v in items}) != len(items):
            raise SchemaError(f"{origin}: enum {ename} has duplicate values")
        enums[ename] = Enum(ename, items)
    states = {k for k, _ in enums["state"].members} if "state" in enums else set()
    state_sets = {}
    for sname, members in data.get("state_sets", {}).items():
        if not _NAME.match(sname) or not isinstance(members, list) or not members:
            raise SchemaError(f"{origin}: state set {sname} must be a list of states")
        bad = [m for m in members if m not in states]
        if bad:
            raise SchemaError(f"{origin}: state set {sname} names unknown states {bad}")
        state_sets[sname] = tuple(members)
    hello: dict = next((m for m in data.get("message", []) if m.get("name") == "HELLO"), {})
    refs = {f.get("name") for f in hello.get("fields", []) if f.get("type") == "f32"}
    config = _parse_config(origin, data.get("config", []), refs)
    config_wire = tuple(Field(c.name, c.type, c.type, 1, None, c.doc) for c in config)
    messages = []
    for raw in data.get("message", []):
        name, mid, sender = raw.get("name"), raw.get("id"), raw.get("dir")
        if not isinstance(name, str) or not re.match(r"^[A-Z][A-Z0-9_]*$", name):
            raise SchemaError(f"{origin}: message name {name!r} must be UPPER_SNAKE")
        if not isinstance(mid, int) or not 0 < mid < 256:
            raise SchemaError(f"{origin}: message {name} id must be 1..255")
        if sender not in ("device", "host"):
            raise SchemaError(f"{origin}: message {name} dir must be 'device' or 'host'")
        fields = tuple(_parse_field(name, f, constants) for f in raw.get("fields", []))
        then = raw.get("then")
        if then == "config":
            fields += config_wire
        elif then is not None:
            raise SchemaError(f"{origin}: message {name}: then must be 'config'")
        for i, f in enumerate(fields):
            if f.is_bytes and i != len(fields) - 1:
                raise SchemaError(f"{origin}: message {name}: bytes field {f.name} must be last")
            if f.enum and f.enum not in enums:
                raise SchemaError(
                    f"{origin}: message {name}: field {f.name} names unknown enum {f.enum}"
                )
            if f.name == "re_seq" and f.type != "u16":
                raise SchemaError(f"{origin}: message {name}: re_seq must be u16")
        if len({f.name for f in fields}) != len(fields):
            raise SchemaError(f"{origin}: message {name} has duplicate field names")
        msg = Message(name, mid, sender, raw.get("reply"), fields, raw.get("doc", ""))
        if msg.max_bytes > max_payload:
            raise SchemaError(
                f"{origin}: message {name} can be {msg.max_bytes} bytes > max_payload {max_payload}"
            )
        messages.append(msg)
    by_name = {m.name: m for m in messages}
    by_id = {m.id: m for m in messages}
    if len(by_name) != len(messages) or len(by_id) != len(messages):
        raise SchemaError(f"{origin}: message names and ids must be unique")
    for m in messages:
        if m.reply is not None and (m.reply not in by_name or by_name[m.reply].sender != "device"):
            raise SchemaError(
                f"{origin}: message {m.name} reply {m.reply!r} is not a device message"
            )
    schema = Schema(
        version,
        max_payload,
        dict(proto),
        constants,
        enums,
        tuple(messages),
        0,
        by_name,
        by_id,
        config,
        limits,
        state_sets,
        units,
    )
    object.__setattr__(schema, "hash", schema_hash(schema))
    return schema


def load_schema(path: Path | str | None = None) -> Schema:
    """Load protocol/messages.toml (default: `default_path()`)."""
    p = Path(path) if path is not None else default_path()
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise SchemaError(f"cannot read the protocol schema {p}: {exc}") from exc
    return parse_schema(text, str(p))
