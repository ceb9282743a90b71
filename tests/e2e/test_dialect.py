"""The project dialect: upstream's TARGET_RELATIVE, wire-compatible, generated outside the tree."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from vehicles.mavlink import dialect

pytestmark = pytest.mark.e2e

# upstream development.xml's TARGET_RELATIVE as C sees it (mavlink_msg_target_relative.h)
UPSTREAM_FIELDS = [
    "timestamp",
    "id",
    "frame",
    "x",
    "y",
    "z",
    "pos_std",
    "yaw_std",
    "q_target",
    "q_sensor",
    "type",
]
UPSTREAM_TYPES = ["uint64_t", "uint8_t", "uint8_t"] + ["float"] * 7 + ["uint8_t"]
UPSTREAM_LENGTH, UPSTREAM_CRC_EXTRA = 71, 28


def test_target_relative_is_upstreams_message():
    d = dialect.load()
    cls = d.MAVLink_target_relative_message
    assert cls.id == d.MAVLINK_MSG_ID_TARGET_RELATIVE == 511
    assert cls.fieldnames == UPSTREAM_FIELDS
    assert cls.fieldtypes == UPSTREAM_TYPES
    # the wire order of upstream's C struct, largest types first, and its array lengths
    wire = ["timestamp", "x", "y", "z", "pos_std", "yaw_std", "q_target", "q_sensor", "id", "frame", "type"]
    assert cls.ordered_fieldnames == wire
    assert cls.array_lengths == [0, 0, 0, 0, 3, 0, 4, 4, 0, 0, 0]
    assert cls.unpacker.size == UPSTREAM_LENGTH
    assert cls.crc_extra == UPSTREAM_CRC_EXTRA
    assert (d.TARGET_OBS_FRAME_LOCAL_NED, d.TARGET_OBS_FRAME_BODY_FRD) == (0, 1)
    assert (d.TARGET_OBS_FRAME_LOCAL_OFFSET_NED, d.TARGET_OBS_FRAME_OTHER) == (2, 3)
    assert d.MAVLINK_MSG_ID_HEARTBEAT == 0 and hasattr(d, "MAVLink_set_position_target_global_int_message")


def test_round_trip_mavlink2_and_mavlink1_understood():
    d = dialect.load()
    tx = d.MAVLink(None, srcSystem=4, srcComponent=1)
    msg = tx.target_relative_encode(123456789, 7, 0, 1.5, -2.5, 0.0, [0.5, 0.5, 0.0], 0.1, [1, 0, 0, 0],
                                    [0, 0, 0, 0], 3)  # fmt: skip
    buf = msg.pack(tx)
    assert buf[0] == 0xFD and len(buf) == 10 + UPSTREAM_LENGTH + 2
    rx = d.MAVLink(None)
    (out,) = rx.parse_buffer(buf)
    assert (out.timestamp, out.id, out.x, out.y, out.get_srcSystem()) == (123456789, 7, 1.5, -2.5, 4)
    assert list(out.pos_std) == [0.5, 0.5, 0.0]
    hb = tx.heartbeat_encode(6, 8, 0, 0, 4, 3).pack(tx, force_mavlink1=True)
    assert hb[0] == 0xFE
    (got,) = d.MAVLink(None).parse_buffer(hb)
    assert got.get_type() == "HEARTBEAT" and got.type == 6


def test_generated_in_a_cache_outside_the_source_tree(tmp_path, monkeypatch):
    repo = Path(__file__).resolve().parents[2]
    assert repo not in dialect.module_path().parents
    # a fresh cache: generated on first use by another process, then importable
    monkeypatch.setenv(dialect.CACHE_ENV, str(tmp_path / "cache"))
    out = subprocess.run(
        [sys.executable, "-m", "vehicles.mavlink.dialect"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    path = Path(out.stdout.strip())
    assert path.is_file() and tmp_path in path.parents
    assert "MAVLink_target_relative_message" in path.read_text()
    assert not list(repo.glob("vehicles/mavlink/dialect/gcs_multiscale*.py")), (
        "nothing generated into the source tree"
    )


def test_cache_key_follows_the_xml(monkeypatch, tmp_path):
    key = dialect.cache_key()
    changed = tmp_path / "gcs_multiscale.xml"
    changed.write_text(dialect.XML_PATH.read_text().replace("Type of target", "Type of the target"))
    monkeypatch.setattr(dialect, "XML_PATH", changed)
    assert dialect.cache_key() != key


def test_broken_xml_is_a_clear_error(monkeypatch, tmp_path):
    broken = tmp_path / "gcs_multiscale.xml"
    broken.write_text(
        dialect.XML_PATH.read_text().replace('type="uint8_t" name="type"', 'type="uint9_t" name="type"')
    )
    monkeypatch.setattr(dialect, "XML_PATH", broken)
    monkeypatch.setenv(dialect.CACHE_ENV, str(tmp_path / "cache"))
    with pytest.raises(dialect.DialectError, match="mavgen"):
        dialect.module_path()


def test_the_compiled_module_is_kept_in_the_cache_and_a_bad_copy_is_compiled_again(tmp_path):
    """Every ``gcs``/``sim_vehicles`` start compiled the 1.7 MB generated module when bytecode writing is off
    (PYTHONDONTWRITEBYTECODE, as on the CI machines): 0.35 s each.  The code object is kept beside it."""
    path = dialect.module_path()
    copy = tmp_path / path.name
    copy.write_bytes(path.read_bytes())
    code = dialect._code(copy)
    (kept,) = tmp_path.glob(f"{path.stem}.*.code")
    again = dialect._code(copy)
    assert again.co_filename == code.co_filename == str(copy) and again.co_consts == code.co_consts
    kept.write_bytes(kept.read_bytes()[:40])  # torn or from another build: not trusted
    assert dialect._code(copy).co_consts == code.co_consts
    copy.write_text(copy.read_text() + "\nEDITED = 1\n")  # the source changed: its old code is not used
    ns: dict = {}
    exec(dialect._code(copy), ns)  # noqa: S102
    assert ns["EDITED"] == 1
    assert not list(tmp_path.glob(".code-*")), "no temporary file left behind"
