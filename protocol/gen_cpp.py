#!/usr/bin/env python3
"""Generate the C++ schema header of the firmware core from protocol/messages.toml.

    gen_cpp.py                 write firmware/lib/flaplab_core/src/protocol/protocol_schema.h
                               and firmware/lib/flaplab_core/src/config_fields.h
    gen_cpp.py --check         exit 1 (saying so) if a committed header is not current
    gen_cpp.py --stdout        print protocol_schema.h

The header holds PROTOCOL_VERSION, SCHEMA_HASH, MAX_PAYLOAD, the constants, one `enum class` per
enum, MsgType, and per message a struct (fields in wire order, units in their names) with
pack()/unpack() and for_each_field(). config_fields.h holds the device config ([[config]]):
the Config struct with its defaults, the wire converters, the range checks and the fixed-point
scales. The schema is read and hashed by flaplab.protocol.schema,
the same code the Python codec uses, so both sides agree on SCHEMA_HASH by construction.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
from schema_module import schema  # noqa: E402  (protocol/, beside this script)

Bound, ConfigField, Message, Schema = (
    schema.Bound,
    schema.ConfigField,
    schema.Message,
    schema.Schema,
)
load_schema = schema.load_schema

OUT = ROOT / "firmware/lib/flaplab_core/src/protocol/protocol_schema.h"
CONFIG_OUT = ROOT / "firmware/lib/flaplab_core/src/config_fields.h"
CTYPE = {
    "u8": "uint8_t",
    "i8": "int8_t",
    "u16": "uint16_t",
    "i16": "int16_t",
    "u32": "uint32_t",
    "i32": "int32_t",
    "i64": "int64_t",
    "f32": "float",
}


def camel(name: str) -> str:
    return "".join(p.capitalize() for p in name.lower().split("_"))


def field_ctype(f, schema: Schema) -> str:
    return camel(f.enum) if f.enum else CTYPE[f.scalar]


def _pack(m: Message, schema: Schema) -> list[str]:
    s = camel(m.name)
    tail = m.tail
    need = f"{m.fixed_bytes}u + m.{tail.name}_len" if tail else f"{m.fixed_bytes}u"
    lines = [f"inline bool pack(const {s}& m, uint8_t* out, size_t cap, size_t& len) {{"]
    if not m.fields:
        lines += ["  (void)m;", "  (void)out;", "  (void)cap;", "  len = 0;", "  return true;", "}"]
        return lines
    if tail:
        lines.append(f"  if (m.{tail.name}_len > {tail.count}u) return false;")
    lines.append(f"  if (cap < {need}) return false;")
    for f, off in m.offsets():
        if f.is_bytes:
            lines.append(
                f"  if (m.{f.name}_len > 0) memcpy(out + {off}, m.{f.name}, m.{f.name}_len);"
            )
            continue
        put = f"wire::put_{f.scalar}"
        if f.is_array:
            step = f.fixed_bytes // f.count
            lines.append(
                f"  for (size_t i = 0; i < {f.count}u; ++i) {put}(out + {off} + {step} * i, "
                f"m.{f.name}[i]);"
            )
        elif f.enum:
            lines.append(f"  {put}(out + {off}, static_cast<{CTYPE[f.scalar]}>(m.{f.name}));")
        else:
            lines.append(f"  {put}(out + {off}, m.{f.name});")
    lines += [f"  len = {need};", "  return true;", "}"]
    return lines


def _unpack(m: Message, schema: Schema) -> list[str]:
    s = camel(m.name)
    tail = m.tail
    lines = [f"inline bool unpack(const uint8_t* in, size_t len, {s}& m) {{"]
    if not m.fields:
        lines += ["  (void)in;", "  (void)m;", "  return len == 0;", "}"]
        return lines
    if tail:
        lines.append(f"  if (len < {m.fixed_bytes}u || len > {m.max_bytes}u) return false;")
    else:
        lines.append(f"  if (len != {m.fixed_bytes}u) return false;")
    for f, off in m.offsets():
        if f.is_bytes:
            lines.append(f"  m.{f.name}_len = static_cast<uint8_t>(len - {off}u);")
            lines.append(
                f"  if (m.{f.name}_len > 0) memcpy(m.{f.name}, in + {off}, m.{f.name}_len);"
            )
            continue
        get = f"wire::get_{f.scalar}"
        if f.is_array:
            step = f.fixed_bytes // f.count
            lines.append(
                f"  for (size_t i = 0; i < {f.count}u; ++i) m.{f.name}[i] = {get}(in + {off} + "
                f"{step} * i);"
            )
        elif f.enum:
            lines.append(f"  m.{f.name} = static_cast<{camel(f.enum)}>({get}(in + {off}));")
        else:
            lines.append(f"  m.{f.name} = {get}(in + {off});")
    lines += ["  return true;", "}"]
    return lines


def _visit(m: Message, const: str) -> list[str]:
    s = camel(m.name)
    lines = ["template <class F>", f"inline void for_each_field({const}{s}& m, F&& f) {{"]
    if not m.fields:
        lines += ["  (void)m;", "  (void)f;"]
    for fl in m.fields:
        if fl.is_bytes:
            lines.append(f'  f("{fl.name}", m.{fl.name}, m.{fl.name}_len);')
        else:
            lines.append(f'  f("{fl.name}", m.{fl.name});')
    lines.append("}")
    return lines


def generate(schema: Schema) -> str:
    o: list[str] = []
    w = o.append
    w("// GENERATED by protocol/gen_cpp.py from protocol/messages.toml. Do not edit: change the")
    w("// schema, run `make protocol-gen`, commit both. protocol/SPEC.md documents every message.")
    w("//")
    w(
        "// Per message M (e.g. LoadTrajectory): fields in wire order (units in the names; an "
        "enum field"
    )
    w(
        "// holds the raw wire value, named or not), M::TYPE, M::SENDER, M::FIXED_BYTES, "
        "M::MAX_BYTES, and"
    )
    w(
        "//   bool pack(const M&, uint8_t* out, size_t cap, size_t& len)   false: cap too small, "
        "or a"
    )
    w(
        "//                                                                bytes tail over its "
        "max_len"
    )
    w(
        "//   bool unpack(const uint8_t* in, size_t len, M&)               false (M unchanged): "
        "len does"
    )
    w("//                                                                not fit the layout")
    w(
        "//   for_each_field(M&, f)   calls f(name, field) per field, f(name, data, data_len) for "
        "a bytes"
    )
    w("//                           tail (tests, logging)")
    w("// A bytes tail is `uint8_t NAME[max_len]` plus `uint8_t NAME_len` (not on the wire).")
    w("#ifndef FLAPLAB_PROTOCOL_SCHEMA_H")
    w("#define FLAPLAB_PROTOCOL_SCHEMA_H")
    w("")
    w("#include <stddef.h>")
    w("#include <stdint.h>")
    w("#include <string.h>")
    w("")
    w('#include "wire.h"')
    w("")
    names = sorted(
        {k for e in schema.enums.values() for k, _ in e.members} | {m.name for m in schema.messages}
    )
    w("// An object-like macro with an enumerator's name would break the enums below.")
    for n in names:
        w(f"#ifdef {n}")
        w(
            f'#error "macro {n} collides with a flaplab protocol enumerator; #undef it before '
            'protocol_schema.h"'
        )
        w("#endif")
    w("")
    w("namespace flaplab::protocol {")
    w("")
    w(f"constexpr uint8_t PROTOCOL_VERSION = {schema.version};")
    w(
        f"constexpr uint32_t SCHEMA_HASH = 0x{schema.hash:08X}u;  // CRC-32 of the canonical "
        "schema (SPEC.md)"
    )
    w(f"constexpr size_t MAX_PAYLOAD = {schema.max_payload};  // payload bytes per frame")
    w("")
    for k, v in schema.constants.items():
        w(f"constexpr uint32_t {k} = {v}u;" if v >= 0 else f"constexpr int32_t {k} = {v};")
    w("")
    w("// Rules the device enforces (messages.toml [limits]; not on the wire).")
    for k, v in schema.limits.items():
        w(f"constexpr uint32_t {k} = {v}u;")
    w("")
    w("// What the device units are (messages.toml [units]; not on the wire).")
    for k, v in schema.units.items():
        w(f"constexpr float {k} = {v!r}f;")
    w("")
    w("// Which side sends a message.")
    w("enum class Sender : uint8_t { DEVICE = 0, HOST = 1 };")
    w("")
    w("enum class MsgType : uint8_t {")
    for m in schema.messages:
        w(f"  {m.name} = 0x{m.id:02X},")
    w("};")
    for e in schema.enums.values():
        w("")
        w(f"enum class {camel(e.name)} : uint8_t {{")
        for k, v in e.members:
            w(f"  {k} = {v},")
        w("};")
        w(f"inline const char* to_string({camel(e.name)} v) {{")
        w("  switch (v) {")
        for k, _ in e.members:
            w(f'    case {camel(e.name)}::{k}: return "{k}";')
        w("  }")
        w("  return nullptr;  // a value with no name")
        w("}")
    for sname, members in schema.state_sets.items():
        w("")
        w(f"// The {sname} states (messages.toml [state_sets]).")
        cond = " || ".join(f"s == State::{m}" for m in members)
        w(f"constexpr bool is_{sname}(State s) {{")
        w(f"  return {cond};")
        w("}")
    if "fault_bit" in schema.enums:
        w("")
        w("// Mask of a fault bit in the sticky fault word.")
        w("constexpr uint32_t fault_mask(FaultBit b) { return 1u << static_cast<uint8_t>(b); }")
    for m in schema.messages:
        s = camel(m.name)
        w("")
        w(
            f"// {m.name} (0x{m.id:02X}), sent by the {m.sender}"
            + (f", answered by {m.reply}" if m.reply else "")
            + f"; {m.fixed_bytes}"
            + (f"..{m.max_bytes}" if m.tail else "")
            + " payload bytes."
        )
        for line in m.doc.strip().splitlines():
            w(f"// {line.strip()}" if line.strip() else "//")
        w(f"struct {s} {{")
        w(f"  static constexpr MsgType TYPE = MsgType::{m.name};")
        w(f"  static constexpr Sender SENDER = Sender::{m.sender.upper()};")
        w(f"  static constexpr size_t FIXED_BYTES = {m.fixed_bytes};")
        w(f"  static constexpr size_t MAX_BYTES = {m.max_bytes};")
        for f in m.fields:
            if f.scale:
                w(f"  static constexpr int32_t {f.name}_scale = {f.scale};  // wire value per unit")
        for f in m.fields:
            doc = f"  // {f.doc}" if f.doc else ""
            if f.is_bytes:
                w(f"  uint8_t {f.name}[{f.count}] = {{}};{doc}")
                w(f"  uint8_t {f.name}_len = 0;  // bytes used in {f.name} (0..{f.count})")
            elif f.is_array:
                w(f"  {field_ctype(f, schema)} {f.name}[{f.count}] = {{}};{doc}")
            elif f.enum:
                first = schema.enums[f.enum].members[0][0]
                w(f"  {camel(f.enum)} {f.name} = {camel(f.enum)}::{first};{doc}")
            else:
                w(f"  {field_ctype(f, schema)} {f.name} = 0;{doc}")
        w("};")
        o.extend(_pack(m, schema))
        o.extend(_unpack(m, schema))
        o.extend(_visit(m, ""))
        o.extend(_visit(m, "const "))
    w("")
    w("// The schema entry of a message type, for dispatch and length checks.")
    w("struct MessageInfo {")
    w("  MsgType type;")
    w("  Sender sender;")
    w("  uint8_t fixed_bytes;")
    w("  uint8_t max_bytes;")
    w("  const char* name;")
    w("};")
    w("")
    w(f"inline constexpr MessageInfo MESSAGES[{len(schema.messages)}] = {{")
    for m in schema.messages:
        w(
            f"    {{MsgType::{m.name}, Sender::{m.sender.upper()}, {m.fixed_bytes}, "
            f'{m.max_bytes}, "{m.name}"}},'
        )
    w("};")
    w("")
    w("// The entry of a wire type byte, or nullptr if no message has it.")
    w("inline const MessageInfo* find_message(uint8_t type) {")
    w("  for (const MessageInfo& m : MESSAGES)")
    w("    if (static_cast<uint8_t>(m.type) == type) return &m;")
    w("  return nullptr;")
    w("}")
    w("")
    w("}  // namespace flaplab::protocol")
    w("")
    w("// X-macro over every message, X(StructName, MSG_NAME), for dispatch tables and tests.")
    w("#define FLAPLAB_PROTOCOL_MESSAGES(X) \\")
    for i, m in enumerate(schema.messages):
        w(f"  X({camel(m.name)}, {m.name})" + (" \\" if i + 1 < len(schema.messages) else ""))
    w("")
    w("#endif  // FLAPLAB_PROTOCOL_SCHEMA_H")
    return "\n".join(o) + "\n"


# ---- the device config: config_fields.h ------------------------------------------------------


def _num(x: float, is_float: bool) -> str:
    """A C++ literal of x: a float literal, or an integer for an integer field."""
    if not is_float:
        return str(int(x))
    r = repr(float(x))
    return r + "f"


def _bound(b: Bound, is_float: bool) -> str:
    if b.ref is None:
        return _num(b.number, is_float)
    return f"b.{b.ref}" if b.factor == 1.0 else f"b.{b.ref} * {_num(b.factor, True)}"


def _fixed_text(c: ConfigField) -> str:
    per = {None: "value", "tick": "value / loop_rate_hz", "rate": "value * loop_rate_hz"}
    return f"ControlFx::{c.fixed_field} = round({per[c.fixed_per]} * {c.fixed_scale})"


def _range_check(c: ConfigField) -> str | None:
    """The C++ condition that c is acceptable (None: any value of its type)."""
    v = f"c.{c.name}"
    terms = [f"isfinite({v})"] if c.is_float else []
    unsigned = c.type.startswith("u")
    # an unsigned field's closed lower bound 0 is its type's (no always-true comparison)
    trivial_lo = c.lo is not None and unsigned and c.lo.ref is None and c.lo.number <= 0
    if c.lo is not None and not (trivial_lo and not c.lo.open):
        terms.append(f"{v} {'>' if c.lo.open else '>='} {_bound(c.lo, c.is_float)}")
    if c.hi is not None:
        terms.append(f"{v} {'<' if c.hi.open else '<='} {_bound(c.hi, c.is_float)}")
    if c.rate_product_max is not None:
        terms.append(f"{v} * b.loop_rate_hz <= {_num(c.rate_product_max, True)}")
    return " && ".join(terms) if terms else None


def generate_config(schema: Schema) -> str:
    cfg = schema.config
    setc = schema.messages_by_name["SET_CONFIG"]
    o: list[str] = []
    w = o.append
    w("// GENERATED by protocol/gen_cpp.py from protocol/messages.toml ([[config]]). Do not edit:")
    w("// change the schema, run `make protocol-gen`, commit both.")
    w("//")
    w("// The device config (SET_CONFIG / CONFIG) declared once: the struct with its boot")
    w("// defaults, the wire converters, the range checks (SPEC.md 6.2) and the fixed-point scales")
    w("// of the tick's form (config.h ControlFx, made by make_control_fx).")
    w("#ifndef FLAPLAB_CONFIG_FIELDS_H")
    w("#define FLAPLAB_CONFIG_FIELDS_H")
    w("")
    w("#include <math.h>")
    w("#include <stdint.h>")
    w("")
    w('#include "board_limits.h"')
    w('#include "protocol/protocol_schema.h"')
    w("")
    w("namespace flaplab {")
    w("")
    w("// Field order = wire order = the BAD_VALUE detail_index; the boot defaults (why these")
    w("// gains: the comment of [[config]] in messages.toml). Per field: unit, range, meaning.")
    w("struct Config {")
    for c in cfg:
        w(f"  // {c.unit or 'no unit'}, {c.range or 'any value'}: {c.doc}")
        w(f"  {CTYPE[c.type]} {c.name} = {_num(c.default, c.is_float)};")
    w("};")
    w("")
    w(f"constexpr int kConfigFields = {len(cfg)};")
    conf = schema.messages_by_name["CONFIG"]
    own = sum(f.fixed_bytes for f in conf.fields) - setc.fixed_bytes  # re_seq, flags
    w(
        f"static_assert(protocol::SetConfig::FIXED_BYTES == {setc.fixed_bytes}u && "
        f"protocol::Config::FIXED_BYTES == {setc.fixed_bytes + own}u,"
    )
    w('              "SET_CONFIG and CONFIG carry exactly the config fields");')
    w("")
    w("// Fixed-point scale of a field's ControlFx form.")
    w("namespace config_scale {")
    for c in cfg:
        if c.fixed_field:
            w(f"// {_fixed_text(c)}")
            w(f"constexpr float {c.name} = {float(c.fixed_scale)!r}f;")
    w("}  // namespace config_scale")
    w("")
    w("// Every bound that fixes a fixed-point value keeps it within int32.")
    for c in cfg:
        if not c.fixed_field:
            continue
        if c.fixed_per is None and c.hi is not None and c.hi.ref is None:
            top = max(abs(c.hi.number), abs(c.lo.number) if c.lo and c.lo.ref is None else 0.0)
            w(f"static_assert({_num(top, True)} * config_scale::{c.name} < 2147483648.0f,")
            w(f'              "{c.name}: its range must fit ControlFx::{c.fixed_field}");')
        if c.fixed_per == "rate" and c.rate_product_max is not None:
            top = _num(c.rate_product_max, True)
            w(f"static_assert({top} * config_scale::{c.name} < 2147483648.0f,")
            why = f"value * loop_rate_hz must fit ControlFx::{c.fixed_field}"
            w(f'              "{c.name}: {why}");')
    w("")
    w("inline Config config_from_wire(const protocol::SetConfig& m) {")
    w("  Config c;")
    for c in cfg:
        w(f"  c.{c.name} = m.{c.name};")
    w("  return c;")
    w("}")
    w("")
    w("inline protocol::SetConfig config_to_set_config(const Config& c) {")
    w("  protocol::SetConfig m;")
    for c in cfg:
        w(f"  m.{c.name} = c.{c.name};")
    w("  return m;")
    w("}")
    w("")
    w("inline protocol::Config config_to_wire(const Config& c, uint16_t re_seq) {")
    w("  protocol::Config m;")
    w("  m.re_seq = re_seq;")
    for c in cfg:
        w(f"  m.{c.name} = c.{c.name};")
    w("  return m;")
    w("}")
    w("")
    w("// -1 if every field is in its range (and finite), else the index of the first that is not.")
    w("inline int config_invalid_field(const Config& c, const BoardLimits& b) {")
    uses_b = False
    for c in cfg:
        cond = _range_check(c)
        if cond is None:
            continue
        uses_b = uses_b or "b." in cond
        line = f"  if (!({cond})) return {c.index};"
        if len(line) > 100:
            terms = cond.split(" && ")
            w(f"  if (!({terms[0]} &&")
            for t in terms[1:-1]:
                w(f"        {t} &&")
            w(f"        {terms[-1]}))")
            w(f"    return {c.index};")
        else:
            w(line)
    if not uses_b:
        w("  (void)b;")
    w("  return -1;")
    w("}")
    w("")
    w("// Field `index` of c as a float (the BAD_VALUE detail_value); 0 for no such field.")
    w("inline float config_field_value(const Config& c, int index) {")
    w("  switch (index) {")
    for c in cfg:
        val = f"c.{c.name}" if c.is_float else f"static_cast<float>(c.{c.name})"
        w(f"    case {c.index}: return {val};")
    w("    default: return 0.0f;")
    w("  }")
    w("}")
    w("")
    w("}  // namespace flaplab")
    w("")
    w("#endif  // FLAPLAB_CONFIG_FIELDS_H")
    return "\n".join(o) + "\n"


def outputs(schema: Schema) -> dict[Path, str]:
    """Every generated file and its text."""
    return {OUT: generate(schema), CONFIG_OUT: generate_config(schema)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="fail if the header is not current")
    ap.add_argument("--stdout", action="store_true", help="print instead of writing")
    ap.add_argument("--schema", default=None, help="messages.toml (default: the checkout's)")
    args = ap.parse_args(argv)
    files = outputs(load_schema(args.schema))
    if args.stdout:
        sys.stdout.write(files[OUT])
        return 0
    if args.check:
        stale = [p for p, t in files.items() if (p.read_text("utf-8") if p.exists() else "") != t]
        for p in stale:
            print(
                f"{p.relative_to(ROOT)} is stale: run `make protocol-gen` (protocol/gen_cpp.py)",
                file=sys.stderr,
            )
        return 1 if stale else 0
    for p, text in files.items():
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
