"""The image's flags come from platformio.ini and library.json (firmware/tools/image_flags.py):
what a user changes there changes `make firmware-image` too, and a platform the script does not
know is refused instead of being built with the wrong builder's flags."""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys

import pytest
from fwlib import ROOT

TOOL = ROOT / "firmware" / "tools" / "image_flags.py"
INI = ROOT / "firmware" / "platformio.ini"
LIB_JSON = ROOT / "firmware" / "lib" / "flaplab_core" / "library.json"


def load_tool():
    spec = importlib.util.spec_from_file_location("image_flags", TOOL)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["image_flags"] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def edited_ini(tmp_path, old: str, new: str):
    text = INI.read_text()
    assert old in text
    path = tmp_path / "platformio.ini"
    path.write_text(text.replace(old, new))
    return path


def test_the_src_flags_of_platformio_ini_reach_our_sources_and_the_unflags_leave_every_list():
    flags = load_tool().read_flags()
    assert {"-Wall", "-Wextra", "-Werror", "-Wdouble-promotion", "-Wno-register"} <= set(
        flags.src_flags
    )
    every = flags.ccflags + flags.cxxflags + flags.src_flags + flags.core_lib_flags
    assert "-std=gnu++11" not in every and "-std=gnu++14" not in every
    assert flags.cxxflags[-1] == "-std=gnu++17"  # build_flags come after the builder's


def test_a_flag_added_to_build_flags_in_platformio_ini_reaches_the_makefile_build(tmp_path):
    ini = edited_ini(
        tmp_path, "    -fno-rtti\n    -Os\n", "    -fno-rtti\n    -Os\n    -DFLAPLAB_X=3\n"
    )
    flags = load_tool().read_flags(ini, LIB_JSON)
    assert "-DFLAPLAB_X=3" in flags.defines


def test_the_fragment_links_with_the_bootloader_linker_script_and_the_zero_usb_defines(tmp_path):
    tool = load_tool()
    text = tool.make_fragment(tool.read_flags(), tmp_path / "pkgs")
    assert "variants/arduino_zero/linker_scripts/gcc/flash_with_bootloader.ld" in text
    for define in ("-DARDUINO=10805", "-DF_CPU=48000000L", "-DUSBCON", "-D__SAMD21G18A__"):
        assert define in text
    assert f"FW_IMG_PKGS := {tmp_path / 'pkgs'}" in text


def test_a_library_added_to_lib_deps_that_the_makefile_does_not_build_is_refused(tmp_path):
    ini = edited_ini(
        tmp_path, "lib_ldf_mode", "lib_deps = arduino-libraries/Servo@1.2.1\nlib_ldf_mode"
    )
    tool = load_tool()
    with pytest.raises(SystemExit, match="not known to the Makefile build"):
        tool.make_fragment(tool.read_flags(ini, LIB_JSON), tmp_path)


@pytest.mark.parametrize(
    "old,new",
    [
        ("platform = atmelsam@8.2.0", "platform = atmelsam@8.3.0"),
        ("board = zeroUSB", "board = mkrzero"),
    ],
)
def test_a_platform_or_board_the_script_does_not_hold_flags_for_is_refused(tmp_path, old, new):
    ini = edited_ini(tmp_path, old, new)
    with pytest.raises(SystemExit, match="this script holds the flags of"):
        load_tool().read_flags(ini, LIB_JSON)


@pytest.mark.skipif(shutil.which("arm-none-eabi-nm") is None, reason="no arm-none-eabi binutils")
def test_the_built_image_has_our_interrupt_handlers_and_keeps_its_symbols():
    elf = ROOT / "build" / "firmware" / "firmware.elf"
    if not elf.exists():
        pytest.skip("make firmware-image has not run (make test runs it before pytest)")
    syms = {}
    out = subprocess.run(["arm-none-eabi-nm", str(elf)], check=True, capture_output=True, text=True)
    for line in out.stdout.splitlines():
        parts = line.split()
        if len(parts) == 3:
            syms[parts[2]] = parts[1]
    # Strong (T), not the core's weak default or Tone's weak alias of TC5_Handler.
    assert syms.get("TC5_Handler") == "T"
    # The servo's frame interrupt is ours (hardware PWM); no software-pulse Servo library on TC4.
    assert syms.get("TC3_Handler") == "T" and syms.get("TC4_Handler") != "T"
    assert syms.get("setup") == "T" and syms.get("loop") == "T"
    assert "Reset_Handler" in syms
