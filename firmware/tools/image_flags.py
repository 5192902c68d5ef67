#!/usr/bin/env python3
"""The Mechaduino image's compiler and linker flags, from the one place they are declared.

`pio run -e mechaduino` takes its flags from two sources: what we write in
`firmware/platformio.ini` (build_flags, build_src_flags, build_unflags) and
`firmware/lib/flaplab_core/library.json` (the core library's flags), and what PlatformIO's
atmelsam@8.2.0 builder adds for `board = zeroUSB`, `framework = arduino`
(builder/frameworks/arduino/arduino-common.py and arduino-samd.py, boards/zeroUSB.json of that
platform release). This script reads the first two and holds the second (BUILDER below, the only
copy in the project), and prints them as a make fragment for `make firmware-image`. So the two
builds cannot drift: a flag changed in platformio.ini changes the Makefile build too.

Usage: image_flags.py --pkgs DIR --make OUT.mk   writes the fragment (only when its text changes)
       image_flags.py --print                      prints the flags, for reading

Differences from `pio run` that remain (and why they do not change the image):
- PlatformIO also defines PLATFORMIO=<its version>; nothing in our sources or the framework
  tests it, so it is left out rather than pinned to a guess.
- PlatformIO links `-larm_cortexM0l_math` from framework-cmsis's CMSIS/Lib/GCC; the pinned
  CMSIS 4.5.0 headers come without that archive, and nothing references a CMSIS-DSP routine, so
  an archive member would never be pulled in: the link is the same without it.
- The toolchain: PlatformIO's GCC 7.2.1 vs Debian's arm-none-eabi-gcc 12.
"""

from __future__ import annotations

import argparse
import configparser
import json
import shlex
import sys
from dataclasses import dataclass, field
from pathlib import Path

FIRMWARE = Path(__file__).resolve().parent.parent
PIO_INI = FIRMWARE / "platformio.ini"
CORE_LIBRARY_JSON = FIRMWARE / "lib" / "flaplab_core" / "library.json"
ENV = "env:mechaduino"

# What PlatformIO's atmelsam@8.2.0 builder adds for board zeroUSB, framework arduino.
# Paths are relative to the packages directory ($(ARDUINO_SAMD_PKGS) in the Makefile).
MACHINE = ["-mcpu=cortex-m0plus", "-mthumb"]
BUILDER = {
    "CCFLAGS": MACHINE
    + [
        "-Os",
        "-ffunction-sections",
        "-fdata-sections",
        "-Wall",
        "-nostdlib",
        "--param",
        "max-inline-insns-single=500",
    ],
    "CFLAGS": ["-std=gnu11"],
    "CXXFLAGS": ["-fno-rtti", "-fno-exceptions", "-std=gnu++11", "-fno-threadsafe-statics"],
    "ASPPFLAGS": ["-x", "assembler-with-cpp"],
    "CPPDEFINES": [
        "-DARDUINO=10805",
        "-DF_CPU=48000000L",
        "-DUSBCON",
        "-DUSB_VID=0x2341",
        "-DUSB_PID=0x804D",
        '-DUSB_PRODUCT="Arduino Zero"',
        '-DUSB_MANUFACTURER="Arduino"',
        "-DARDUINO_ARCH_SAMD",
        # boards/zeroUSB.json build.extra_flags
        "-DARDUINO_SAMD_ZERO",
        "-D__SAMD21G18A__",
    ],
    "CPPPATH": [
        "framework-arduino-samd/cores/arduino/api/deprecated",
        "framework-arduino-samd/cores/arduino/api/deprecated-avr-comp",
        "framework-cmsis/CMSIS/Include",
        "framework-cmsis-atmel/CMSIS/Device/ATMEL",
        "framework-arduino-samd/cores/arduino",
        "framework-arduino-samd/variants/arduino_zero",
    ],
    "LINKFLAGS": MACHINE
    + [
        "-Os",
        "-Wl,--gc-sections",
        "-Wl,--check-sections",
        "-Wl,--unresolved-symbols=report-all",
        "-Wl,--warn-common",
        "-Wl,--warn-section-align",
        "--specs=nosys.specs",
        "--specs=nano.specs",
    ],
    "LDSCRIPT": "framework-arduino-samd/variants/arduino_zero/linker_scripts/gcc/"
    "flash_with_bootloader.ld",
    "LIBS": ["-lm"],
}

# The framework's libraries PlatformIO builds (each a static archive), relative to the packages
# directory. lib_deps is empty: a library added there must be added to the Makefile build too.
FRAMEWORK_LIBS = {
    "FrameworkArduino": "framework-arduino-samd/cores/arduino",
    "FrameworkArduinoVariant": "framework-arduino-samd/variants/arduino_zero",
    "SPI": "framework-arduino-samd/libraries/SPI",
}


@dataclass
class Flags:
    """Flags per compile class, each a list of arguments (before shell quoting)."""

    defines: list[str] = field(default_factory=list)
    ccflags: list[str] = field(default_factory=list)  # C, C++ and preprocessed assembler
    cflags: list[str] = field(default_factory=list)  # C only
    cxxflags: list[str] = field(default_factory=list)  # C++ only
    asppflags: list[str] = field(default_factory=list)
    src_flags: list[str] = field(default_factory=list)  # firmware/src only
    core_lib_flags: list[str] = field(default_factory=list)  # lib/flaplab_core only
    linkflags: list[str] = field(default_factory=list)
    libs: list[str] = field(default_factory=list)
    lib_deps: list[str] = field(default_factory=list)


