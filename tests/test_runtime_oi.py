"""The Open Interface codec: bytes exactly as the Create OI specification lays them out."""

from __future__ import annotations

import pytest

from formtrack.runtime.robots import oi


def test_mode_commands_are_single_opcodes() -> None:
    assert oi.start() == bytes([128])
    assert oi.mode("safe") == bytes([131])
    assert oi.mode("full") == bytes([132])
    assert oi.stop() == bytes([173])
    assert oi.sensors(35) == bytes([142, 35])
    with pytest.raises(ValueError, match="mode must be 'safe' or 'full'"):
        oi.mode("passive")


@pytest.mark.parametrize(
    ("right", "left", "expected"),
    [
        (0, 0, [145, 0, 0, 0, 0]),
        (200, -200, [145, 0x00, 0xC8, 0xFF, 0x38]),  # -200 = 0xFF38, right first
        (-1, 1, [145, 0xFF, 0xFF, 0x00, 0x01]),
        (500, -500, [145, 0x01, 0xF4, 0xFE, 0x0C]),
        (731, -9999, [145, 0x01, 0xF4, 0xFE, 0x0C]),  # clamped to +-500
        (123.4, -56.6, [145, 0x00, 0x7B, 0xFF, 0xC7]),  # whole mm/s, rounded
    ],
)
def test_drive_direct_is_right_then_left_signed_big_endian(
    right: float, left: float, expected: list[int]
) -> None:
    data = oi.drive_direct(right, left)
    assert list(data) == expected
    (cmd,) = oi.decode(data)
    assert (cmd.opcode, cmd.name) == (145, "drive_direct")
    assert cmd.values == (oi.clamp_speed(right), oi.clamp_speed(left))


def test_drive_matches_the_specification_example() -> None:
    # OI spec: drive in reverse at -200 mm/s on a 500 mm radius is [137] [255] [56] [1] [244].
    assert list(oi.drive(-200, 500)) == [137, 255, 56, 1, 244]
    assert list(oi.drive(100, 32768)) == [137, 0, 100, 0x80, 0x00]  # straight
    assert oi.decode(oi.drive(100, 32768))[0].values == (100, 32768)
    assert oi.decode(oi.drive(100, -1))[0].values == (100, -1)


@pytest.mark.parametrize("cut", range(1, 12))
def test_decoder_reassembles_a_stream_cut_anywhere(cut: int) -> None:
    stream = oi.start() + oi.mode("safe") + oi.drive_direct(-321, 77) + oi.sensors(35)
    stream += bytes([140, 0, 2, 60, 10, 62, 10]) + oi.drive_direct(5, 6)
    dec = oi.Decoder()
    got = dec.feed(stream[:cut]) + dec.feed(stream[cut:])
    assert [c.name for c in got] == [
        "start",
        "safe",
        "drive_direct",
        "sensors",
        "song",
        "drive_direct",
    ]
    assert got[2].values == (-321, 77)
    assert got[4].values == (0, 2, 60, 10, 62, 10)
    assert dec.pending == 0


def test_unknown_bytes_are_skipped_like_the_robot_does() -> None:
    got = oi.decode(bytes([3, 128, 200]) + oi.drive_direct(1, 2))
    assert [c.name for c in got] == ["unknown", "start", "unknown", "drive_direct"]


def test_sensor_packet_sizes() -> None:
    assert oi.packet_size(35) == 1
    assert oi.packet_size(41) == 2
    assert oi.packet_size(0) == 26
    assert oi.packet_size(6) == 52
    assert oi.packet_size(5) == 12
    with pytest.raises(ValueError, match="unknown sensor packet"):
        oi.sensors(99)
