"""Both codecs pass every golden vector of protocol/vectors/vectors.json byte for byte: the same
events, the same frames and fields (floats by their bits), and re-encoding a decoded message
gives back exactly the bytes on the wire."""

from __future__ import annotations

import json
import math
import struct
import subprocess
import sys

import pytest

from flaplab import protocol as P
from flaplab.paths import repo_root

ROOT = repo_root()


def f32_bits(x) -> str:
    if isinstance(x, str):
        return f"0x{int(x, 16):08x}"
    return "0x{:08x}".format(struct.unpack("<I", struct.pack("<f", x))[0])


def field_text(spec_field, value) -> str:
    """A field value in the driver's text form (see protocol/native/vector_driver.cpp)."""
    if spec_field.is_bytes:
        return value or "-"
    if spec_field.is_array:
        return ",".join(f32_bits(x) for x in value)
    if spec_field.scalar == "f32":
        return f32_bits(value)
    return str(int(value))


def json_value(spec_field, value):
    """A decoded Python field in the vectors' JSON form."""
    if spec_field.is_bytes:
        return value.hex()
    if spec_field.is_array:
        return [x if math.isfinite(x) else f32_bits(x) for x in value]
    if spec_field.scalar == "f32":
        return value if math.isfinite(value) else f32_bits(value)
    return int(value)


def same_fields(spec, got: dict, want: dict) -> bool:
    return all(field_text(f, got[f.name]) == field_text(f, want[f.name]) for f in spec.fields)