def _ini_list(section: configparser.SectionProxy, key: str) -> list[str]:
    return shlex.split(section.get(key, fallback="").replace("\n", " "))


def _is_cxx_only(flag: str) -> bool:
    # PlatformIO moves only the C++ standard out of build_flags' CCFLAGS into CXXFLAGS.
    return flag.startswith(("-std=gnu++", "-std=c++"))


def read_flags(pio_ini: Path = PIO_INI, core_library_json: Path = CORE_LIBRARY_JSON) -> Flags:
    """Combine the builder's flags with platformio.ini's and library.json's, as PlatformIO does:
    build_flags reach every source (framework included), build_src_flags only src/, build_unflags
    remove flags from every list, a library's own flags only that library."""
    ini = configparser.ConfigParser(interpolation=None, inline_comment_prefixes=(";",))
    ini.read(pio_ini)
    if ENV not in ini:
        raise SystemExit(f"image_flags: {pio_ini} has no [{ENV}]")
    env = ini[ENV]
    for key, want in (
        ("platform", "atmelsam@8.2.0"),
        ("board", "zeroUSB"),
        ("framework", "arduino"),
    ):
        if env.get(key) != want:
            raise SystemExit(
                f"image_flags: [{ENV}] {key} = {env.get(key)!r}, but this script holds the flags "
                f"of {want}; update BUILDER in {Path(__file__).name} for the new one"
            )
    unflags = set(_ini_list(env, "build_unflags"))
    build_flags = _ini_list(env, "build_flags")

    def keep(flags: list[str]) -> list[str]:
        return [f for f in flags if f not in unflags]

    f = Flags()
    f.defines = keep(list(BUILDER["CPPDEFINES"]) + [x for x in build_flags if x.startswith("-D")])
    f.ccflags = keep(
        list(BUILDER["CCFLAGS"])
        + [x for x in build_flags if not x.startswith("-D") and not _is_cxx_only(x)]
    )
    f.cflags = keep(list(BUILDER["CFLAGS"]))
    f.cxxflags = keep(list(BUILDER["CXXFLAGS"]) + [x for x in build_flags if _is_cxx_only(x)])
    f.asppflags = list(BUILDER["ASPPFLAGS"])
    f.src_flags = keep(_ini_list(env, "build_src_flags"))
    lib_json = json.loads(core_library_json.read_text())
    f.core_lib_flags = keep(list(lib_json.get("build", {}).get("flags", [])))
    f.linkflags = keep(list(BUILDER["LINKFLAGS"]))
    f.libs = list(BUILDER["LIBS"])
    f.lib_deps = [d.strip() for d in env.get("lib_deps", fallback="").splitlines() if d.strip()]
    return f


def _q(flags: list[str]) -> str:
    return " ".join(shlex.quote(x) for x in flags)


def make_fragment(f: Flags, pkgs: Path) -> str:
    """The fragment `firmware/image.mk` includes: the flags and the framework's directories."""
    lines = [
        "# Generated by firmware/tools/image_flags.py from firmware/platformio.ini and",
        "# lib/flaplab_core/library.json plus the atmelsam@8.2.0 builder's flags. Do not edit.",
        f"FW_IMG_PKGS := {pkgs}",
        f"FW_IMG_DEFINES := {_q(f.defines)}",
        f"FW_IMG_CCFLAGS := {_q(f.ccflags)}",
        f"FW_IMG_CFLAGS := {_q(f.cflags)}",
        f"FW_IMG_CXXFLAGS := {_q(f.cxxflags)}",
        f"FW_IMG_ASPPFLAGS := {_q(f.asppflags)}",
        f"FW_IMG_SRC_FLAGS := {_q(f.src_flags)}",
        f"FW_IMG_CORE_LIB_FLAGS := {_q(f.core_lib_flags)}",
        f"FW_IMG_LINKFLAGS := {_q(f.linkflags)}",
        f"FW_IMG_LIBS := {_q(f.libs)}",
        "FW_IMG_LDSCRIPT := $(FW_IMG_PKGS)/" + str(BUILDER["LDSCRIPT"]),
        "FW_IMG_FRAMEWORK_INCLUDES := "
        + " ".join(f"$(FW_IMG_PKGS)/{p}" for p in BUILDER["CPPPATH"]),
    ]
    for name, path in FRAMEWORK_LIBS.items():
        lines.append(f"FW_IMG_LIBDIR_{name} := $(FW_IMG_PKGS)/{path}")
    if f.lib_deps:
        raise SystemExit(f"image_flags: lib_deps {f.lib_deps} are not known to the Makefile build")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--make", metavar="OUT", type=Path, help="write the make fragment to OUT")
    g.add_argument("--print", action="store_true", help="print the flags")
    ap.add_argument("--pkgs", type=Path, help="PlatformIO-layout packages directory")
    a = ap.parse_args(argv)
    f = read_flags()
    if a.print:
        for k, v in vars(f).items():
            print(f"{k:16s} {_q(v)}")
        return 0
    if a.pkgs is None:
        ap.error("--make needs --pkgs")
    text = make_fragment(f, a.pkgs.resolve())
    if a.make.exists() and a.make.read_text() == text:
        return 0
    a.make.parent.mkdir(parents=True, exist_ok=True)
    tmp = a.make.with_suffix(a.make.suffix + ".tmp")
    tmp.write_text(text)
    tmp.replace(a.make)
    return 0


if __name__ == "__main__":
    sys.exit(main())
