"""The protocol schema: protocol/messages.toml loaded, checked and hashed.

Standard library only, so protocol/gen_cpp.py uses this very module (one implementation of the
schema hash). Everything here is data; the codec is in flaplab.protocol.codec.

    schema = load_schema()                  # protocol/messages.toml of the checkout
    schema.messages_by_name["HELLO"].fixed_bytes
    schema.hash                             # SCHEMA_HASH, u32 (see SPEC.md "Schema hash")

Schema hash: CRC-32/ISO-HDLC of the canonical text (`canonical_text`), UTF-8. The canonical text
lists, one item per line and in file order, the protocol section, the constants, every enum
member and every message with its id, sender, reply and fields (name:type[:enum][:max_len]).
Comments, docs and formatting do not change it; any change on the wire does.
"""

from __future__ import annotations

import re
import tomllib
import zlib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

from ..errors import FlaplabError
from ..paths import repo_root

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


def default_path() -> Path:

    return repo_root() / "protocol" / "messages.toml"


def _parse_field(msg: str, raw: dict) -> Field:
    name, typ = raw.get("name"), raw.get("type")
    if not isinstance(name, str) or not _NAME.match(name) or not isinstance(typ, str):
        raise SchemaError(f"message {msg}: field {raw!r} needs a name and a type")
    if typ == "bytes":
        max_len = raw.get("max_len")
        if not isinstance(max_len, int) or not 0 < max_len <= 255:
            raise SchemaError(f"message {msg}: bytes field {name} needs max_len 1..255")
        return Field(name, typ, "bytes", max_len, raw.get("enum"), raw.get("doc", ""))
    m = _ARRAY.match(typ)
    scalar, count = (m.group(1), int(m.group(2))) if m else (typ, 1)
    if scalar not in SCALAR_BYTES or count < 1:
        raise SchemaError(f"message {msg}: field {name} has unknown type {typ!r}")
    return Field(name, typ, scalar, count, raw.get("enum"), raw.get("doc", ""))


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
    enums: dict[str, Enum] = {}
    for ename, members in data.get("enums", {}).items():
        items = tuple((k, v) for k, v in members.items())
        if not items or any(not isinstance(v, int) or not 0 <= v < 256 for _, v in items):
            raise SchemaError(f"{origin}: enum {ename} members must be integers 0..255")
        if len({v for _, v in items}) != len(items):
            raise SchemaError(f"{origin}: enum {ename} has duplicate values")
        enums[ename] = Enum(ename, items)
    messages = []
    for raw in data.get("message", []):
        name, mid, sender = raw.get("name"), raw.get("id"), raw.get("dir")
        if not isinstance(name, str) or not re.match(r"^[A-Z][A-Z0-9_]*$", name):
            raise SchemaError(f"{origin}: message name {name!r} must be UPPER_SNAKE")
        if not isinstance(mid, int) or not 0 < mid < 256:
            raise SchemaError(f"{origin}: message {name} id must be 1..255")
        if sender not in ("device", "host"):
            raise SchemaError(f"{origin}: message {name} dir must be 'device' or 'host'")
        fields = tuple(_parse_field(name, f) for f in raw.get("fields", []))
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
        version, max_payload, dict(proto), constants, enums, tuple(messages), 0, by_name, by_id
    )
    object.__setattr__(schema, "hash", schema_hash(schema))
    return schema


def load_schema(path: Path | str | None = None) -> Schema:
    """Load protocol/messages.toml (default: the checkout's, via flaplab.paths.repo_root())."""
    p = Path(path) if path is not None else default_path()
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise SchemaError(f"cannot read the protocol schema {p}: {exc}") from exc
    return parse_schema(text, str(p))
