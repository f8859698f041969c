"""The shipped EDS: imports with canopen and with two independent readers, checks clean with
Lely's dcfchk, matches the firmware's objects, and its PDO maps are the DBC's frames."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import canopen
import pytest
from dcf.lint import lint
from dcf.parse import parse_file
from eds_utils.core.file_io.read_eds import read_eds

from lvvactl.controller import od_check
from lvvactl.errors import ConfigError
from lvvactl.protocol import frames

ROOT = Path(__file__).resolve().parents[1]
EDS = ROOT / "src" / "lvvactl" / "protocol" / "acj055.eds"


def test_eds_is_generated_from_the_object_table() -> None:
    r = subprocess.run([sys.executable, str(ROOT / "tools" / "gen_eds.py"), "--check"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_shipped_eds_is_the_packaged_one() -> None:
    assert od_check.shipped_eds().read_text() == EDS.read_text()


def test_canopen_imports_it_with_the_identity_and_pdo_plan() -> None:
    od = canopen.import_od(str(EDS), 0x12)
    assert od[0x1000].default == 0x00060192  # Copley's EDS
    assert od[0x1018][1].default == 0xAB  # Copley's vendor id
    assert od[0x1017].default == 100
    # the controller at 0x12 (valve 2) on its own slots, the inner link too: every PDO at
    # CiA 301's default COB-ID (RPDOn 0x100 + 0x100 n + N, TPDOn 0x80 + 0x100 n + N), each
    # TPDO's with bit 30 (no RTR: the device serves none), TPDO4's with bit 31 (not valid)
    cobs = {i: od[i][1].default for i in (0x1400, 0x1401, 0x1402, 0x1403, 0x1800, 0x1801,
                                          0x1802, 0x1803)}
    assert cobs == {0x1400: 0x212, 0x1401: 0x312, 0x1402: 0x412, 0x1403: 0x512,
                    0x1800: 0x40000192, 0x1801: 0x40000292, 0x1802: 0x40000392,
                    0x1803: 0xC0000492}
    assert od[0x6502].default & 1  # profile position, which BaseNode402 asks 0x6502 for


def test_lely_dcfchk_finds_nothing() -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ok = lint(parse_file(str(EDS)))
    assert ok and not caught, [str(w.message) for w in caught]
    r = subprocess.run([str(Path(sys.executable).parent / "dcfchk"), "-n", "17", str(EDS)],
                       capture_output=True, text=True)
    assert r.returncode == 0 and "warn" not in r.stderr.lower(), r.stderr


def test_eds_utils_reads_every_object() -> None:
    """eds-utils (OreSat) reads it all; its only complaints are about mapping entries narrower
    than their object, which CiA 301 allows on a device with Granularity=1 (eds-utils ignores
    Granularity): exactly the sub-byte fields of the lvvactl frames, nothing else."""
    eds, errors = read_eds(str(EDS))
    od = canopen.import_od(str(EDS), 0x11)
    assert sorted(eds.indexes) == sorted(o.index for o in od.values())
    narrow = {(i, s) for i in (0x1601, 0x1602, 0x1603, 0x1A01, 0x1A02)
              for s, v in od[i].items() if s and v.default & 0xFF not in (8, 16, 24, 32)}
    assert len(errors) == len(narrow) > 0
    assert all("mapped object size" in e for e in errors), errors


def test_pdo_maps_are_the_dbc_frames_bit_for_bit() -> None:
    """Every lvvactl frame's DBC signals (start bit, width) equal the EDS mapping of its PDO:
    a CANopen tool reading the EDS and a CAN tool reading the DBC see the same frame."""
    od = canopen.import_od(str(EDS), 0x11)
    pairs = {0x1601: frames.FrameKind.TRIGGER, 0x1602: frames.FrameKind.CONTROL,
             0x1603: frames.FrameKind.FEEDBACK, 0x1A01: frames.FrameKind.STATUS,
             0x1A02: frames.FrameKind.COMMAND, 0x1A00: frames.FrameKind.STATUSWORD,
             0x1600: frames.FrameKind.CONTROLWORD}
    db = frames.database()
    for map_index, kind in pairs.items():
        msg = db.get_message_by_frame_id(frames.frame_id(kind, 1))
        start, from_eds = 0, []
        for sub in range(1, od[map_index][0].default + 1):
            raw = od[map_index][sub].default
            index, bits = raw >> 16, raw & 0xFF
            obj = od[index] if (raw >> 8) & 0xFF == 0 else od[index][(raw >> 8) & 0xFF]
            if obj.name != "reserved":
                from_eds.append((start, bits))
            start += bits
        from_dbc = sorted((s.start, s.length) for s in msg.signals)
        assert from_eds == from_dbc, (hex(map_index), msg.name)
        assert -(-start // 8) == msg.length, msg.name


@pytest.mark.parametrize(("edit", "named"), [
    (lambda t: t.replace("[6041]\nParameterName=Statusword", "[6041]\nParameterName=X")
     .replace("\n5=0x6041", "").replace("[6041]", "[6F41]"), "object 0x6041"),
    (lambda t: t.replace("[607A]\nParameterName=Target position\nObjectType=0x7\n"
                         "DataType=0x0004", "[607A]\nParameterName=Target position\n"
                         "ObjectType=0x7\nDataType=0x0007"), "object 0x607A"),
    (lambda t: t.replace("[2120]\nParameterName=Tracking error window\nObjectType=0x7\n"
                         "DataType=0x0004\nAccessType=rw", "[2120]\nParameterName=Tracking "
                         "error window\nObjectType=0x7\nDataType=0x0004\nAccessType=ro"),
     "object 0x2120"),
    (lambda t: t.replace("DefaultValue=$NODEID+0x300", "DefaultValue=$NODEID+0x280"),
     "object 0x1401 sub 1"),
])
def test_an_eds_not_matching_the_firmware_fails_with_one_line(tmp_path, edit, named) -> None:
    bad = tmp_path / "bad.eds"
    text = edit(EDS.read_text())
    assert text != EDS.read_text()
    bad.write_text(text)
    with pytest.raises(ConfigError) as exc:
        od_check.load(0x11, bad)
    msg = str(exc.value)
    assert "\n" not in msg and str(bad) in msg and named in msg, msg


def test_a_file_that_is_no_eds_fails_with_one_line(tmp_path) -> None:
    bad = tmp_path / "x.eds"
    bad.write_text("[1000]\nParameterName=Device type\n")
    with pytest.raises(ConfigError) as exc:
        od_check.load(0x11, bad)
    assert "\n" not in str(exc.value) and str(bad) in str(exc.value)
    with pytest.raises(ConfigError, match="no such EDS file"):
        od_check.load(0x11, tmp_path / "missing.eds")


def test_lvvactl_controller_refuses_a_bad_eds_in_one_line(tmp_path) -> None:
    bad = tmp_path / "bad.eds"
    bad.write_text(EDS.read_text().replace("[2120]\nParameterName=Tracking error window",
                                           "[2F20]\nParameterName=Tracking error window"))
    for extra in (["--check"], []):
        r = subprocess.run([sys.executable, "-m", "lvvactl.cli", "controller", "--eds",
                            str(bad), "--scenario", "exhaust-1khz", *extra],
                           capture_output=True, text=True, timeout=120)
        lines = [ln for ln in r.stderr.splitlines() if str(bad) in ln]
        assert r.returncode == 2 and len(lines) == 1, r.stderr
        assert "object 0x2120 (Tracking error window) is missing" in lines[0]
        assert "Traceback" not in r.stderr