def test_vectors_are_current_with_the_schema():
    r = subprocess.run(
        [sys.executable, str(ROOT / "protocol/vectors/make_vectors.py"), "--check"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr


def test_vectors_pin_the_version_hash_and_crc_check(vectors):
    assert vectors["protocol_version"] == P.PROTOCOL_VERSION
    assert int(vectors["schema_hash"], 16) == P.SCHEMA_HASH
    assert P.crc32(vectors["crc_check"]["input_ascii"].encode()) == int(
        vectors["crc_check"]["crc32"], 16
    )


def test_the_vectors_cover_every_message_and_every_error(vectors):
    seen = {e.get("message") for v in vectors["vectors"] for e in v["events"]}
    assert set(P.MESSAGES) <= seen
    statuses = {e["status"] for v in vectors["vectors"] for e in v["events"]}
    checks = {e.get("check") for v in vectors["vectors"] for e in v["events"]}
    assert {s.name for s in P.FrameStatus if s is not P.FrameStatus.NEED_MORE} <= statuses
    assert {"OK", "BAD_VERSION", "UNKNOWN_TYPE", "BAD_LENGTH"} <= checks


def python_events(vector) -> list[dict]:
    stream = bytes.fromhex(vector["wire"])
    out = []
    dec = P.FrameDecoder()
    # byte-at-a-time and all-at-once must agree
    one_by_one = [e for i in range(len(stream)) for e in dec.feed(stream[i : i + 1])]
    events = P.FrameDecoder().feed(stream)
    assert [e.status for e in one_by_one] == [e.status for e in events]
    for ev in events:
        if ev.status is not P.FrameStatus.FRAME_READY:
            out.append({"status": ev.status.name})
            continue
        f = ev.frame
        code = P.check_message(f, vector["sender"])
        d = {
            "status": "FRAME_READY",
            "version": f.version,
            "type": f.type,
            "seq": f.seq,
            "payload": f.payload.hex(),
            "check": code.name if code else "OK",
        }
        if code is None:
            msg = P.decode_message(f, vector["sender"])
            d["message"] = msg.NAME
            d["fields"] = {k.name: json_value(k, getattr(msg, k.name)) for k in msg.SPEC.fields}
            wire = P.encode(msg, f.seq)
            assert wire.hex() in vector["wire"], "re-encoding differs from the wire bytes"
            assert msg.payload() == f.payload
        out.append(d)
    return out


def compare(got: list[dict], want: list[dict]):
    assert [e["status"] for e in got] == [e["status"] for e in want]
    for g, w in zip(got, want, strict=False):
        for k in ("version", "type", "seq", "payload", "check", "message"):
            assert g.get(k) == w.get(k), k
        if "fields" in w:
            spec = P.MESSAGES[w["message"]].SPEC
            assert same_fields(spec, g["fields"], w["fields"])


@pytest.fixture(scope="module")
def cpp_results(vector_driver, vectors):
    lines = "".join(f"{v['sender']} {v['wire'] or '-'}\n" for v in vectors["vectors"])
    r = subprocess.run(
        [str(vector_driver), "decode"], input=lines, capture_output=True, text=True, check=True
    )
    results, cur = [], []
    for line in r.stdout.splitlines():
        if line == "END":
            results.append(cur)
            cur = []
            continue
        parts = line.split()
        if parts[0] != "FRAME_READY":
            cur.append({"status": parts[0], "raw": line})
            continue
        d = {
            "status": parts[0],
            "version": int(parts[1]),
            "type": int(parts[2]),
            "seq": int(parts[3]),
            "payload": "" if parts[4] == "-" else parts[4],
            "check": parts[5],
            "raw": line,
        }
        if d["check"] == "OK":
            d["message"] = parts[6]
            kv = dict(p.split("=", 1) for p in parts[7:])
            d["repack"], d["wire"] = kv.pop("repack"), kv.pop("wire")
            d["fields_text"] = kv
        cur.append(d)
    assert len(results) == len(vectors["vectors"])
    return results


def vector_ids(vectors_json=None):

    data = json.loads((ROOT / "protocol/vectors/vectors.json").read_text())
    return [v["name"] for v in data["vectors"]]


@pytest.mark.parametrize("index", range(len(vector_ids())), ids=vector_ids())
def test_the_python_codec_passes_the_vector(vectors, index):
    v = vectors["vectors"][index]
    compare(python_events(v), v["events"])


@pytest.mark.parametrize("index", range(len(vector_ids())), ids=vector_ids())
def test_the_cpp_codec_passes_the_vector(vectors, cpp_results, index):
    v = vectors["vectors"][index]
    got = cpp_results[index]
    assert [e["status"] for e in got] == [e["status"] for e in v["events"]], [e["raw"] for e in got]
    for g, w in zip(got, v["events"], strict=False):
        for k in ("version", "type", "seq", "payload", "check", "message"):
            assert g.get(k) == w.get(k), (k, g["raw"])
        if "fields" in w:
            spec = P.MESSAGES[w["message"]].SPEC
            want = {f.name: field_text(f, w["fields"][f.name]) for f in spec.fields}
            assert g["fields_text"] == want
            assert g["repack"] == (w["payload"] or "-")
            assert g["wire"] in v["wire"], "C++ re-encoding differs from the wire bytes"


def test_the_cpp_encoder_builds_every_valid_vector_from_its_fields(vector_driver, vectors):
    lines, expected = [], []
    for v in vectors["vectors"]:
        for e in v["events"]:
            if e.get("check") != "OK":
                continue
            spec = P.MESSAGES[e["message"]].SPEC
            vals = " ".join(f"{f.name}={field_text(f, e['fields'][f.name])}" for f in spec.fields)
            lines.append(f"{e['message']} {e['seq']} {vals}\n")
            expected.append((v["name"], v["wire"]))
    r = subprocess.run(
        [str(vector_driver), "encode"],
        input="".join(lines),
        capture_output=True,
        text=True,
        check=True,
    )
    out = r.stdout.splitlines()
    assert len(out) == len(expected)
    for got, (name, stream) in zip(out, expected, strict=False):
        assert not got.startswith("ERROR") and got in stream, name


def test_the_python_encoder_builds_every_valid_vector_from_its_fields(vectors):
    for v in vectors["vectors"]:
        for e in v["events"]:
            if e.get("check") != "OK":
                continue
            cls = P.MESSAGES[e["message"]]
            kw = {}
            for f in cls.SPEC.fields:
                x = e["fields"][f.name]
                if f.is_bytes:
                    x = bytes.fromhex(x)
                elif f.is_array:
                    x = [
                        struct.unpack("<f", struct.pack("<I", int(a, 16)))[0]
                        if isinstance(a, str)
                        else a
                        for a in x
                    ]
                elif isinstance(x, str):
                    x = struct.unpack("<f", struct.pack("<I", int(x, 16)))[0]
                kw[f.name] = x
            assert P.encode(cls(**kw), e["seq"]).hex() in v["wire"], v["name"]


def test_the_cpp_encoder_refuses_an_over_long_bytes_tail(vector_driver):
    r = subprocess.run(
        [str(vector_driver), "encode"],
        input="LOG 1 level=0 text=" + "61" * 97 + "\n",
        capture_output=True,
        text=True,
        check=True,
    )
    assert r.stdout.startswith("ERROR")
