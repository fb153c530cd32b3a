"""Prints a valid `Sensors` frame (E2E CRC and counter right) as candump hex, for the stale-counter
injection: sent twice in a row, its second copy repeats the counter. An independent implementation
of the protocol's CRC (CRC-8 SAE J1850 over data ID 0x1101, low byte first, then bytes 1..8)."""


def crc8_j1850(data: bytes) -> int:
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def sensors_frame(counter: int, x_um: int, p1_cbar: int, p2_cbar: int) -> bytes:
    word = (counter << 8) | (x_um << 12) | (p1_cbar << 32) | (p2_cbar << 48)
    frame = bytearray(word.to_bytes(8, "little"))
    frame[0] = crc8_j1850(bytes([0x01, 0x11]) + bytes(frame[1:]))
    return bytes(frame)


if __name__ == "__main__":
    assert crc8_j1850(b"123456789") == 0x4B
    print(sensors_frame(7, 250_000, 100, 200).hex().upper())
